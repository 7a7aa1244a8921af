"""A plan delivered one subgoal at a time, with replanning: the sequenced arms' episode logic.

The first frame's plan is cleaned once (``runner.instruct``); its clauses are the subgoals. The
policy is told the first (``text.fuse.subgoal_instruction``: alone for delivery ``sequenced``,
after the task sentence for ``sequenced_task``) and the next one when a detector counts the
current one done:

- ``oracle`` (labelled oracle, like the scene planner): the subgoal's predicate on the
  privileged scene after every step (``grounding.predicates``), counted done once it has held
  for ``hold_steps`` steps in a row (a placement settles, the hand lets go); a grasp also counts
  done once the placement that follows it holds;
- ``stall`` (non-privileged): the hand made no progress over ``stall_window`` steps
  (``runner.stall``, proprioception only): the subgoal counts done (``on_stall=advance``) or
  the planner is asked again (``on_stall=replan``; it advances once ``max_plans`` is spent).

Replanning: when no subgoal was counted done for ``replan_after`` steps (after the last one,
too, while the episode goes on), the planner is called again on the current frame and its plan
replaces the rest. At most ``max_plans`` calls an episode, the first frame's included. Every
call (step, trigger, latency, text, cleaned plan), every instruction (from which step, why,
how the policy got it) and every subgoal done is recorded (``core.record.SequencedLog``).

A new instruction reaches the policy through ``set_instruction`` where it has one (no reset:
a server gets it in the instruction field of its next request); otherwise through ``reset``
with the case's seed, recorded as such.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from bridgelang.core.case import Arm, Case
from bridgelang.core.record import SequencedLog
from bridgelang.grounding.predicates import PredicateError, Watch, clause_predicates, holds
from bridgelang.options import coerce, filled, option
from bridgelang.runner.instruct import FIRST_FRAME_CAMERA
from bridgelang.runner.stall import StallRule, StallWatch
from bridgelang.text.clean import clean_plan, subgoals_of
from bridgelang.text.fuse import subgoal_instruction

DETECTOR_KINDS = {"oracle": "oracle", "stall": "non-privileged"}
ON_STALL = ("advance", "replan")


@dataclass(frozen=True)
class SequencingOptions:
    """``--sequencing-option KEY=VALUE``: what a sequenced arm's detectors and replanning do."""

    hold_steps: int = option(5, help="oracle: steps in a row a subgoal's predicate must hold to count done")
    stall_window: int = option(20, help="stall rule: steps without progress of the hand that make a stall")
    stall_distance: float = option(0.01, help="stall rule: m the hand must move within the window to progress")
    stall_angle: float = option(0.05, help="stall rule: rad the hand must turn within the window to progress")
    stall_gripper: float = option(0.002, help="stall rule: m a finger joint must travel within the window to progress")
    on_stall: str = option("advance", help="what a stall does under detector stall: advance (the subgoal counts done) "
                                            "or replan")
    replan_after: int = option(150, help="steps with no subgoal done after which the planner is asked again with the "
                                         "current frame (0: never)")
    max_plans: int = option(3, help="planner calls per episode, the first frame's included")

    def __post_init__(self):
        if self.on_stall not in ON_STALL:
            raise ValueError(f"on_stall must be one of {', '.join(ON_STALL)}, got {self.on_stall!r}")
        if self.replan_after < 0:
            raise ValueError(f"replan_after must be >= 0 (0: never), got {self.replan_after}")
        if self.hold_steps < 1:
            raise ValueError(f"hold_steps must be >= 1, got {self.hold_steps}")
        if self.max_plans < 1:
            raise ValueError(f"max_plans must be >= 1 (the first frame's plan), got {self.max_plans}")
        self.rule  # noqa: B018 - the stall rule checks its own fields

    @property
    def rule(self) -> StallRule:
        return StallRule(self.stall_window, self.stall_distance, self.stall_angle, self.stall_gripper)


def sequencing_options(given: dict | None) -> SequencingOptions:
    return coerce(SequencingOptions, given, "sequencing")


