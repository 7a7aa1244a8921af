"""Evaluation protocols as named, recorded constants.

The OpenVLA protocol (openvla/openvla experiments/robot/libero/run_libero_eval.py) is the
default: 10 settle steps of ``[0,0,0,0,0,0,-1]`` after ``set_init_state``, then at most
``max_steps`` policy steps. LeRobot uses 280 steps for libero_spatial; it is selectable by name
so that a result always says which one it used.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from bridgelang.registry import check_name

SETTLE_ACTION = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0)

_OPENVLA_MAX_STEPS = {
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}


@dataclass(frozen=True)
class Protocol:
    name: str
    settle_steps: int
    max_steps: dict[str, int] = field(default_factory=dict)
    env_seed: int = 0
    camera_size: int = 256

    def max_steps_for(self, suite: str) -> int:
        return self.max_steps[check_name("suite", suite, sorted(self.max_steps))]

    def as_record(self) -> dict:
        return asdict(self)


PROTOCOLS = {
    "openvla": Protocol("openvla", settle_steps=10, max_steps=dict(_OPENVLA_MAX_STEPS)),
    "lerobot": Protocol(
        "lerobot", settle_steps=10, max_steps={**_OPENVLA_MAX_STEPS, "libero_spatial": 280}
    ),
}


def get_protocol(name: str) -> Protocol:
    return PROTOCOLS[check_name("protocol", name, sorted(PROTOCOLS))]
