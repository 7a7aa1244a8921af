"""Recovery demonstrations: the expert takes over from states the learned policy reached.

Behaviour cloning on the expert's own paths never shows the learner a way back from its own
mistakes; watched, the learned-state policy closes the gripper a few centimetres short of an
object and never grasps again. HG-DAgger's answer is an expert that takes control when the
learner goes wrong and is recorded only while it has control. Here that expert is the scripted
reference policy, which compiles the instruction afresh and servos on the scene, so it can
start from a state it did not reach itself.

Per freshly sampled scene (its own seed namespace, never an evaluation init state; checked as
in ``collect``): the learner plays the bare instruction and control passes to the expert at the
first of

- a *missed grasp*: the learner has held the gripper closed ``CLOSE_STEPS + 5`` steps and the
  fingers are shut on nothing (``gripper_gap() < MIN_HELD_GAP``);
- a random step in ``[earliest, latest_fraction * step limit)``, once the hand is empty; with
  ``while_holding``, at that step whatever the hand holds: the expert starts from the held object
  (its fingers taken as closed on it), which is where a learner that grasped and then stalls
  (the book held to the step limit) needs a way on.

The expert resumes (``ScriptedPolicy(resume=True)``): a step whose object already rests where
it goes is skipped, so after the learner has put one object away the expert goes on to the
next instead of picking the first again (which would contradict the demonstrations of the
task's next step). With ``resume=False`` control never passes once the learner has let go of
an object it held. A scene where the learner succeeds (or, without resume, lets go) before any
switch yields nothing; both are counted.
Only the expert's segment is recorded (the learner's states carry no expert label), and it is
kept only if the expert then completes the task within the step limit (plus ``extra_steps``: a
takeover late in a long task, libero_goal t03's drawer then bowl, otherwise fails for time, not
for want of a way on; the step limit is the evaluation's rule, not the label's).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bridgelang.core.seeds import RECOVERY, derive_seed
from bridgelang.demos.collect import Collection, SceneCounts, collect_into, play_sampled_scenes
from bridgelang.envs.protocol import DEFAULT_SIM
from bridgelang.envs.suites import tasks
from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, sha256
from bridgelang.policies.learned.dataset import Episode
from bridgelang.policies.learned.features import state_features, token_features
from bridgelang.policies.learned.policy import LearnedStatePolicy
from bridgelang.policies.scripted.policy import ScriptedPolicy
from bridgelang.policies.scripted.skills import CLOSE_STEPS, MIN_HELD_GAP
from bridgelang.runner.rollout import play_steps


def recovery_seed(suite: str, task_id: int, k: int, seed: int) -> int:
    """The seed of recovery scene ``k``: a namespace apart from the demonstrations' and the cases'."""
    return derive_seed(RECOVERY, suite, task_id, k, seed)


@dataclass(frozen=True)
class RecoveryConfig:
    checkpoint: str = ""  # the learner whose states the expert takes over ("" = the shipped one)
    scenes: int = 20  # sampled scenes per task
    seed: int = 0
    replan: int = 6  # the learner plays as evaluated
    earliest: int = 20  # the random switch step falls in [earliest, latest_fraction * step limit)
    latest_fraction: float = 0.6
    resume: bool = True  # the expert skips steps already done; else no switch after a let-go
    while_holding: bool = False  # the random switch also when the hand holds an object
    extra_steps: int = 0  # the expert may finish this many steps past the step limit
    protocol: str = "openvla"
    sim: str = DEFAULT_SIM


@dataclass
class RecoveryCounts(SceneCounts):
    switched_missed_grasp: int = 0  # control passed at a missed grasp
    switched_random: int = 0  # ... at the random step
    switched_holding: int = 0  # ... at the random step, an object in the hand (while_holding)
    learner_succeeded: int = 0  # no switch: the learner finished the task first
    learner_let_go: int = 0  # no switch: the learner put an object down first (without resume)
    no_switch: int = 0  # no switch and no success within the step limit


class SwitchRule:
    """When control passes from the learner to the expert (see the module's docstring)."""

    def __init__(self, random_step: int, after_let_go: bool = False, while_holding: bool = False):
        self.random_step = random_step
        self.after_let_go = after_let_go
        self.while_holding = while_holding
        self.closed_for = 0
        self.held = False
        self.let_go = False
        self.missed_after = CLOSE_STEPS + 5

    def update(self, scene, step: int, action) -> str | None:
        """After the learner's ``action`` at ``step``: the switch's reason, or None to go on."""
        closed = action[6] > 0
        self.closed_for = self.closed_for + 1 if closed else 0
        gap = scene.gripper_gap()
        holding = gap > MIN_HELD_GAP and any(scene.gripper_touches(o) for o in scene.objects)
        if holding and closed:
            self.held = True
        elif self.held and not closed:
            self.let_go = True
        if self.let_go and not self.after_let_go:
            return None
        if self.closed_for >= self.missed_after and gap < MIN_HELD_GAP:
            return "missed_grasp"
        if step >= self.random_step and (self.while_holding or not holding):
            return "holding" if holding else "random"
        return None


def recover_task(suite: str, task_id: int, cfg: RecoveryConfig) -> tuple[list[Episode], RecoveryCounts]:
    """Play ``cfg.scenes`` sampled scenes of one task with a takeover each; (kept episodes, counts)."""
    learner = LearnedStatePolicy(checkpoint=cfg.checkpoint, replan=cfg.replan)
    counts = RecoveryCounts()

    def play(env, task, protocol, k, seed, initial, layout):
        limit = protocol.max_steps_for(suite)
        rng = np.random.default_rng(seed)
        rule = SwitchRule(int(rng.integers(cfg.earliest, max(cfg.earliest + 1, int(cfg.latest_fraction * limit)))),
                          after_let_go=cfg.resume, while_holding=cfg.while_holding)
        reason = None

        def takeover(env, step, action):
            nonlocal reason
            reason = rule.update(env.scene, step, action)
            return reason is not None or (rule.let_go and not cfg.resume)

        learner.reset(task.language, seed, suite=suite)
        learned = play_steps(env, learner, task.language, limit, privileged=True, after_step=takeover)
        if learned.success or reason is None:
            gave_up = rule.let_go and not cfg.resume
            outcome = "learner_succeeded" if learned.success else "learner_let_go" if gave_up else "no_switch"
            setattr(counts, outcome, getattr(counts, outcome) + 1)
            return False
        setattr(counts, f"switched_{reason}", getattr(counts, f"switched_{reason}") + 1)
        ep = Episode(suite, task_id, task.language, seed, 0.0, layout.names, initial,
                     extra={"source": "recovery", "switch_step": learned.steps, "switch_reason": reason})
        expert = ScriptedPolicy(resume=cfg.resume)
        expert.reset(task.language, seed, suite=suite)
        if reason == "holding":
            expert.take_over_holding()

        def record(obs, action):
            ep.add(state_features(env.scene), token_features(env.scene, layout), action, action)
            return action

        played = play_steps(env, expert, task.language, limit + cfg.extra_steps - learned.steps, privileged=True,
                            before_step=record)
        return ep if played.success else None

    seeds = [recovery_seed(suite, task_id, k, cfg.seed) for k in range(cfg.scenes)]
    kept = play_sampled_scenes(suite, task_id, seeds, play, counts, protocol_name=cfg.protocol, sim=cfg.sim)
    return kept, counts


def _recover_one(args):
    return args[:2], recover_task(*args)


def collect_recovery(root, suites: list[str], cfg: RecoveryConfig, workers: int = 2, progress=None) -> Collection:
    """Recovery episodes for every task of ``suites`` into the data set at ``root``; the summary."""
    checkpoint = NAMED.get(cfg.checkpoint) or cfg.checkpoint or str(DEFAULT)
    jobs = [(s, t.task_id, cfg) for s in suites for t in tasks(s)]
    learner = {"kind": "recovery (expert takeover from the learner's states)",
               "learner_weights_sha256": sha256(Path(checkpoint) / "model.pt")}
    return collect_into(root, suites, jobs, _recover_one, RecoveryCounts, workers, progress, config=asdict(cfg),
                        extra=learner)
