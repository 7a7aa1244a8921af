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
from bridgelang.policies.learned.dataset import MAX_TOKENS, DatasetWriter, Episode
from bridgelang.policies.learned.features import Layout, state_features, token_features
from bridgelang.policies.scripted.policy import ScriptedPolicy
from bridgelang.runner.rollout import play_steps, settle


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


EVAL_STATE_TOLERANCE = 1e-6  # closer than this in every qpos coordinate counts as the same scene


def distance_to_eval_states(state: np.ndarray, eval_states: np.ndarray) -> float:
    """The smallest max-abs qpos difference between a sampled MuJoCo state and the task's
    evaluation init states (both ``sim.get_state().flatten()``: time, qpos, qvel)."""
    eval_states = np.asarray(eval_states, dtype=np.float64)
    nq = (eval_states.shape[1] - 1) // 2
    return float(np.min(np.max(np.abs(eval_states[:, 1:1 + nq] - state[1:1 + nq]), axis=1)))


def play_sampled_scenes(suite: str, task_id: int, seeds: list[int], play, counts: dict, *, protocol_name: str,
                        sim: str) -> list[Episode]:
    """The scene loop both collectors share: per seed a freshly sampled scene (dropped and
    counted if it equals an evaluation init state), the protocol's settle, the scene's tokens;
    then ``play(env, task, protocol, k, seed, initial, layout)`` plays it and returns the episode
    to keep, ``None`` for a failure, or ``False`` for a scene that yields nothing (it counts why
    itself). A refusal or an error is counted, the env rebuilt after an error, and the loop goes
    on. Returns the kept episodes; ``counts`` gains played, kept, failed, refused, errors, frames,
    equal_to_eval_state, min_distance_to_eval and seconds."""
    runtime.prepare()
    protocol, task = get_protocol(protocol_name), get_task(suite, task_id)
    for key in ("played", "kept", "failed", "refused", "errors", "frames", "equal_to_eval_state"):
        counts.setdefault(key, 0)
    counts.setdefault("min_distance_to_eval", float("inf"))
    eval_states = np.asarray(init_states(suite, task_id))
    kept: list[Episode] = []
    start = time.perf_counter()
    env = LiberoEnv(task, cameras=False, env_seed=protocol.env_seed, sim=sim)
    try:
        for k, seed in enumerate(seeds):
            counts["played"] += 1
            try:
                initial = env.reset_sampled(seed)
                distance = distance_to_eval_states(initial, eval_states)
                counts["min_distance_to_eval"] = min(counts["min_distance_to_eval"], distance)
                if distance < EVAL_STATE_TOLERANCE:  # never train on an evaluation scene
                    counts["equal_to_eval_state"] += 1
                    continue
                settle(env, protocol)
                layout = Layout.of(env.scene)
                if len(layout.tokens) > MAX_TOKENS:
                    raise ValueError(f"{task.key} has {len(layout.tokens)} tokens, more than {MAX_TOKENS}")
                ep = play(env, task, protocol, k, seed, initial, layout)
            except Refusal:
                counts["refused"] += 1
                continue
            except Exception as exc:  # noqa: BLE001 - a broken episode is counted and the env rebuilt
                counts["errors"] += 1
                counts.setdefault("first_error", f"{type(exc).__name__}: {exc}"[:300])
                env.close()
                env = LiberoEnv(task, cameras=False, env_seed=protocol.env_seed, sim=sim)
                continue
            if ep is False:
                continue
            if ep is None:
                counts["failed"] += 1
                continue
            kept.append(ep)
            counts["kept"] += 1
            counts["frames"] += len(ep)
    finally:
        env.close()
    counts["seconds"] = round(time.perf_counter() - start, 1)
    return kept


def collect_task(suite: str, task_id: int, cfg: CollectConfig) -> tuple[list[Episode], dict]:
    """Play ``cfg.scenes`` sampled scenes of one task; (kept episodes, counts)."""

    def play(env, task, protocol, k, seed, initial, layout):
        noisy = is_noisy(k, cfg.noisy_fraction)
        ep = Episode(suite, task_id, task.language, seed, cfg.noise if noisy else 0.0, layout.names, initial)
        policy = ScriptedPolicy()
        policy.reset(task.language, seed, suite=suite)
        rng = np.random.default_rng(seed)

        def noise_and_record(obs, action):
            executed = action.copy()
            if noisy:
                executed[:6] = np.clip(executed[:6] + rng.normal(0.0, cfg.noise, 6), -1.0, 1.0)
            ep.add(state_features(env.scene), token_features(env.scene, layout), action, executed)
            return executed

        played = play_steps(env, policy, task.language, protocol.max_steps_for(suite), privileged=True,
                            before_step=noise_and_record)
        if not played.success:
            return None
        counts["kept_noisy"] += int(noisy)
        return ep

    seeds = [demo_seed(suite, task_id, k, cfg.seed) for k in range(cfg.scenes)]
    counts = {"played_noisy": sum(is_noisy(k, cfg.noisy_fraction) for k in range(cfg.scenes)), "kept_noisy": 0}
    kept = play_sampled_scenes(suite, task_id, seeds, play, counts, protocol_name=cfg.protocol, sim=cfg.sim)
    return kept, counts


def is_noisy(k: int, fraction: float) -> bool:
    """Scenes 0, 1, 2, ... get noise evenly spread at ``fraction`` (0.5: every second one)."""
    return fraction > 0 and (k * fraction) % 1.0 >= 1.0 - fraction - 1e-9


def _collect_one(args):
    return args[:2], collect_task(*args)


def collect_into(root, jobs: list[tuple], worker, count_keys: tuple[str, ...], workers: int, progress=None) -> dict:
    """Run ``worker`` over (suite, task_id, cfg) jobs in pinned processes, writing their episodes
    into a new data set at ``root`` in job order; returns the summary's per-task counts, totals
    and seconds (the caller adds its own fields and closes ``summary["writer"]``)."""
    writer, per_task, start = DatasetWriter(root), {}, time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, initializer=_pin_worker) as pool:
        for (suite, task_id), (episodes, counts) in pool.map(worker, jobs):
            for ep in episodes:
                writer.write(ep)
            per_task[f"{suite}-t{task_id:02d}"] = counts
            if progress is not None:
                progress(suite, task_id, counts)
    totals = {k: sum(c[k] for c in per_task.values()) for k in count_keys}
    totals["min_distance_to_eval"] = min(c["min_distance_to_eval"] for c in per_task.values())
    return {"writer": writer, "seconds": round(time.perf_counter() - start, 1), "totals": totals, "per_task": per_task}


def collect(root, suites: list[str], cfg: CollectConfig, workers: int = 2, progress=None) -> dict:
    """Collect every task of ``suites`` into the data set at ``root``; returns the collection summary."""
    jobs = [(s, t.task_id, cfg) for s in suites for t in tasks(s)]
    run = collect_into(root, jobs, _collect_one, ("played", "kept", "failed", "refused", "errors", "played_noisy",
                                                  "kept_noisy", "frames", "equal_to_eval_state"), workers, progress)
    writer = run.pop("writer")
    summary = {"config": cfg.__dict__, "suites": suites, "workers": workers, "seconds": run["seconds"],
               "totals": run["totals"], "per_task": run["per_task"]}
    writer.close(summary)
    return summary


def _pin_worker() -> None:
    """One thread per worker process, each on its own core (as the bench's xdist workers)."""
    runtime.prepare()
    ident = multiprocessing.current_process()._identity
    if ident:
        runtime.pin_to_core(ident[0] - 1)
