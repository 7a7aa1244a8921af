"""Demonstrations: the scripted reference policy plays freshly sampled scenes of every task.

Scenes come from LIBERO's own placement sampler (``LiberoEnv.reset_sampled``) with seeds of
their own namespace (``demo_seed``), never from the evaluation init states: evaluation stays on
LIBERO's 50 fixed init states, as every published result. Every sampled scene is compared with
the task's evaluation init states; one equal to any of them is dropped and counted. Each episode is played from the
sampled scene through the protocol's settle, with the bare task instruction; only successful
episodes are kept, and what was played, kept and refused is counted per task.

Robustness (DART-style noise injection): on a fraction of the scenes (``noisy_fraction``)
Gaussian noise of standard deviation ``noise`` is added to the 6 motion deltas the env receives,
while the recorded label stays the expert's own action, so the learner sees states off the
expert's path and the expert's way back. The scripted policy is closed-loop (its skills servo on
the scene), so it labels the states the noise led to.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from bridgelang.core.errors import Refusal
from bridgelang.core.seeds import DEMO, derive_seed
from bridgelang.envs import runtime
from bridgelang.envs.libero_env import LiberoEnv
from bridgelang.envs.protocol import DEFAULT_SIM, get_protocol
from bridgelang.envs.suites import get_task, init_states, tasks
from bridgelang.planners.scene import ScenePlanner
from bridgelang.policies.learned.dataset import MAX_TOKENS, DatasetWriter, Episode
from bridgelang.policies.learned.features import Layout, state_features, token_features
from bridgelang.policies.scripted.policy import ScriptedPolicy
from bridgelang.runner.rollout import play_steps, settle
from bridgelang.text.clean import clean_plan, subgoals_of
from bridgelang.text.fuse import template


def demo_seed(suite: str, task_id: int, k: int, seed: int) -> int:
    """The seed of demonstration scene ``k``: its own namespace, apart from the cases' scene seeds."""
    return derive_seed(DEMO, suite, task_id, k, seed)


@dataclass(frozen=True)
class CollectConfig:
    scenes: int = 20  # sampled scenes played per task
    seed: int = 0
    noise: float = 0.1  # std of the DART noise on the motion deltas
    noisy_fraction: float = 0.5
    protocol: str = "openvla"
    sim: str = DEFAULT_SIM
    # what the expert is told: "task" (the bare task sentence) or "plan" (the scene planner's
    # cleaned plan in the paper's template, executed clause by clause: each frame is labelled
    # with the clause in progress, the segments a subgoal-following policy is trained on)
    follow: str = "task"

    def __post_init__(self):
        if self.follow not in FOLLOW:
            raise ValueError(f"follow must be one of {', '.join(FOLLOW)}, got {self.follow!r}")

    def record(self) -> dict:
        """As collection.json records it; ``follow`` only where it is not the default, so a default
        collection's summary is what it was before the option existed."""
        out = dataclasses.asdict(self)
        if self.follow == "task":
            del out["follow"]
        return out


FOLLOW = ("task", "plan")
EVAL_STATE_TOLERANCE = 1e-6  # closer than this in every qpos coordinate counts as the same scene


@dataclass
class SceneCounts:
    """What a task's sampled scenes came to; summed over tasks (``total``), a collection's."""

    played: int = 0
    kept: int = 0
    failed: int = 0  # played to the step limit without success
    refused: int = 0
    errors: int = 0  # the env is rebuilt after each
    frames: int = 0  # in the kept episodes
    equal_to_eval_state: int = 0  # sampled scenes dropped: equal to an evaluation init state
    min_distance_to_eval: float = math.inf  # the closest any sampled scene came to one
    seconds: float = 0.0
    first_error: str | None = None

    @classmethod
    def total(cls, counts: list["SceneCounts"]) -> "SceneCounts":
        out = cls()
        for f in dataclasses.fields(cls):
            values = [getattr(c, f.name) for c in counts]
            if f.name == "min_distance_to_eval":
                setattr(out, f.name, min(values, default=math.inf))
            elif f.name == "first_error":
                out.first_error = next((v for v in values if v), None)
            else:
                setattr(out, f.name, sum(values))
        return out

    def to_dict(self, *, total: bool = False) -> dict:
        """As collection.json records it: a total has no seconds of its own (the collection's
        are beside it) and no first error; a task's first error only when there was one."""
        out = dataclasses.asdict(self)
        if total:
            del out["seconds"], out["first_error"]
        elif out["first_error"] is None:
            del out["first_error"]
        return out


