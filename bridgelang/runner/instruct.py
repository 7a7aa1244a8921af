"""From the first frame to the policy's instruction: plan once, clean once, fuse for the mode.

``Instructor`` returns an ``Instruction``: the final instruction and everything the record
keeps of the plan (raw, cleaned, status, findings, executability, which task it was made for). The plan is cleaned here,
once, and ``text.fuse`` takes the cleaned text. A planner error or a degenerate plan never
silently becomes mode ``none``: the instruction keeps the plan's status and findings, the
policy gets the task alone, and ``plan_fallback`` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bridgelang.core.case import Arm, Case
from bridgelang.grounding.executable import plan_executability
from bridgelang.text.clean import SEPARATOR, clean_plan
from bridgelang.text.fuse import PLANLESS_MODES, fuse, subgoal_instruction

FIRST_FRAME_CAMERA = "agentview"


@dataclass
class Instruction:
    """What the policy was told and the plan behind it: the record's instruction and plan fields."""

    instruction: str  # exactly what the policy receives
    plan_status: str | None = None  # None when the mode needs no plan
    plan_raw: str | None = None
    plan_cleaned: str | None = None
    plan_findings: list = field(default_factory=list)
    plan_cached: bool | None = None
    plan_error: str | None = None
    plan_fallback: bool = False
    plan_executable: float | None = None
    plan_unexecutable: list = field(default_factory=list)
    plan_task_id: int | None = None  # the task the plan was made for: the case's own, another one's for other_plan
    plan_latency_s: float | None = None  # the planner's own figure (a cache hit's is the stored one)


class InstructionFailed(Exception):
    """Fusing failed after the plan was made: the episode is an error, the plan fields are kept."""

    def __init__(self, instruction: Instruction):
        super().__init__("the instruction could not be made from the plan")
        self.instruction = instruction


def first_frame(env, info, task: str):
    """(image, scene) a planner with ``info`` gets: the agentview frame if it reads pixels, the
    privileged scene only if it is an oracle."""
    image = env.observation(task, privileged=False).images.get(FIRST_FRAME_CAMERA) if info.needs_image else None
    return image, (env.scene if info.privileged else None)


@dataclass(frozen=True)
class DonorFrame:
    """What the planner is given for the donor's case of mode ``other_plan``."""

    task_id: int
    task: str
    image: object
    scene: object


class Instructor:
    """``donor(case) -> DonorFrame``: the first frame of another task's case, which mode
    ``other_plan`` plans on (``DonorFrames``); the other modes plan on the episode's own."""

    def __init__(self, planner, mode: str, donor=None):
        self.arm = Arm.parse(mode)  # mode: the case's, its arm's name (``cleaned-sequenced_oracle``)
        self.planner, self.mode, self.donor = planner, self.arm.mode, donor

    def __call__(self, env, case: Case, task: str) -> Instruction:
        if self.mode in PLANLESS_MODES:
            return Instruction(instruction=fuse(task, self.mode))
        if self.mode == "other_plan":
            if self.donor is None:
                raise ValueError("mode other_plan needs the donor task's first frame: give the Instructor a donor")
            frame = self.donor(case)
            planned_for, result = frame.task_id, self.planner.plan(frame.image, frame.task, frame.scene)
        else:
            image, scene = first_frame(env, self.planner.info, task)
            planned_for, result = case.task_id, self.planner.plan(image, task, scene)
        out = Instruction(instruction=task, plan_status=result.status, plan_raw=result.raw,
                          plan_findings=[f.code for f in result.findings], plan_cached=result.cached,
                          plan_error=result.error or result.degenerate, plan_task_id=planned_for,
                          plan_latency_s=result.latency_s)
        if result.plan is None:
            out.plan_fallback = True
            return out
        try:
            out.plan_cleaned = clean_plan(result.plan)
            out.plan_executable, out.plan_unexecutable = executability(out.plan_cleaned, env)
            if self.arm.sequenced:
                out.instruction = subgoal_instruction(task, self.arm.delivery, out.plan_cleaned.split(SEPARATOR)[0])
            else:
                out.instruction = fuse(task, self.mode, result.plan, out.plan_cleaned, init_state=case.init_state,
                                       seed=case.seed)
        except Exception as exc:  # noqa: BLE001 - the episode's error; what was planned stays on record
            raise InstructionFailed(out) from exc
        return out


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
