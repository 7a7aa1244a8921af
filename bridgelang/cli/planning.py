"""Planners: ``plan`` (pre-generate a suite's plans into the cache) and ``serve-planner``."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

from tqdm import tqdm

from bridgelang.cli.common import add, build_planner, planner_args, sim_arg
from bridgelang.core.case import DEFAULT_SEED
from bridgelang.envs.protocol import get_protocol
from bridgelang.envs.suites import N_INIT_STATES, check_suite, tasks
from bridgelang.planners import PLANNERS
from bridgelang.planners.cache import PlanCache
from bridgelang.planners.frames import FrameCache
from bridgelang.runner.planning import first_frames, plan_agreement
from bridgelang.serve.planner import MAX_QUEUE, check_servable, serve
from bridgelang.text.plan import parses_strictly


def add_parsers(sub) -> None:
    p = add(sub, "plan", "pre-generate a suite's plans into the plan cache (resumable)", run_plan)
    p.add_argument("--suite", required=True)
    p.add_argument("--episodes", type=int, default=N_INIT_STATES, help=f"init states 0..N-1 (default {N_INIT_STATES})")
    p.add_argument("--cache", default="reports/plan_cache.sqlite", help="the bench's plan cache")
    p.add_argument("--agree-with", metavar="RUN_DIR", help="a bench run (reports/<run-id>) whose cleaned episodes' "
                   "plans the new ones are compared with, case by case (e.g. the teacher's)")
    p.add_argument("--frames", help="keep the rendered first frames here and reuse them: planning the same cases "
                   "with another image planner renders nothing (not for privileged planners such as scene)")
    p.add_argument("--protocol", default="openvla")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help=f"the cases' seed, which seeds their scenes (default {DEFAULT_SEED})")
    sim_arg(p)
    planner_args(p)
    p = add(sub, "serve-planner", "serve a planner on an OpenAI-compatible /v1/chat/completions route", run_serve_planner)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--model-name", default="planner", help="the model id the server reports")
    p.add_argument("--max-body-mb", type=int, default=32, help="larger request bodies get 413 (default 32)")
    p.add_argument("--max-queue", type=int, default=MAX_QUEUE,
                   help=f"requests in the server at once (running or waiting) before 429 (default {MAX_QUEUE})")
    planner_args(p)


def run_plan(args) -> int:
    """Plan every (task, init state) of a suite once into the cache; a rerun only fills gaps. The
    first frames are rendered first, then planned together."""
    suite = check_suite(args.suite)
    if not 1 <= args.episodes <= N_INIT_STATES:
        raise ValueError(f"--episodes must be 1..{N_INIT_STATES}, got {args.episodes}")
    cache = PlanCache(build_planner(args), Path(args.cache))
    protocol, frames = get_protocol(args.protocol), FrameCache(Path(args.frames)) if args.frames else None
    total = len(tasks(suite)) * args.episodes
    with tqdm(total=total, desc=f"first frames {suite}", unit="frame") as bar:
        items = first_frames(suite, range(args.episodes), args.seed, protocol, args.sim, cache.info, frames, bar)
    start = time.perf_counter()
    results = cache.plan_many([(i.image, i.task, i.scene) for i in items])
    wall = time.perf_counter() - start
    statuses = dict(Counter(r.status for r in results))
    in_flight = getattr(cache.planner, "concurrency", 1)
    rate = f"{cache.calls / wall:.2f} plans/s with {in_flight} in flight" if cache.calls else "nothing to plan"
    strict = sum(parses_strictly(r.raw) for r in results)
    print(f"{cache.calls} planner calls made in {wall:.1f} s ({rate}), {cache.hits} plans already cached; "
          f"statuses {statuses}; strict-parseable (format-consistent) {strict}/{len(results)} "
          f"({strict / max(1, len(results)):.1%}); cache {args.cache} ({len(cache)} plans)")
    if args.agree_with:
        same, compared = plan_agreement(results, items, suite, args.seed, Path(args.agree_with))
        print(f"cleaned subgoals equal to {args.agree_with}'s on the same case (and strict-parseable): "
              f"{same}/{compared}")
    cache.close()
    return 0


def run_serve_planner(args) -> int:
    PLANNERS.check(args.planner)  # a wrong name fails now; the model itself loads while the server answers 503
    if args.max_queue < 1:
        raise ValueError(f"--max-queue must be >= 1, got {args.max_queue}")
    info = getattr(PLANNERS.factory(args.planner), "info", None)
    if info is not None:
        check_servable(info)  # scene and none cannot plan from a request: refused before anything loads
    print(f"serving planner {args.planner} as model {args.model_name!r} on http://{args.host}:{args.port}/v1 "
          f"(503 until it has loaded)", flush=True)
    serve(lambda: build_planner(args), args.host, args.port, args.model_name,
          max_body_bytes=args.max_body_mb * 1024 * 1024, max_queue=args.max_queue)
    return 0
