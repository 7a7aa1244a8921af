"""Whole episodes, reset to last step: the stock step with LIBERO's full reset, the fast step
with the full reset, and the fast step with the kept reset (``envs.kept_reset``), on the same cases.

    .venv/bin/python benchmarks/episode_speed.py [--quick] [--suites ...] [--inits 0-4] [--camera-cases 8]
        [--workers 2] [--out reports/episode_speed]

Every case (suite, task, init state; mode none, seed 7, the scripted reference policy, no
planner) is played on each arm by the same worker, task by task and arm after arm, each arm
with an env of its own kept across the task's cases (as the bench keeps one per worker), so the
kept reset's saving is what a bench run sees: a task's first episode hard-resets on every arm,
the next ones reset it. A case's time is the whole ``BenchSession.play``: the reset, the settle
and every step; building the task's env (robosuite's constructor, once per task and arm, before
the first episode) is timed apart and printed, with the speed-up it leaves. Camera-on episodes
(the protocol's two 256-px views rendered every step, as a VLA policy is served them) are
played on ``--camera-cases`` cases with the full and the kept reset, and with the kept reset and ``flat`` shading (``envs.shading``: no reflections or shadows,
labelled, not the protocol's frames; its speed-up over the camera-on kept reset is printed, and
its trajectories must equal the protocol's, since the scripted policy reads no image).
Workers are processes pinned to a core each, one thread.

Trajectory hashes of the kept reset are compared with the full reset's on the same step path:
``identical`` counts the cases whose hashes are equal (camera-off and camera-on cases both).

The per-case times and hashes go to ``OUT/episode_speed.json``; the last line is
``episode_speedup=<x> camera_speedup=<y> identical=<k>/<n>``: the stock step + full reset's
total time over the fast step + kept reset's, the camera-on full reset's over the camera-on
kept reset's, and the equal hashes. ``--quick``: 8 cases (two tasks of each main suite, init
states 0 and 1) and 2 camera-on cases, a few minutes on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.sim_speed import int_ranges  # noqa: E402
from bridgelang.core.case import MAIN_SUITES  # noqa: E402 - light; the simulator is imported in the workers

ARMS = (("stock", "full", False, "protocol"), ("fast", "full", False, "protocol"), ("fast", "kept", False, "protocol"))
CAMERA_ARMS = (("fast", "full", True, "protocol"), ("fast", "kept", True, "protocol"), ("fast", "kept", True, "flat"))


def _name(sim: str, reset: str, cameras: bool, shading: str = "protocol") -> str:
    return f"{sim}+{reset}" + ("+camera" if cameras else "") + ("" if shading == "protocol" else f"+{shading}")


def _play_task(cases: list[tuple], arms, out: Path) -> list[dict]:
    """One task's cases on every arm, arm after arm, each with its own session (and env)."""
    from bridgelang.core.case import Case
    from bridgelang.envs.suites import get_task
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession

    rows = []
    for sim, reset, cameras, shading in arms:
        name = _name(sim, reset, cameras, shading)
        config = RunConfig(policy="scripted", planner="none", sim=sim, reset=reset, shading=shading)
        session = BenchSession(config, name, out / name, cameras=cameras)
        try:
            # the env is built before the first episode (robosuite's constructor compiles the model
            # and resets once): timed apart, since an episode runs from its reset to its last step
            start = time.perf_counter()
            session.envs.get(get_task(*cases[0][:2]))
            build = time.perf_counter() - start
            for suite, task_id, init in cases:
                start = time.perf_counter()
                record = session.play(Case(suite, task_id, init, 7, "none"))
                rows.append({"arm": name, "suite": suite, "task_id": task_id, "init_state": init,
                             "seconds": time.perf_counter() - start, "build_s": build, "steps": record.steps,
                             "success": record.succeeded, "status": record.status,
                             "trajectory_hash": record.trajectory_hash})
                build = 0.0
        finally:
            session.close()
    return rows


def _worker(index: int, jobs, results, out: Path) -> None:
    from bridgelang.envs import runtime

    runtime.prepare()
    runtime.pin_to_core(index)
    while True:
        try:
            cases, arms = jobs.get_nowait()
        except Exception:  # noqa: BLE001 - the queue is empty: this worker is done
            return
        results.put(_play_task(cases, arms, out))


