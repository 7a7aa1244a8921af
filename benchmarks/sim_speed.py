"""The simulator paths against each other, on the same episodes, in one run.

    .venv/bin/python benchmarks/sim_speed.py [--suites libero_goal] [--tasks 0,3] [--inits 0-9]
        [--paths stock,fast] [--noise-floor] [--drift-inits 0,1] [--workers 2] [--out reports/sim_speed]

For every case (suite, task, init state; mode none, seed 7, the scripted reference policy, no
planner) it plays:

- one closed-loop episode per path (``--paths``; the first is the reference, stock by default):
  the outcomes, compared pair by pair, and the time spent in ``env.step`` (resets included,
  as in every episode);
- with ``--noise-floor``, the reference path again with every qpos entry of the initial state
  moved by 1e-9 (``--epsilon``): the outcome flips no physics can claim to resolve;
- for the init states in ``--drift-inits``, the drift: the reference path's closed-loop actions
  (at least ``--min-steps`` steps, past success if need be), replayed open-loop on every other
  path (and on the perturbed reference), with the largest |qpos| and |qvel| difference at
  every step.

Cases are spread over ``--workers`` processes, each pinned to a core with one thread, each
playing its cases' paths back to back, so the times compare like with like. Records of every
arm go to ``OUT/<arm>/episodes.jsonl`` (``bridgelang compare OUT/stock OUT/fast``), the per-case
results and per-step drift to ``OUT/sim_speed.json``. The last line is
``speedup=<x> max_abs_state_diff=<y> flips=<f>/<n>`` for the second path against the first.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bridgelang.core.case import MAIN_SUITES  # noqa: E402 - light; the simulator is imported after runtime.prepare()

NOISE = "noise"  # the reference path with its initial state perturbed


def int_ranges(text: str) -> list[int]:
    """``0-4,7`` -> [0, 1, 2, 3, 4, 7]."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


class Instrumented:
    """An env that times its steps apart from its resets (a reset rebuilds the model, the same
    work on every path), and for the noise floor moves every qpos entry by ``epsilon`` after
    the init state is set."""

    def __init__(self, env, epsilon: float = 0.0):
        self._inner, self.epsilon = env, epsilon
        self.step_s, self.steps = 0.0, 0

    def reset(self, init_state: int, scene_seed: int) -> None:
        import mujoco

        self._inner.reset(init_state, scene_seed)
        if self.epsilon:
            sim = self._inner._env.env.sim
            sim.data.qpos[:] += self.epsilon
            mujoco.mj_forward(sim.model._model, sim.data._data)

    def step(self, action) -> None:
        start = time.perf_counter()
        self._inner.step(action)
        self.step_s += time.perf_counter() - start
        self.steps += 1

    def take_time(self) -> tuple[float, int]:
        out = (self.step_s, self.steps)
        self.step_s, self.steps = 0.0, 0
        return out

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _session(path: str, arm: str, out: Path, epsilon: float):
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession

    session = BenchSession(RunConfig(policy="scripted", planner="none", sim=path), arm, out)
    get, wrapped = session.envs.get, {}

    def instrumented(task):
        env = get(task)
        if id(env) not in wrapped:
            wrapped.clear()
            wrapped[id(env)] = Instrumented(env, epsilon if arm == NOISE else 0.0)
        return wrapped[id(env)]

    session.envs.get = instrumented
    return session


def _states(env) -> tuple:
    d = env._env.env.sim.data
    return d.qpos.copy(), d.qvel.copy()


def _drive(env, policy, case, task, protocol, min_steps: int, actions=None):
    """Closed loop (``actions`` None: the policy acts, at least ``min_steps`` steps and on past
    success until then) or open loop (replay ``actions``); the actions and per-step states."""
    import numpy as np

    from bridgelang.runner.rollout import reset_and_settle

    reset_and_settle(env, case.init_state, case.scene_seed, protocol)
    states, played = [], []
    if actions is None:
        policy.reset(task.language, case.scene_seed)
        for t in range(protocol.max_steps_for(case.suite)):
            obs = env.observation(task.language, privileged=policy.info.privileged)
            action = np.asarray(policy.act(obs), dtype=np.float64)
            env.step(action)
            played.append(action)
            states.append(_states(env))
            if t + 1 >= min_steps and env.success():
                break
    else:
        for action in actions:
            env.step(action)
            states.append(_states(env))
        played = list(actions)
    return played, states


