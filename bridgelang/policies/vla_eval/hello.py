"""What a vla-eval model server's ``hello`` asks of the benchmark, and what bridgelang does with it.

vla-eval's orchestrator builds its benchmark with the hello's ``observation_params`` merged into
the constructor's parameters (``orchestrator._merge_observation_params``: a key the constructor
does not take is dropped with a warning) and compares the hello's ``action_spec`` with the
benchmark's (``specs.check_specs``; warnings only). Here, for the parameters of vla-eval's
``LIBEROBenchmark``:

- ``send_wrist_image``, ``send_state``, ``quat_no_antipodal`` are honoured (what is sent);
- ``num_steps_wait`` is honoured when it is the settle every bridgelang protocol plays (10 steps
  of vla-eval's own dummy action), ``absolute_action`` when false, ``max_steps`` when unset;
- ``seed`` and ``env_seed`` cannot be: vla-eval seeds an env once when it builds it, bridgelang
  seeds every reset from the case (``envs/protocol.py``), so the request is refused unless
  ``case_seeds=true`` says to play with the case's seeds (the request is then recorded);
- ``suite`` cannot be: the case fixes it;
- any other key is dropped, as vla-eval drops it for LIBERO, and recorded.

An ``action_spec`` component LIBERO also declares (position, rotation, gripper) must be one
LIBERO consumes (``DimSpec.is_compatible``): vla-eval only warns, but a rotation in Euler angles
or a gripper in [0, 1] played as LIBERO's axis-angle and close-positive sign makes every episode
meaningless, so it is refused. A server declaring only ``actions: raw`` (pi0, LeRobot) passes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from vla_eval.protocol.messages import PROTOCOL_VERSION
from vla_eval.specs import GRIPPER_CLOSE_POS, POSITION_DELTA, ROTATION_AA, DimSpec

from bridgelang.envs.protocol import PROTOCOLS, SETTLE_ACTION

# vla-eval's LIBEROBenchmark.__init__ parameters (tests/test_vla_eval_client.py reads them back
# from vla-eval's own class)
LIBERO_PARAMS = ("suite", "seed", "num_steps_wait", "send_wrist_image", "send_state", "absolute_action", "max_steps",
                 "env_seed", "quat_no_antipodal")
LIBERO_ACTION_SPEC = {"position": POSITION_DELTA, "rotation": ROTATION_AA, "gripper": GRIPPER_CLOSE_POS}
LIBERO_DUMMY_ACTION = (0.0,) * 6 + (-1.0,)  # vla-eval's settle action, the same as bridgelang's
SEEDS = ("seed", "env_seed")
STANDIN_PREFIX = "Standin"  # vla-eval's hello names only the server's class; bridgelang's stand-ins start so


class UnhonourableRequest(ValueError):
    """The server asks for something bridgelang cannot give; the message says what and why."""


@dataclass(frozen=True)
class Terms:
    """What is sent to this server, from its hello."""

    send_wrist_image: bool = False
    send_state: bool = False
    quat_no_antipodal: bool = False
    dropped: dict = field(default_factory=dict)  # asked for, not applied (as vla-eval drops them, or case_seeds)


def read_hello(hello: dict, *, case_seeds: bool) -> Terms:
    if hello.get("protocol_version") != PROTOCOL_VERSION:
        raise UnhonourableRequest(f"the server speaks vla-eval protocol version {hello.get('protocol_version')!r}; "
                                  f"this client speaks {PROTOCOL_VERSION} (vla-eval 0.8.0)")
    check_action_spec(hello.get("action_spec") or {})
    params = dict(hello.get("observation_params") or {})
    for key, value in params.items():
        check_param(key, value, case_seeds)
    return Terms(send_wrist_image=bool(params.get("send_wrist_image", False)),
                 send_state=bool(params.get("send_state", False)),
                 quat_no_antipodal=bool(params.get("quat_no_antipodal", False)),
                 dropped={k: v for k, v in params.items() if k not in LIBERO_PARAMS or k in SEEDS})


def check_param(key: str, value, case_seeds: bool) -> None:
    """Refuse one ``observation_params`` entry bridgelang cannot honour, naming it and why."""
    asked = f"the server asks for {key}={value!r}"
    if key in SEEDS and not case_seeds:
        raise UnhonourableRequest(f"{asked}: vla-eval seeds its env once when it builds it; bridgelang seeds every "
                                  "reset from the case, so no server's seed can be applied. Pass --policy-option "
                                  "case_seeds=true to play it with the case's seeds (the request is recorded)")
    if key == "suite":
        raise UnhonourableRequest(f"{asked}: each case fixes its suite; choose the suites with --suites")
    if key == "absolute_action" and value:
        raise UnhonourableRequest(f"{asked}: bridgelang's env plays OSC_POSE deltas; absolute actions (robosuite's "
                                  "controller.use_delta = False, as X-VLA's LIBERO profile wants) are not supported")
    if key == "max_steps" and value is not None:
        raise UnhonourableRequest(f"{asked}: the protocol fixes each suite's step limit (--protocol)")
    settles = {p.settle_steps for p in PROTOCOLS.values()}
    if key == "num_steps_wait" and (settles != {value} or SETTLE_ACTION != LIBERO_DUMMY_ACTION):
        raise UnhonourableRequest(f"{asked}: every bridgelang protocol settles {sorted(settles)} steps")


def check_action_spec(declared: dict) -> None:
    for name, raw in declared.items():
        if name not in LIBERO_ACTION_SPEC:
            continue
        ok, why = DimSpec.from_dict(raw).is_compatible(LIBERO_ACTION_SPEC[name])
        if not ok:
            raise UnhonourableRequest(f"the server's action spec does not fit LIBERO's ({why}): its actions would be "
                                      "played in another convention")


def is_standin(hello: dict) -> bool:
    return str(hello.get("model_server", "")).startswith(STANDIN_PREFIX)


def served_identity(hello: dict, *, model: str, address: str) -> dict[str, str]:
    """What identifies the model in the config hash: the server's class, its vla-eval version,
    what it asked for and its action spec, and, since the hello names no checkpoint, the
    ``model`` option where given, else the address."""
    def canonical(value) -> str:
        return json.dumps(value, sort_keys=True, default=str)

    out = {"model_server": str(hello.get("model_server", "")), "harness_version": str(hello.get("harness_version", "")),
           "observation_params": canonical(hello.get("observation_params") or {}),
           "action_spec": canonical(hello.get("action_spec") or {})}
    return {**out, **({"model": model} if model else {"address": address})}
