"""What an image planner costs per step: cameras rendering every step vs only the first frame.

One env with cameras (agentview + wrist, 256x256), the same actions each round: steps with the
cameras on (what an image planner cost before), steps after `set_cameras(False)` (what it costs
now: the planner had its first frame), and a bare env without cameras as the floor. Prints
milliseconds per step and the ratios.

    .venv/bin/python benchmarks/camera_cost.py [--steps 40] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from bridgelang.envs.libero_env import LiberoEnv  # noqa: E402
from bridgelang.envs.suites import get_task  # noqa: E402

SETTLE = [0, 0, 0, 0, 0, 0, -1]
MOVE = [0.1, 0.0, 0.0, 0, 0, 0, -1]


def ms_per_step(env: LiberoEnv, steps: int, cameras_after_first_frame: bool) -> float:
    env.reset(0)
    for _ in range(10):
        env.step(SETTLE)
    env.observation("", privileged=False)  # the planner's first frame
    env.set_cameras(cameras_after_first_frame)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(MOVE)
        env.observation("", privileged=False)
    return 1000 * (time.perf_counter() - start) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    task = get_task("libero_goal", 8)
    on, off, bare = [], [], []
    with LiberoEnv(task, cameras=True) as cam, LiberoEnv(task, cameras=False) as plain:
        for _ in range(args.rounds):
            on.append(ms_per_step(cam, args.steps, True))
            off.append(ms_per_step(cam, args.steps, False))
            bare.append(ms_per_step(plain, args.steps, False))
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    print(f"cameras every step: {mean(on):.1f} ms/step; first frame only: {mean(off):.1f} ms/step; "
          f"no cameras (bare): {mean(bare):.1f} ms/step")
    print(f"first-frame-only / every-step = {mean(off) / mean(on):.3f}; first-frame-only / bare = {mean(off) / mean(bare):.3f}")


if __name__ == "__main__":
    main()