def _drift(reference: list, other: list) -> dict:
    import numpy as np

    dq = [float(np.abs(a[0] - b[0]).max()) for a, b in zip(reference, other)]
    dv = [float(np.abs(a[1] - b[1]).max()) for a, b in zip(reference, other)]
    return {"steps": len(dq), "max_qpos": max(dq), "max_qvel": max(dv), "qpos_per_step": dq, "qvel_per_step": dv}


def _worker(worker: int, jobs, results, a) -> None:
    """Pinned to one core: take tasks from ``jobs`` until it is empty, put each task's results."""
    from bridgelang.envs import runtime

    runtime.prepare()
    if hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[worker % len(cores)]})
    while True:
        job = jobs.get()
        if job is None:
            return
        try:
            results.put(_play_task(*job, a))
        except Exception as exc:  # noqa: BLE001 - reported by the parent, the other tasks go on
            results.put({"error": f"{job[0]} t{job[1]:02d}: {type(exc).__name__}: {exc}"})


def _play_task(suite: str, task_id: int, inits: list[int], a) -> dict:
    """Every arm on one task's cases: a result row per case and every arm's records."""
    from bridgelang.core.case import Case
    from bridgelang.envs.suites import get_task

    out = Path(a.out)
    arms = list(a.paths) + ([NOISE] if a.noise_floor else [])
    sessions = {arm: _session(a.paths[0] if arm == NOISE else arm, arm, out, a.epsilon)
                for arm in arms + a.drift_paths}
    task = get_task(suite, task_id)
    results, records = [], defaultdict(list)
    try:
        for init in inits:
            case = Case(suite, task_id, init, 7, "none")
            row = {"case": case.id, "suite": suite, "task_id": task_id, "init_state": init, "arms": {}}
            for arm in arms:
                session = sessions[arm]
                record = session.play(case)
                step_s, n_steps = session.envs.get(task).take_time()  # the settle steps included
                records[arm].append(record.to_dict())
                row["arms"][arm] = {"success": record.succeeded, "status": record.status, "steps": record.steps,
                                    "env_steps": n_steps, "step_s": step_s, "sim_s": record.sim_s,
                                    "trajectory_hash": record.trajectory_hash}
            if init in a.drift_inits:
                ref = sessions[arms[0]]
                protocol, policy = ref.protocol, ref.policy
                actions, ref_states = _drive(ref.envs.get(task), policy, case, task, protocol, a.min_steps)
                row["drift"] = {}
                for arm in arms[1:] + a.drift_paths:
                    _, states = _drive(sessions[arm].envs.get(task), policy, case, task, protocol, a.min_steps,
                                       actions=actions)
                    row["drift"][arm] = _drift(ref_states, states)
                for session in sessions.values():
                    session.envs.get(task).take_time()
            results.append(row)
    finally:
        for session in sessions.values():
            session.close()
    return {"rows": results, "records": dict(records)}


def _warm_kernels(suite: str, task_id: int) -> None:
    """Compile the fast path's numba kernels into their on-disk cache once, before any timing
    (a first use per checkout compiles for ~5 s; later processes load them in ~0.1 s)."""
    import numpy as np

    from bridgelang.envs import runtime

    runtime.prepare()
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task

    with LiberoEnv(get_task(suite, task_id), cameras=False, sim="fast") as env:
        env.reset(0, 0)
        env.step(np.zeros(7))


def _jobs(a) -> list:
    from bridgelang.envs.suites import tasks

    jobs = []
    for suite in a.suites:
        ids = range(len(tasks(suite))) if a.tasks is None else a.tasks
        jobs += [(suite, t, a.inits) for t in ids]
    return jobs


