"""Policies: one small protocol, backends chosen by name.

A policy is reset once per episode with the exact instruction it will be judged on, then
asked for one 7-D action per step (OSC_POSE deltas in [-1, 1] plus the gripper, -1 open).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bridgelang.registry import Registry


@dataclass(frozen=True)
class PolicyInfo:
    """How a policy is labelled in every result, and what the env must give it."""

    name: str
    kind: str  # "reference" (privileged, scripted) or "vla"
    needs_cameras: bool
    privileged: bool
    deterministic: bool
    description: str = ""


class Policy(Protocol):
    info: PolicyInfo

    def reset(self, instruction: str, seed: int) -> None: ...

    def act(self, obs) -> np.ndarray: ...


POLICIES = Registry("policy")
POLICIES.register("scripted", "bridgelang.policies.scripted.policy:ScriptedPolicy")