def plan(suites: list[str], inits: list[int], camera_cases: int, quick: bool) -> list[tuple[list, tuple]]:
    """Jobs: (one task's cases, the arms to play them on)."""
    from bridgelang.envs.suites import tasks

    if quick:
        chosen = [(s, t) for s in suites for t in (0, len(tasks(s)) - 1)][:4]
        inits, camera_cases = [0, 1], min(camera_cases, 2)
    else:
        chosen = [(s, t.task_id) for s in suites for t in tasks(s)]
    jobs = [([(s, t, i) for i in inits], ARMS) for s, t in chosen]
    camera = [(s, t, i) for s, t in chosen for i in inits][:camera_cases]
    by_task: dict[tuple, list] = {}
    for case in camera:
        by_task.setdefault(case[:2], []).append(case)
    jobs += [(cases, CAMERA_ARMS) for cases in by_task.values()]
    return jobs


def summarise(rows: list[dict]) -> dict:
    total, built = {}, {}
    for row in rows:
        total[row["arm"]] = total.get(row["arm"], 0.0) + row["seconds"]
        built[row["arm"]] = built.get(row["arm"], 0.0) + row.get("build_s", 0.0)
    hashes = {(r["arm"], r["suite"], r["task_id"], r["init_state"]): r["trajectory_hash"] for r in rows}
    # the kept reset's cases against the full reset's, and flat shading's against the protocol's
    # (the scripted policy reads no image, so its trajectory must not move)
    pairs = [(k, hashes.get((k[0].replace("kept", "full").replace("+flat", ""),) + k[1:])) for k in hashes
             if "kept" in k[0]]
    identical = sum(1 for k, full in pairs if full is not None and full == hashes[k])
    stock, kept = total.get(_name("stock", "full", False)), total.get(_name("fast", "kept", False))
    cam_full, cam_kept = total.get(_name("fast", "full", True)), total.get(_name("fast", "kept", True))
    cam_flat = total.get(_name("fast", "kept", True, "flat"))
    with_builds = {arm: total[arm] + built[arm] for arm in total}
    stock_built = with_builds.get(_name("stock", "full", False))
    kept_built = with_builds.get(_name("fast", "kept", False))
    return {"seconds": total, "build_seconds": built, "identical": identical, "compared": len(pairs),
            "episode_speedup": stock / kept if stock and kept else None,
            "with_builds_speedup": stock_built / kept_built if stock_built and kept_built else None,
            "fast_full_speedup": stock / total[_name("fast", "full", False)] if stock else None,
            "camera_speedup": cam_full / cam_kept if cam_full and cam_kept else None,
            "flat_speedup": cam_kept / cam_flat if cam_kept and cam_flat else None,
            "differing": sorted(f"{k[1]}-t{k[2]:02d}-i{k[3]:02d} ({k[0]})" for k, full in pairs if full != hashes[k])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suites", default=",".join(MAIN_SUITES))
    p.add_argument("--inits", default="0-4", help="init states (default 0-4)")
    p.add_argument("--camera-cases", type=int, default=8, help="camera-on cases (default 8)")
    p.add_argument("--quick", action="store_true", help="8 cases and 4 camera-on cases: a few minutes")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="reports/episode_speed")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = plan([s.strip() for s in a.suites.split(",") if s.strip()], int_ranges(a.inits), a.camera_cases, a.quick)
    ctx = mp.get_context("spawn")
    queue, results = ctx.Queue(), ctx.Queue()
    for job in jobs:
        queue.put(job)
    start = time.perf_counter()
    workers = [ctx.Process(target=_worker, args=(i, queue, results, out)) for i in range(max(1, a.workers))]
    for w in workers:
        w.start()
    rows = []
    for done in range(len(jobs)):
        rows += results.get()
        print(f"  {done + 1}/{len(jobs)} tasks played, {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    for w in workers:
        w.join()
    s = summarise(rows)
    s["wall_s"] = time.perf_counter() - start
    (out / "episode_speed.json").write_text(json.dumps({"summary": s, "cases": rows}, indent=1) + "\n")
    for arm, seconds in sorted(s["seconds"].items()):
        n = sum(r["arm"] == arm for r in rows)
        print(f"{arm:>22}: {n} episodes, {seconds:.1f} s ({seconds / n:.2f} s an episode, reset to last step);"
              f" {s['build_seconds'][arm]:.1f} s building envs")
    if s["differing"]:
        print("kept reset differs from the full reset on: " + ", ".join(s["differing"]))
    fmt = lambda x: "n/a" if x is None else f"{x:.2f}"  # noqa: E731
    print(f"flat shading (labelled, not the protocol's frames): {fmt(s['flat_speedup'])}x the camera-on kept reset")
    print(f"with the env builds counted too: {fmt(s['with_builds_speedup'])}x stock + full")
    print(f"episode_speedup={fmt(s['episode_speedup'])} camera_speedup={fmt(s['camera_speedup'])} "
          f"identical={s['identical']}/{s['compared']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
