"""Planners: write the three-part plan text once per episode, before the first action.

Only the ``none`` planner is registered so far: it makes no plan, so the bench runs mode
``none`` alone. ``PlanResult`` and the ``PlanCache`` wrapper are in place for the backends to
come. Backends are chosen by name from ``PLANNERS``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bridgelang.registry import Registry


@dataclass(frozen=True)
class PlannerInfo:
    name: str
    kind: str  # "none", "oracle-perception", "vlm"
    needs_image: bool
    description: str = ""


class Planner(Protocol):
    """``plan(first frame, task) -> PlanResult`` (bridgelang.planners.result), once per episode."""

    info: PlannerInfo
    config_hash: str  # part of the plan cache key: change the config, and cached plans miss

    def plan(self, image: np.ndarray | None, task: str): ...


class NoPlanner:
    """Makes no plan: the policy gets the task alone."""

    info = PlannerInfo("none", "none", needs_image=False, description="no planner")
    config_hash = "none"

    def plan(self, image, task):
        return None


PLANNERS = Registry("planner")
PLANNERS.register("none", NoPlanner)
