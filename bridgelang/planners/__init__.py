"""Planners: write the three-part plan text once per episode, before the first action.

``plan(first frame, task, scene=None) -> PlanResult``. Backends are chosen by name from
``PLANNERS``; the plan cache (``bridgelang.planners.cache``) wraps any of them.

- ``none``: no plan; the policy gets the task alone.
- ``scene``: the embedded default, oracle perception (privileged object poses, never the goal).
- ``hf``: a Qwen2.5-VL (or any image-text-to-text) model in transformers, from a local path.
- ``openai``: an OpenAI-compatible Chat Completions server (vLLM, SGLang, ``bridgelang
  serve-planner``), the first frame sent as a data URL.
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
    privileged: bool = False  # reads the simulator's scene: only oracle planners may
    description: str = ""


class PlannerInputError(ValueError):
    """Input a backend cannot take (an image its processor refuses, more tokens than its context):
    the caller's fault, not the backend's. ``param`` names the request field at fault, so
    ``serve-planner`` answers 400 naming it instead of 500."""

    def __init__(self, message: str, param: str = "messages"):
        super().__init__(message)
        self.param = param


class Planner(Protocol):
    """``plan(first frame, task, scene) -> PlanResult`` (bridgelang.planners.result), once per episode.

    ``scene`` is the read-only privileged view; only planners whose ``info.privileged`` is set
    (labelled oracle) receive it.
    """

    info: PlannerInfo
    config_hash: str  # part of the plan cache key: change the config, and cached plans miss

    def plan(self, image: np.ndarray | None, task: str, scene=None): ...


class NoPlanner:
    """Makes no plan: the policy gets the task alone."""

    info = PlannerInfo("none", "none", needs_image=False, description="no planner")
    config_hash = "none"

    def plan(self, image, task, scene=None):
        return None


PLANNERS = Registry("planner")
PLANNERS.register("none", NoPlanner)
PLANNERS.register("scene", "bridgelang.planners.scene:ScenePlanner")
PLANNERS.register("hf", "bridgelang.planners.hf:HFPlanner")
PLANNERS.register("openai", "bridgelang.planners.openai_chat:OpenAIPlanner")