def _summary(results: list[dict], a) -> str:
    from bridgelang.analysis.pairs import pair
    from bridgelang.analysis.stats import Rate

    ref, other = a.paths[0], a.paths[1] if len(a.paths) > 1 else None
    lines = []
    by_suite = defaultdict(list)
    for row in results:
        by_suite[row["suite"]].append(row)
    arms = list(a.paths) + ([NOISE] if a.noise_floor else [])
    for suite, rows in by_suite.items():
        cells = []
        for arm in arms:
            steps = sum(r["arms"][arm]["env_steps"] for r in rows)
            step_s = sum(r["arms"][arm]["step_s"] for r in rows)
            sim_s = sum(r["arms"][arm]["sim_s"] for r in rows)
            wins = sum(r["arms"][arm]["success"] for r in rows)
            cells.append(f"{arm} {steps / step_s:.1f} steps/s ({sim_s:.0f} s with resets), {Rate(wins, len(rows))}")
        lines.append(f"{suite}: " + "; ".join(cells))
    outcome = {arm: {r["case"]: r["arms"][arm]["success"] for r in results} for arm in arms}
    for arm in arms[1:]:
        p = pair(outcome[ref], outcome[arm])
        same = sum(r["arms"][arm]["trajectory_hash"] == r["arms"][ref]["trajectory_hash"] for r in results)
        lines.append(f"{arm} against {ref}: {p.n} pairs, both {p.both}, neither {p.neither}, "
                     f"{arm} only {p.fixes}, {ref} only {p.breaks}; flipped {p.fixes + p.breaks}/{p.n} "
                     f"= {100 * (p.fixes + p.breaks) / p.n:.2f}%, exact McNemar p = {p.p_value:.3f}; "
                     f"identical trajectory hash {same}/{p.n}")
    drifts = defaultdict(list)
    for row in results:
        for arm, d in row.get("drift", {}).items():
            drifts[arm].append(d)
    for arm, ds in drifts.items():
        lines.append(f"drift of {arm} from {ref} over {len(ds)} replayed cases ({sum(d['steps'] for d in ds)} steps): "
                     f"max |qpos| {max(d['max_qpos'] for d in ds):.3g}, max |qvel| {max(d['max_qvel'] for d in ds):.3g}; "
                     f"median of the per-case max |qpos| {sorted(d['max_qpos'] for d in ds)[len(ds) // 2]:.3g}")
    if other is not None:
        def total(arm, key):
            return sum(r["arms"][arm][key] for r in results)
        speed = total(ref, "step_s") / total(other, "step_s")
        lines.append(f"{other} against {ref}: env.step {speed:.2f}x faster; whole episodes with their resets "
                     f"{total(ref, 'sim_s') / total(other, 'sim_s'):.2f}x")
        ds = drifts.get(other, [])
        state = max((max(d["max_qpos"], d["max_qvel"]) for d in ds), default=float("nan"))
        p = pair(outcome[ref], outcome[other])
        lines.append(f"speedup={speed:.2f} max_abs_state_diff={state:.3g} flips={p.fixes + p.breaks}/{p.n}")
    return "\n".join(lines)


