"""The episode loop: the one place where a policy acts and the simulator steps.

``play_steps`` is the loop every episode goes through: the bench's (``run_episode``), the
demonstrations' and the recovery demonstrations' (``demos``). Per step: observe, ask the
policy, optionally change what is executed (``before_step``: the demonstrations' noise and
recording), step, check success, then ``after_step`` (a video recorder, a takeover rule); it
stops at the first success, at the step limit, or when ``after_step`` says so.

``run_episode`` is a bench episode under a protocol: the seeded reset and the settle, the
instruction computed once on the settled first frame (``runner.instruct``), the loop, and an
``Outcome``, with the partial credit the evaluator watched (``ProgressWatch``: each conjunct of
the task's goal after every step). A sequenced arm's instruction changes during the loop
(``runner.sequencing.Sequencer``: it sees each observation and acts after each step); its log
is part of the outcome. An exception inside the episode (policy, planner or simulator) ends that episode
with status ``error`` and its reason; a ``Refusal`` from the policy ends it as a failure with
status ``refused``. Neither ends the run.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Callable

import numpy as np

from bridgelang.core.case import Case
from bridgelang.core.errors import Refusal
from bridgelang.core.record import SequencedLog, TrajectoryFeatures
from bridgelang.envs.protocol import SETTLE_ACTION, Protocol
from bridgelang.runner.instruct import Instruction, InstructionFailed
from bridgelang.runner.sequencing import Sequencer, SequencingOptions
from bridgelang.runner.trajectory import trajectory_features, trajectory_hash

BeforeStep = Callable[[object, np.ndarray], np.ndarray]  # (observation, policy's action) -> action executed
AfterStep = Callable[[object, int, np.ndarray], object]  # (env, steps so far, action) -> truthy to stop


@dataclass
class Timer:
    """Accumulates seconds spent in one part of the loop."""

    total: float = 0.0

    def __enter__(self):
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.total += time.perf_counter() - self._t


@dataclass
class Timers:
    sim: Timer = field(default_factory=Timer)
    policy: Timer = field(default_factory=Timer)
    plan: Timer = field(default_factory=Timer)


@dataclass
class Played:
    """What ``play_steps`` saw: kept as it goes, so an episode cut by an exception keeps it."""

    steps: int = 0
    success: bool = False
    stopped: bool = False  # ``after_step`` ended the loop
    eef: list = field(default_factory=list)  # end-effector position before each action
    actions: list = field(default_factory=list)  # each action the policy gave


def play_steps(env, policy, instruction: str | Sequencer, max_steps: int, *, privileged: bool,
               played: Played | None = None, timers: Timers | None = None, before_step: BeforeStep | None = None,
               after_step: AfterStep | None = None) -> Played:
    """Run ``policy`` on ``env`` for at most ``max_steps`` steps (see the module docstring).
    ``instruction``: the text of every step, or a sequencer whose current text each step reads."""
    played = played if played is not None else Played()
    timers = timers or Timers()
    sequencer = None if isinstance(instruction, str) else instruction
    for t in range(max_steps):
        obs = env.observation(instruction if sequencer is None else sequencer.current, privileged=privileged)
        if sequencer is not None:
            sequencer.observe(obs)
        played.eef.append(np.array(obs.eef_pos, dtype=np.float64))
        with timers.policy:
            action = np.asarray(policy.act(obs), dtype=np.float64)
        played.actions.append(action)
        executed = before_step(obs, action) if before_step is not None else action
        with timers.sim:
            env.step(executed)
            done = env.success()
        played.steps = t + 1
        stop = after_step(env, t + 1, action) if after_step is not None else False
        if done:
            played.success = True
            return played
        if stop:
            played.stopped = True
            return played
    return played


@dataclass
class GoalWatch:
    """The first step at which another task's goal held in the episode's scene: the probe's
    shortcut (``envs.suites``). The evaluator reads that goal; the policy never does."""

    bddl_path: str
    first_step: int | None = None

    def __call__(self, env, step: int) -> None:
        if self.first_step is None and env.goal_holds(self.bddl_path):
            self.first_step = step


@dataclass
class ProgressWatch:
    """Partial credit: each conjunct of the episode's own goal after the settle (step 0) and after
    every step (``env.goal_conjuncts_hold``). The evaluator reads the goal; the policy never
    does, and nothing here feeds back into what is played."""

    first_steps: list | None = None  # per conjunct, the first step it held
    held_now: int = 0
    held_most: int = 0

    def __call__(self, env, step: int) -> None:
        held = env.goal_conjuncts_hold()
        if self.first_steps is None:
            self.first_steps = [None] * len(held)
        for i, holds in enumerate(held):
            if holds and self.first_steps[i] is None:
                self.first_steps[i] = step
        self.held_now = sum(held)
        self.held_most = max(self.held_most, self.held_now)

    def fields(self) -> dict:
        """The record's progress fields; all None when nothing was watched or the goal is empty."""
        if not self.first_steps:
            return {"progress": None, "progress_max": None, "goal_first_steps": None}
        n = len(self.first_steps)
        return {"progress": self.held_now / n, "progress_max": self.held_most / n, "goal_first_steps": list(self.first_steps)}


