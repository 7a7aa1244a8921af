"""Planners: write the three-part plan text once per episode, before the first action.

Only the ``none`` planner exists until the plan text pipeline lands: it makes no plan, and
the bench's mode axis holds only ``none``. Backends are chosen by name from ``PLANNERS``.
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
    info: PlannerInfo

    def plan(self, image: np.ndarray | None, task: str): ...


class NoPlanner:
    """Makes no plan: the policy gets the task alone."""

    info = PlannerInfo("none", "none", needs_image=False, description="no planner")

    def plan(self, image, task):
        return None


PLANNERS = Registry("planner")
PLANNERS.register("none", NoPlanner)
