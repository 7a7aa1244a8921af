"""From the first frame to the policy's instruction: plan once, clean, fuse for the mode.

A planner error or a degenerate plan never silently becomes mode ``none``: the record keeps
the plan's status and findings, the policy gets the task alone, and ``plan_fallback`` says so.
"""

from __future__ import annotations

from bridgelang.runner.executable import plan_executability
from bridgelang.text.clean import clean_plan
from bridgelang.text.fuse import fuse

FIRST_FRAME_CAMERA = "agentview"


def first_frame(env, info, task: str):
    """(image, scene) a planner with ``info`` gets: the agentview frame if it reads pixels, the
    privileged scene only if it is an oracle."""
    image = env.observation(task, privileged=False).images.get(FIRST_FRAME_CAMERA) if info.needs_image else None
    return image, (env.scene if info.privileged else None)


class Instructor:
    def __init__(self, planner, mode: str):
        self.planner, self.mode = planner, mode

    def __call__(self, env, record) -> None:
        record.instruction = record.task
        if self.mode == "none":
            return
        image, scene = first_frame(env, self.planner.info, record.task)
        result = self.planner.plan(image, record.task, scene)
        record.plan_status, record.plan_raw = result.status, result.raw
        record.plan_findings = [f.code for f in result.findings]
        record.plan_cached, record.plan_error = result.cached, result.error or result.degenerate
        if result.plan is None:
            record.plan_fallback = True
            return
        record.plan_cleaned = clean_plan(result.plan)
        record.plan_executable, record.plan_unexecutable = executability(record.plan_cleaned, env)
        record.instruction = fuse(record.task, self.mode, result.plan, init_state=record.init_state, seed=record.seed)


def executability(cleaned: str, env) -> tuple[float | None, list[str]]:
    """``plan_executable`` and its reasons; a diagnostic, so a scene it cannot read is recorded
    as the reason, never an episode error."""
    scene = getattr(env, "scene", None)
    if scene is None:
        return None, ["not computed: the env has no privileged scene"]
    try:
        grounding = plan_executability(cleaned, scene)
    except Exception as exc:  # noqa: BLE001 - say why, and let the episode go on
        return None, [f"not computed: {type(exc).__name__}: {exc}"]
    return grounding.fraction, list(grounding.reasons)