@dataclass
class Outcome:
    """How a bench episode ended: the record's outcome fields."""

    scene_seed: int
    started_at: str
    success: bool = False
    steps: int = 0
    first_success_step: int | None = None
    shortcut_step: int | None = None  # the first step the scene's own task's goal held (probe suites)
    progress: float | None = None  # ProgressWatch.fields
    progress_max: float | None = None
    goal_first_steps: list | None = None
    status: str = "ok"
    error: str | None = None
    trajectory_hash: str | None = None
    trajectory: TrajectoryFeatures | None = None
    sequenced: SequencedLog | None = None  # a sequenced arm's log (runner.sequencing)
    plan_s: float = 0.0
    policy_s: float = 0.0
    sim_s: float = 0.0
    wall_s: float = 0.0


Instruct = Callable[[object, Case, str], Instruction]  # (env on the settled first frame, case, task) -> instruction


def run_episode(env, policy, case: Case, task: str, max_steps: int, protocol: Protocol,
                instruct: Instruct | None = None, on_step=None, shortcut: str = "", planner=None,
                sequencing: SequencingOptions | None = None) -> tuple[Instruction, Outcome]:
    """Play ``case`` with ``policy``: (the instruction it was given, how it ended).

    ``instruct``, when given, runs once on the settled first frame, before the first action,
    and says what the policy is told (the task alone without it). ``on_step(env)``, when given,
    runs after the settle and after every step (a video recorder). ``shortcut``, a BDDL file:
    its goal is checked after every step and the first step it held recorded. A sequenced
    case's arm needs the ``planner`` (it replans) and the ``sequencing`` options."""
    outcome = Outcome(scene_seed=case.scene_seed,
                      started_at=datetime.now(timezone.utc).isoformat(timespec="milliseconds"))
    instruction = Instruction(instruction=task)
    start, timers, played = time.perf_counter(), Timers(), Played()
    watch = GoalWatch(shortcut) if shortcut else None
    progress = ProgressWatch()
    sequencer = None
    try:
        arm = case.arm
        if arm.sequenced and (planner is None or sequencing is None):
            raise ValueError(f"arm {arm.name!r} is sequenced: run_episode needs the planner and the sequencing options")
        instruction = _settle_and_instruct(env, policy, case, task, protocol, timers, instruct, on_step)
        progress(env, 0)
        with timers.policy:
            policy.reset(instruction.instruction, outcome.scene_seed, suite=case.suite)
        if arm.sequenced:
            sequencer = Sequencer(arm, case, task, instruction, planner, policy, sequencing, timers,
                                  cameras_after=policy.info.needs_cameras or on_step is not None)
            sequencer.after_step(env, 0)
        play_steps(env, policy, sequencer or instruction.instruction, max_steps, privileged=policy.info.privileged,
                   played=played, timers=timers, after_step=_after_step(on_step, watch, progress, sequencer))
    except InstructionFailed as exc:
        instruction = exc.instruction
        outcome.status, outcome.error = "error", _reason(exc.__cause__ or exc)
    except Refusal as exc:
        outcome.status, outcome.error = "refused", str(exc)
    except Exception as exc:  # noqa: BLE001 - any failure is recorded, the run goes on
        outcome.status, outcome.error = "error", _reason(exc)
    outcome.steps, outcome.success = played.steps, played.success
    outcome.sequenced = sequencer.log() if sequencer is not None else None
    outcome.shortcut_step = watch.first_step if watch is not None else None
    for name, value in progress.fields().items():
        setattr(outcome, name, value)
    outcome.first_success_step = played.steps if played.success else None
    if played.eef:
        outcome.trajectory = trajectory_features(played.eef, played.actions)
    if outcome.status != "error":
        outcome.trajectory_hash = trajectory_hash(played.actions, env.state_digest())
    outcome.sim_s, outcome.policy_s, outcome.plan_s = timers.sim.total, timers.policy.total, timers.plan.total
    outcome.wall_s = time.perf_counter() - start
    return instruction, outcome


def _after_step(on_step, watch: GoalWatch | None, progress: ProgressWatch, sequencer: Sequencer | None = None):
    def after(env, step, action):
        progress(env, step)
        if watch is not None:
            watch(env, step)
        if on_step is not None:
            on_step(env)
        if sequencer is not None:
            sequencer.after_step(env, step)

    return after


def _settle_and_instruct(env, policy, case: Case, task: str, protocol: Protocol, timers: Timers, instruct,
                         on_step) -> Instruction:
    with timers.sim:
        reset_and_settle(env, case.init_state, case.scene_seed, protocol)
    instruction = Instruction(instruction=task)
    if instruct is not None:
        with timers.plan:
            instruction = instruct(env, case, task)
    if on_step is not None:
        on_step(env)
    elif not policy.info.needs_cameras:
        env.set_cameras(False)  # the planner has had its first frame; rendering costs ~170 ms a step
    return instruction


def reset_and_settle(env, init_state: int, scene_seed: int, protocol: Protocol) -> None:
    """The protocol's start of an episode: the seeded reset to the init state, then let objects
    land (they start ~7 cm up) with the settle action."""
    env.reset(init_state, scene_seed)
    settle(env, protocol)


def settle(env, protocol: Protocol) -> None:
    for _ in range(protocol.settle_steps):
        env.step(SETTLE_ACTION)


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}\n{_short_traceback()}"


def _short_traceback(limit: int = 4) -> str:
    return "".join(traceback.format_exc(limit=-limit)).strip()[-1500:]
