"""Evaluation protocols as named, recorded constants.

The OpenVLA protocol (openvla/openvla experiments/robot/libero/run_libero_eval.py) is the
default: 10 settle steps of ``[0,0,0,0,0,0,-1]`` after ``set_init_state``, then at most
``max_steps`` policy steps. LeRobot uses 280 steps for libero_spatial; it is selectable by name
so that a result always says which one it used.

Seeding (``seeding = "per-case"``) is this project's, not OpenVLA's: OpenVLA seeds once per
task and resets its env 50 times in order, so LIBERO's fixture placement (sampled from the
global random state at every reset) depends on how many resets came before. Here every reset
is seeded from the case (suite, task, init state, seed; ``core.case.scene_seed``), so a case
shows the same scene whatever ran before it, on any worker.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from bridgelang.registry import check_name

SETTLE_ACTION = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0)

# How a control step is simulated (``envs/fast_step.py``). Same model, timestep, substeps,
# controller law and torques given the same state on every path; they differ in how often the
# contact constraints are solved per 2 ms substep.
SIM_PATHS = {
    "fast": "one constraint solve per substep (mj_step1 / controller / mj_step2), no robosuite Python",
    "exact": "robosuite's three solves per substep, no robosuite Python: bit-identical to stock",
    "stock": "robosuite's own env.step",
}
DEFAULT_SIM = "fast"


def check_sim(name: str) -> str:
    return check_name("simulator path", name, list(SIM_PATHS))

_OPENVLA_MAX_STEPS = {
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}
# A suite of other LIBERO scenes with no parent among the above (libero_mine, libero_study_table)
# takes LIBERO-90's limit: LIBERO-90 is the suite of the remaining single-scene tasks.
FALLBACK_SUITE = "libero_90"


def base_suite(suite: str) -> str:
    """The original suite a perturbation suite perturbs (``libero_goal_lan`` -> ``libero_goal``)."""
    for base in sorted(_OPENVLA_MAX_STEPS, key=len, reverse=True):
        if suite == base or suite.startswith(base + "_"):
            return base
    return FALLBACK_SUITE


@dataclass(frozen=True)
class Protocol:
    name: str
    settle_steps: int
    max_steps: dict[str, int] = field(default_factory=dict)
    env_seed: int = 0
    camera_size: int = 256
    seeding: str = "per-case"  # every reset seeded from the case (see the module docstring)

    def max_steps_for(self, suite: str) -> int:
        """The step limit of the suite, or of the suite it perturbs."""
        return self.max_steps[base_suite(suite)]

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