def _markdown(doc: dict) -> str:
    """The summary, then every replayed case's drift maxima, per arm."""
    a = doc["args"]
    lines = ["# Simulator paths: " + " vs ".join(a["paths"]), "",
             f"`benchmarks/sim_speed.py` {' '.join(doc.get('argv', []))}; {len(doc['results'])} cases, "
             f"{doc['wall_s']:.0f} s at commit {doc.get('commit')}. Versions: {json.dumps(doc.get('versions', {}))}", "", "```", doc["summary"], "```", ""]
    rows = [r for r in doc["results"] if r.get("drift")]
    if rows:
        arms = list(rows[0]["drift"])
        lines += ["| case | steps | " + " | ".join(f"{arm} max qpos / qvel" for arm in arms) + " |",
                  "|---|---|" + "---|" * len(arms)]
        for r in rows:
            cells = [f"{r['drift'][arm]['max_qpos']:.2g} / {r['drift'][arm]['max_qvel']:.2g}" for arm in arms]
            lines.append(f"| {r['case']} | {r['drift'][arms[0]]['steps']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suites", default=",".join(MAIN_SUITES))
    ap.add_argument("--tasks", default=None, help="task ids, e.g. 0-9 or 0,3 (default: every task)")
    ap.add_argument("--inits", default="0", help="init states, e.g. 0-9 (default 0)")
    ap.add_argument("--paths", default="stock,fast", help="simulator paths, the reference first (default stock,fast)")
    ap.add_argument("--noise-floor", action="store_true", help="also play the reference with a perturbed start")
    ap.add_argument("--epsilon", type=float, default=1e-9, help="the noise floor's perturbation of qpos (default 1e-9)")
    ap.add_argument("--drift-inits", default="0", help="init states whose drift is replayed open loop (default 0)")
    ap.add_argument("--drift-paths", default="", help="paths only replayed for the drift, not played closed loop")
    ap.add_argument("--min-steps", type=int, default=150, help="drift replays run at least this many steps")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="reports/sim_speed")
    ap.add_argument("--from-json", default=None, help="print and write the summary of an earlier run's sim_speed.json")
    a = ap.parse_args()
    if a.from_json:
        doc = json.loads(Path(a.from_json).read_text())
        Path(a.from_json).with_suffix(".md").write_text(_markdown(doc))
        print(doc["summary"])
        return
    from bridgelang.core.record import EpisodeRecord
    from bridgelang.core.run import RunMeta
    from bridgelang.core.store import RECORDS, append_record, write_meta
    from bridgelang.envs.protocol import check_sim

    a.suites = [s.strip() for s in a.suites.split(",") if s.strip()]
    a.tasks = None if a.tasks is None else int_ranges(a.tasks)
    a.inits, a.drift_inits = int_ranges(a.inits), set(int_ranges(a.drift_inits))
    a.paths = [check_sim(p.strip()) for p in a.paths.split(",") if p.strip()]
    a.drift_paths = [check_sim(p.strip()) for p in a.drift_paths.split(",") if p.strip() and p.strip() not in a.paths]
    out = Path(a.out)
    jobs = _jobs(a)
    if any(p != "stock" for p in a.paths + a.drift_paths):
        _warm_kernels(*jobs[0][:2])
    start = time.perf_counter()
    ctx = mp.get_context("spawn")
    job_queue, result_queue = ctx.Queue(), ctx.Queue()
    for job in jobs:
        job_queue.put(job)
    procs = [ctx.Process(target=_worker, args=(w, job_queue, result_queue, a)) for w in range(a.workers)]
    for _ in procs:
        job_queue.put(None)
    for proc in procs:
        proc.start()
    arms = list(a.paths) + ([NOISE] if a.noise_floor else [])
    for arm in arms:
        (out / arm / RECORDS).unlink(missing_ok=True)
        write_meta(out / arm, RunMeta(run_id=arm, sim=a.paths[0] if arm == NOISE else arm,
                                      benchmark={"name": "sim_speed", "perturbation": a.epsilon if arm == NOISE else 0.0}))
    results, errors = [], []
    for done in range(len(jobs)):
        got = result_queue.get()
        if "error" in got:
            errors.append(got["error"])
            continue
        results += got["rows"]
        for arm, recs in got["records"].items():
            for rec in recs:
                append_record(out / arm / RECORDS, EpisodeRecord.from_dict(rec))
        print(f"[{done + 1}/{len(jobs)} tasks, {time.perf_counter() - start:.0f} s]", flush=True)
    for proc in procs:
        proc.join()
    results.sort(key=lambda r: r["case"])
    summary = _summary(results, a)
    from bridgelang.core.record import versions
    from bridgelang.core.store import git_commit

    doc = {"args": {k: (sorted(v) if isinstance(v, set) else v) for k, v in vars(a).items()}, "argv": sys.argv[1:],
           "commit": git_commit(), "versions": versions(), "wall_s": time.perf_counter() - start, "results": results, "summary": summary}
    (out / "sim_speed.json").write_text(json.dumps(doc) + "\n")
    (out / "sim_speed.md").write_text(_markdown(doc))
    print(f"{len(results)} cases, {len(jobs)} tasks, {a.workers} workers, {doc['wall_s']:.0f} s; results in {out}")
    for error in errors:
        print(f"task failed: {error}")
    print(summary)


if __name__ == "__main__":
    main()