@dataclass
class DemoCounts(SceneCounts):
    played_noisy: int = 0  # scenes played with DART noise on the motion deltas
    kept_noisy: int = 0
    no_plan: int = 0  # follow=plan: scenes with no plan, or whose plan the expert could not follow clause by clause

    def to_dict(self, *, total: bool = False) -> dict:
        out = super().to_dict(total=total)
        if not self.no_plan:  # a default collection's summary as before the count existed
            del out["no_plan"]
        return out


@dataclass
class Collection:
    """A collection's summary: written into the data set's meta/collection.json."""

    config: dict
    suites: list
    workers: int
    seconds: float
    totals: SceneCounts
    per_task: dict  # task key -> its SceneCounts
    extra: dict = dataclasses.field(default_factory=dict)  # what a kind of collection adds (recovery: its learner)

    def to_dict(self) -> dict:
        return {**self.extra, "config": self.config, "suites": self.suites, "workers": self.workers,
                "seconds": self.seconds, "totals": self.totals.to_dict(total=True),
                "per_task": {k: c.to_dict() for k, c in self.per_task.items()}}


def distance_to_eval_states(state: np.ndarray, eval_states: np.ndarray) -> float:
    """The smallest max-abs qpos difference between a sampled MuJoCo state and the task's
    evaluation init states (both ``sim.get_state().flatten()``: time, qpos, qvel)."""
    eval_states = np.asarray(eval_states, dtype=np.float64)
    nq = (eval_states.shape[1] - 1) // 2
    return float(np.min(np.max(np.abs(eval_states[:, 1:1 + nq] - state[1:1 + nq]), axis=1)))


def play_sampled_scenes(suite: str, task_id: int, seeds: list[int], play, counts: SceneCounts, *, protocol_name: str,
                        sim: str) -> list[Episode]:
    """The scene loop both collectors share: per seed a freshly sampled scene (dropped and
    counted if it equals an evaluation init state), the protocol's settle, the scene's tokens;
    then ``play(env, task, protocol, k, seed, initial, layout)`` plays it and returns the episode
    to keep, ``None`` for a failure, or ``False`` for a scene that yields nothing (it counts why
    itself). A refusal or an error is counted, the env rebuilt after an error, and the loop goes
    on. Returns the kept episodes, and counts them in ``counts``."""
    runtime.prepare()
    protocol, task = get_protocol(protocol_name), get_task(suite, task_id)
    eval_states = np.asarray(init_states(suite, task_id))
    kept: list[Episode] = []
    start = time.perf_counter()
    env = LiberoEnv(task, cameras=False, env_seed=protocol.env_seed, sim=sim)
    try:
        for k, seed in enumerate(seeds):
            counts.played += 1
            try:
                initial = env.reset_sampled(seed)
                distance = distance_to_eval_states(initial, eval_states)
                counts.min_distance_to_eval = min(counts.min_distance_to_eval, distance)
                if distance < EVAL_STATE_TOLERANCE:  # never train on an evaluation scene
                    counts.equal_to_eval_state += 1
                    continue
                settle(env, protocol)
                layout = Layout.of(env.scene)
                if len(layout.tokens) > MAX_TOKENS:
                    raise ValueError(f"{task.key} has {len(layout.tokens)} tokens, more than {MAX_TOKENS}")
                ep = play(env, task, protocol, k, seed, initial, layout)
            except Refusal:
                counts.refused += 1
                continue
            except Exception as exc:  # noqa: BLE001 - a broken episode is counted and the env rebuilt
                counts.errors += 1
                counts.first_error = counts.first_error or f"{type(exc).__name__}: {exc}"[:300]
                env.close()
                env = LiberoEnv(task, cameras=False, env_seed=protocol.env_seed, sim=sim)
                continue
            if ep is False:
                continue
            if ep is None:
                counts.failed += 1
                continue
            kept.append(ep)
            counts.kept += 1
            counts.frames += len(ep)
    finally:
        env.close()
    counts.seconds = round(time.perf_counter() - start, 1)
    return kept


