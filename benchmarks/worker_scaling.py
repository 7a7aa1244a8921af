"""Episodes per second with one and with two xdist workers, in one run, on the same cases.

    .venv/bin/python benchmarks/worker_scaling.py [--suite libero_goal] [--tasks 0-9] [--episodes 4]

Plays the same case set (mode none, the scripted reference policy, no planner) twice through
`pytest bench`: `-n 1`, then `-n 2`. Prints, for each, the wall time of the whole command
(imports, collection, env builds included) and the steady-state rate (from the first episode's
start to the last one's end, from the records), and the 2-worker/1-worker ratios. Goal: at
least 1.8x on a 2-core machine; each worker is pinned to a core of its own.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def play(workers: int, args, reports: str) -> dict:
    from bridgelang.core.store import RECORDS, read_records

    run_id = f"workers-{workers}"
    selector = " or ".join(f"{args.suite}-t{t:02d}-" for t in args.task_ids)
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-p", "no:cacheprovider", "-n", str(workers),
           "--suites", args.suite, "--episodes", str(args.episodes), "--modes", "none", "--planner", "none",
           "-k", selector, "--reports-dir", reports, "--run-id", run_id]
    start = time.perf_counter()
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if out.returncode != 0:
        raise SystemExit(f"pytest bench -n {workers} failed (exit {out.returncode}):\n{out.stdout[-3000:]}")
    records = read_records(Path(reports) / run_id / RECORDS)
    begins = [datetime.fromisoformat(r.started_at) for r in records]
    ends = [b + timedelta(seconds=r.wall_s) for b, r in zip(begins, records)]
    span = (max(ends) - min(begins)).total_seconds()
    return {"episodes": len(records), "wall_s": wall, "span_s": span, "busy_s": sum(r.wall_s for r in records),
            "workers_seen": len({r.worker for r in records})}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="libero_goal")
    ap.add_argument("--tasks", default="0-9", help="task ids: 0-9 or 1,7")
    ap.add_argument("--episodes", type=int, default=4, help="init states 0..N-1 per task")
    a = ap.parse_args()
    lo, _, hi = a.tasks.partition("-")
    a.task_ids = list(range(int(lo), int(hi) + 1)) if hi else [int(t) for t in a.tasks.split(",")]
    with tempfile.TemporaryDirectory() as reports:
        one, two = play(1, a, reports), play(2, a, reports)
    if one["episodes"] != two["episodes"]:
        raise SystemExit(f"-n 1 played {one['episodes']} episodes, -n 2 {two['episodes']}: not comparable")
    for name, r in (("1 worker ", one), ("2 workers", two)):
        print(f"{name}: {r['episodes']} episodes; wall {r['wall_s']:.1f} s = {r['episodes'] / r['wall_s']:.3f} episodes/s; "
              f"first start to last end {r['span_s']:.1f} s = {r['episodes'] / r['span_s']:.3f} episodes/s; "
              f"{r['busy_s']:.1f} s inside episodes on {r['workers_seen']} worker(s)")
    print(f"2 workers / 1 worker: {one['wall_s'] / two['wall_s']:.2f}x by wall time, "
          f"{one['span_s'] / two['span_s']:.2f}x from first start to last end (goal >= 1.8x)")


if __name__ == "__main__":
    main()
