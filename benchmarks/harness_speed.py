"""Harness overhead: episodes per second through `pytest bench` against a bare loop.

Both play the same episodes with the same policy in the same process, one after the other
(bare, harness, bare, harness, ...), each building its own env per task as a user would.
Prints both rates and their ratio (goal: harness / bare >= 0.97).

    .venv/bin/python benchmarks/harness_speed.py [--suite libero_goal] [--tasks 1,7] [--episodes 3] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bridgelang.envs import runtime  # noqa: E402

runtime.prepare()


def bare_loop(suite: str, task_ids: list[int], episodes: int) -> int:
    import numpy as np

    from bridgelang.core.case import scene_seed
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import SETTLE_ACTION, get_protocol
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy

    protocol = get_protocol("openvla")
    played = 0
    for tid in task_ids:
        task = get_task(suite, tid)
        env = LiberoEnv(task, cameras=False)
        policy = ScriptedPolicy()
        for init in range(episodes):
            seed = scene_seed(suite, tid, init, 7)  # the harness seeds every reset from its case
            env.reset(init, seed)
            for _ in range(protocol.settle_steps):
                env.step(SETTLE_ACTION)
            policy.reset(task.language, seed)
            for _ in range(protocol.max_steps_for(suite)):
                env.step(np.asarray(policy.act(env.observation(task.language, privileged=True))))
                if env.success():
                    break
            played += 1
        env.close()
    return played


def harness(suite: str, task_ids: list[int], episodes: int, reports: str) -> int:
    import pytest

    selector = " or ".join(f"{suite}-t{t:02d}-" for t in task_ids)
    # the bare loop plays the bare instruction: the harness plays the same (mode none, no
    # planner), not the bench's default two modes, which would be twice the episodes
    args = ["bench", "-q", "-p", "no:cacheprovider", "--suites", suite, "--episodes", str(episodes),
            "--modes", "none", "--planner", "none", "-k", selector, "--reports-dir", reports]
    before = _recorded(reports)
    code = pytest.main(args)
    if code not in (0, 1):
        raise SystemExit(f"pytest bench failed to run (exit {code})")
    played = _recorded(reports) - before  # what it really played, not what was asked for
    if played != len(task_ids) * episodes:
        raise SystemExit(f"the harness played {played} episodes, the bare loop {len(task_ids) * episodes}: not comparable")
    return played


def _recorded(reports: str) -> int:
    return sum(len(p.read_text().splitlines()) for p in Path(reports).glob("*/episodes.jsonl"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="libero_goal")
    ap.add_argument("--tasks", default="1,7")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    task_ids = [int(t) for t in a.tasks.split(",")]
    os.chdir(ROOT)
    totals = {"bare": [0, 0.0], "harness": [0, 0.0]}
    with tempfile.TemporaryDirectory() as reports:
        for _ in range(a.rounds):
            for name in ("bare", "harness"):
                start = time.perf_counter()
                n = bare_loop(a.suite, task_ids, a.episodes) if name == "bare" else harness(a.suite, task_ids, a.episodes, reports)
                totals[name][0] += n
                totals[name][1] += time.perf_counter() - start
    rate = {k: n / s for k, (n, s) in totals.items()}
    print(f"\nbare loop: {totals['bare'][0]} episodes in {totals['bare'][1]:.1f} s = {rate['bare']:.3f} episodes/s")
    print(f"harness:   {totals['harness'][0]} episodes in {totals['harness'][1]:.1f} s = {rate['harness']:.3f} episodes/s")
    print(f"ratio harness/bare = {rate['harness'] / rate['bare']:.3f} (goal >= 0.97)")


if __name__ == "__main__":
    main()