def collect_task(suite: str, task_id: int, cfg: CollectConfig) -> tuple[list[Episode], DemoCounts]:
    """Play ``cfg.scenes`` sampled scenes of one task; (kept episodes, counts)."""

    def play(env, task, protocol, k, seed, initial, layout):
        noisy = is_noisy(k, cfg.noisy_fraction)
        plan = scene_plan(env.scene, task.language)
        told = task.language
        if cfg.follow == "plan":
            if not plan:
                counts.no_plan += 1
                return False
            told = template(task.language, plan)
        ep = Episode(suite, task_id, task.language, seed, cfg.noise if noisy else 0.0, layout.names, initial,
                     extra={"plan": plan})
        policy = ScriptedPolicy()
        policy.reset(told, seed, suite=suite)
        rng = np.random.default_rng(seed)
        skill_of_frame: list[int] = []

        def noise_and_record(obs, action):
            executed = action.copy()
            if noisy:
                executed[:6] = np.clip(executed[:6] + rng.normal(0.0, cfg.noise, 6), -1.0, 1.0)
            ep.add(state_features(env.scene), token_features(env.scene, layout), action, executed)
            skill_of_frame.append(policy.skill_index)
            return executed

        played = play_steps(env, policy, told, protocol.max_steps_for(suite), privileged=True,
                            before_step=noise_and_record)
        if not played.success:
            return None
        if cfg.follow == "plan":
            segments = plan_segments(policy, plan, skill_of_frame)
            if segments is None:  # the expert fell back to the task sentence: no clause labels
                counts.no_plan += 1
                return False
            ep.extra["segments"] = segments
        counts.kept_noisy += int(noisy)
        return ep

    seeds = [demo_seed(suite, task_id, k, cfg.seed) for k in range(cfg.scenes)]
    counts = DemoCounts(played_noisy=sum(is_noisy(k, cfg.noisy_fraction) for k in range(cfg.scenes)))
    kept = play_sampled_scenes(suite, task_id, seeds, play, counts, protocol_name=cfg.protocol, sim=cfg.sim)
    return kept, counts


def plan_segments(policy: ScriptedPolicy, plan: str, skill_of_frame: list[int]) -> list[dict] | None:
    """Where each of the plan's clauses starts in an episode the expert played from the plan:
    ``[{"clause": i, "start": frame}, ...]`` in frame order, one entry per run of frames of one
    skill (a clause the expert skipped has none; frames after the last skill count to it). None
    where the expert did not execute the plan clause by clause (it followed the task sentence, or
    the plan compiled to another number of skills than it has clauses)."""
    clauses = subgoals_of(plan)
    if policy.followed != "plan" or len(policy.skills) != len(clauses) or not skill_of_frame:
        return None
    segments: list[dict] = []
    for frame, skill in enumerate(skill_of_frame):
        clause = min(skill if skill is not None else 0, len(clauses) - 1)
        if not segments or segments[-1]["clause"] != clause:
            segments.append({"clause": clause, "start": frame})
    return segments


def scene_plan(scene, task: str) -> str | None:
    """The cleaned subgoals the scene planner writes for this settled scene (what a ``cleaned``
    episode of it would append), kept with the demonstration for training on plans; None where it
    makes none."""
    result = ScenePlanner().plan(None, task, scene)
    return clean_plan(result.plan) if result.plan is not None else None


def is_noisy(k: int, fraction: float) -> bool:
    """Scenes 0, 1, 2, ... get noise evenly spread at ``fraction`` (0.5: every second one)."""
    return fraction > 0 and (k * fraction) % 1.0 >= 1.0 - fraction - 1e-9


def _collect_one(args):
    return args[:2], collect_task(*args)


def collect_into(root, suites: list[str], jobs: list[tuple], worker, counts_type: type, workers: int, progress=None,
                 config: dict | None = None, extra: dict | None = None) -> Collection:
    """Run ``worker`` over (suite, task_id, cfg) jobs in pinned processes, writing their episodes
    into a new data set at ``root`` in job order, and close it with the collection's summary."""
    writer, per_task, start = DatasetWriter(root), {}, time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, initializer=_pin_worker) as pool:
        for (suite, task_id), (episodes, counts) in pool.map(worker, jobs):
            for ep in episodes:
                writer.write(ep)
            per_task[f"{suite}-t{task_id:02d}"] = counts
            if progress is not None:
                progress(suite, task_id, counts)
    summary = Collection(config=dict(config or {}), suites=list(suites), workers=workers, seconds=round(time.perf_counter() - start, 1),
                         totals=counts_type.total(list(per_task.values())), per_task=per_task, extra=dict(extra or {}))
    writer.close(summary.to_dict())
    return summary


def collect(root, suites: list[str], cfg: CollectConfig, workers: int = 2, progress=None) -> Collection:
    """Collect every task of ``suites`` into the data set at ``root``; returns the collection summary."""
    jobs = [(s, t.task_id, cfg) for s in suites for t in tasks(s)]
    return collect_into(root, suites, jobs, _collect_one, DemoCounts, workers, progress, config=cfg.record())


def _pin_worker() -> None:
    """One thread per worker process, each on its own core (as the bench's xdist workers)."""
    runtime.prepare()
    ident = multiprocessing.current_process()._identity
    if ident:
        runtime.pin_to_core(ident[0] - 1)