def tell(policy, text: str, seed: int, suite: str) -> str:
    """Give the policy a new instruction mid-episode; returns how ("set_instruction" or "reset")."""
    setter = getattr(policy, "set_instruction", None)
    if setter is not None:
        setter(text)
        return "set_instruction"
    policy.reset(text, seed, suite=suite)
    return "reset"


def current_frame(env, info, task: str):
    """(image, scene) the planner gets now, as it got the first frame's (``instruct.first_frame``);
    a camera turned off after the first frame renders this one."""
    image = None
    if info.needs_image:
        render = getattr(env, "render_now", None)
        if render is not None:
            render()
        image = env.observation(task, privileged=False).images.get(FIRST_FRAME_CAMERA)
    return image, (env.scene if info.privileged else None)


class Sequencer:
    """One sequenced episode's subgoals, detector and planner calls (see the module docstring).

    ``first`` is what ``runner.instruct.Instructor`` made of the first frame: its cleaned plan
    gives the subgoals, its instruction is what the policy was reset with."""

    def __init__(self, arm: Arm, case: Case, task: str, first, planner, policy, options: SequencingOptions,
                 timers=None, cameras_after: bool = False):
        if not arm.sequenced:
            raise ValueError(f"arm {arm.name!r} is not sequenced; a Sequencer delivers sequenced arms only")
        self.arm, self.case, self.task, self.planner, self.policy = arm, case, task, planner, policy
        self.options, self.timers, self.cameras_after = options, timers, cameras_after
        self.current = first.instruction
        self.stall = StallWatch(options.rule)
        self.plans: list[dict] = [_plan_entry(0, "first frame", first.plan_latency_s, None, first.plan_cached,
                                              first.plan_status, first.plan_raw, first.plan_cleaned, first.plan_error)]
        self.instructions = [{"step": 0, "text": first.instruction, "plan": 0, "subgoal": 0 if first.plan_cleaned else None,
                              "reason": "start", "via": "reset"}]
        self.done: list[dict] = []
        self.subgoals = subgoals_of(first.plan_cleaned) if not first.plan_fallback else []
        self.index, self.plan_index, self.last_progress = 0, 0, 0
        self.predicates, self.watch, self.holding_since = None, Watch(), None
        self.note = None if self.subgoals else "no usable first plan: the policy got the task alone until a replan"

    # -- the loop's hooks -------------------------------------------------------------------
    def observe(self, obs) -> None:
        """Called with every observation, before the policy acts on it: the hand's trace."""
        self.stall.add(obs.eef_pos, getattr(obs, "eef_quat", None), getattr(obs, "gripper_qpos", None))

    def after_step(self, env, step: int) -> None:
        """Called after the settle (step 0) and after every step: count subgoals done, advance,
        replan when stuck."""
        if self.subgoals and self.index < len(self.subgoals):
            if self.arm.detector == "oracle":
                self._oracle(env, step)
            elif self.stall.stalled():
                self._stalled(env, step)
        if self._stuck(step):
            self.replan(env, step, f"no subgoal done for {self.options.replan_after} steps")

    def log(self) -> SequencedLog:
        return SequencedLog(delivery=self.arm.delivery, detector=self.arm.detector,
                            detector_kind=DETECTOR_KINDS[self.arm.detector], options=filled(self.options),
                            plans=list(self.plans), instructions=list(self.instructions), done=list(self.done),
                            note=self.note)

    # -- detectors --------------------------------------------------------------------------
    def _oracle(self, env, step: int) -> None:
        if self.predicates is None:
            self.predicates = clause_predicates(env.scene, self.subgoals)
            unreadable = [str(p) for p in self.predicates if isinstance(p, PredicateError)]
            if unreadable:
                self.plans[self.plan_index]["oracle_unreadable"] = unreadable
        advanced = False
        while self.index < len(self.subgoals) and (which := self._holds(env.scene, self.index)):
            self.holding_since = step if self.holding_since is None else self.holding_since
            if step - self.holding_since + 1 < self.options.hold_steps:
                break
            since = self.holding_since
            self._count_done(step, "oracle")
            if which == "next":  # the placement has held as long: it counts on its own clock
                self.holding_since = since
            advanced = True
        else:
            self.holding_since = None
        if advanced:
            self._deliver_current(step, "done")

    def _holds(self, scene, i: int) -> str | None:
        """"own" when subgoal ``i``'s predicate holds, "next" when it is a grasp whose placement
        (the next subgoal) holds, else None."""
        mine = self.predicates[i]
        if isinstance(mine, PredicateError):
            return None
        if holds(scene, mine, self.watch):
            return "own"
        nxt = self.predicates[i + 1] if i + 1 < len(self.predicates) else None
        grasp = all(p.verb == "pick" for p in mine)
        if grasp and nxt is not None and not isinstance(nxt, PredicateError):
            picked = {o for p in mine for o in p.objects}
            if picked <= {o for p in nxt if p.verb == "place" for o in p.objects} and holds(scene, nxt):
                return "next"  # the grasp was for this placement, and it holds
        return None

    def _stalled(self, env, step: int) -> None:
        self.stall.clear()
        if self.options.on_stall == "replan" and len(self.plans) < self.options.max_plans:
            self.replan(env, step, f"stall: the hand made no progress for {self.options.stall_window} steps")
            return
        self._count_done(step, "stall")
        self._deliver_current(step, "stall")

    def _count_done(self, step: int, by: str) -> None:
        self.done.append({"step": step, "plan": self.plan_index, "subgoal": self.index,
                          "text": self.subgoals[self.index], "by": by})
        self.index += 1
        self.last_progress = step
        self.watch, self.holding_since = Watch(), None

    def _deliver_current(self, step: int, reason: str) -> None:
        """Tell the policy the current subgoal; after the last one it keeps the last instruction."""
        if self.index >= len(self.subgoals):
            return
        self._tell(step, subgoal_instruction(self.task, self.arm.delivery, self.subgoals[self.index]), reason)

    def _tell(self, step: int, text: str, reason: str) -> None:
        timer = self.timers.policy if self.timers is not None else _Null()
        with timer:
            via = tell(self.policy, text, self.case.scene_seed, self.case.suite)
        self.current = text
        self.stall.clear()
        self.instructions.append({"step": step, "text": text, "plan": self.plan_index,
                                  "subgoal": self.index, "reason": reason, "via": via})

    # -- replanning -------------------------------------------------------------------------
    def _stuck(self, step: int) -> bool:
        after = self.options.replan_after
        return bool(after) and step - self.last_progress >= after and len(self.plans) < self.options.max_plans

    def replan(self, env, step: int, trigger: str) -> None:
        """Ask the planner again on the current frame; a usable plan replaces the rest."""
        self.last_progress = step  # a failed call is not retried at every step
        timer = self.timers.plan if self.timers is not None else _Null()
        with timer:
            image, scene = current_frame(env, self.planner.info, self.task)
            start = time.perf_counter()
            result = self.planner.plan(image, self.task, scene)
            wall = time.perf_counter() - start
            if self.planner.info.needs_image and not self.cameras_after:
                env.set_cameras(False)
        cleaned = clean_plan(result.plan) if result.plan is not None else None
        self.plans.append(_plan_entry(step, trigger, result.latency_s, wall, result.cached, result.status, result.raw,
                                      cleaned, result.error or result.degenerate))
        subgoals = subgoals_of(cleaned)
        if not subgoals:
            return  # nothing usable: the policy keeps its instruction, and the entry says why
        self.subgoals, self.index, self.plan_index = subgoals, 0, len(self.plans) - 1
        self.predicates, self.watch, self.holding_since, self.note = None, Watch(), None, None
        self._tell(step, subgoal_instruction(self.task, self.arm.delivery, subgoals[0]), "replan")


def _plan_entry(step, trigger, latency_s, wall_s, cached, status, raw, cleaned, error) -> dict:
    return {"step": step, "trigger": trigger, "latency_s": latency_s, "wall_s": wall_s, "cached": cached,
            "status": status, "raw": raw, "cleaned": cleaned, "subgoals": subgoals_of(cleaned), "error": error}


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
