"""Policies: one small protocol, backends chosen by name.

A policy is checked once at the start of a run (``health()``: a dead backend fails the run
there, not every episode), reset once per episode with the exact instruction it will be judged
on, the case's seed and its suite (a VLA client picks its checkpoint's un-normalisation
statistics by suite), asked for one 7-D action per step (OSC_POSE deltas in [-1, 1] plus the
gripper, -1 open), and closed at the end. It may raise ``core.errors.Refusal`` from ``reset``
or ``act`` when it cannot do what the instruction asks: the episode is then a failure with
status ``refused``, not a harness error.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from bridgelang.options import identity
from bridgelang.registry import Registry


@dataclass(frozen=True)
class PolicyInfo:
    """How a policy is labelled in every result, and what the env must give it."""

    name: str
    kind: str  # "reference" (privileged, scripted), "baseline" (no model), "vla", "stand-in" (tests), "learned (...)"
    needs_cameras: bool
    privileged: bool  # receives the simulator's scene (object poses): only reference policies may
    deterministic: bool
    description: str = ""


def served_info(info: PolicyInfo, served: dict) -> PolicyInfo:
    """A client's labels once its server said what it hosts: a stand-in behind the server makes
    the run a stand-in's, whatever client talked to it (a VLA server says nothing, or "vla")."""
    kind = served.get("kind")
    if kind != "stand-in":
        return info
    return replace(info, kind="stand-in", description=f"{info.description}; the server hosts {served.get('policy')!r}, a stand-in")


def served_model(answer: dict) -> dict:
    """What a server's health or metadata answer says identifies the model it hosts (``serve-policy``
    sends ``model``; an older one only the policy's name; OpenVLA's ``deploy.py`` nothing)."""
    model = answer.get("model")
    if isinstance(model, dict) and model:
        return {str(k): str(v) for k, v in model.items()}
    return {"policy": str(answer["policy"])} if answer.get("policy") else {}


def model_identity(policy) -> dict[str, str]:
    """What a server says identifies the model it hosts: the policy's name, the options that
    change what it does, and what its checkpoint says of itself (``checkpoint_identity``)."""
    options = getattr(policy, "options", None)
    out = {"policy": policy.info.name, **(identity(options) if options is not None else {})}
    own = getattr(policy, "checkpoint_identity", None)
    return {**out, **own()} if own is not None else out


class Policy(Protocol):
    info: PolicyInfo
    Options: type  # its frozen options dataclass (bridgelang.options); the registry coerces into it
    served: dict  # optional: what its server said identifies the model (set by health(); {} in-process)

    def health(self) -> None:
        """Raise ``core.errors.BackendUnavailable`` with what to do if the backend is not there.
        Called before the first episode; a client may relabel ``info`` from what its server says."""

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None: ...

    # optional: ``set_instruction(instruction)``, a new instruction mid-episode without a reset (a
    # sequenced arm's next subgoal); a policy without it is reset with the new instruction instead

    def act(self, obs) -> np.ndarray: ...

    def close(self) -> None: ...


class IdlePolicy:
    """Holds still with the gripper open: the floor any policy should beat (a baseline, not a VLA)."""

    info = PolicyInfo("idle", "baseline", needs_cameras=False, privileged=False, deterministic=True,
                      description="sends the idle action [0,0,0,0,0,0,-1] at every step")

    def health(self) -> None:
        pass

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        pass

    def set_instruction(self, instruction: str) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])

    def close(self) -> None:
        pass


POLICIES = Registry("policy")
POLICIES.register("scripted", "bridgelang.policies.scripted.policy:ScriptedPolicy")
POLICIES.register("idle", IdlePolicy)
POLICIES.register("learned-state", "bridgelang.policies.learned.policy:LearnedStatePolicy")
POLICIES.register("standin-image", "bridgelang.policies.standin:StandinImagePolicy")
POLICIES.register("openvla", "bridgelang.policies.openvla.client:OpenVLAClient")
POLICIES.register("openvla-local", "bridgelang.policies.openvla.local:OpenVLALocal")
POLICIES.register("openpi", "bridgelang.policies.openpi.client:OpenPIClient")
POLICIES.register("vla-eval", "bridgelang.policies.vla_eval.client:VlaEvalClient")
