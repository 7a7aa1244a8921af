"""The ``bridgelang`` command. The bench itself stays plain pytest (``pytest bench``).

Subcommands: ``tasks`` (the catalog), ``versions``, ``summary RUN``, ``table RUN --out F``, ``plan`` (pre-generate a
suite's plans into the cache; resumable) and ``serve-planner`` (a planner behind an OpenAI-compatible route).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _tasks(args) -> int:
    from bridgelang.envs.suites import check_suite, tasks

    for suite in args.suite or ["libero_spatial", "libero_object", "libero_goal", "libero_10"]:
        for t in tasks(check_suite(suite)):
            print(f"{t.key}\t{t.language}")
    return 0


def _versions(args) -> int:
    from bridgelang.results import versions

    print(json.dumps(versions(), indent=2))
    return 0


def _summary(args) -> int:
    from bridgelang import summary
    from bridgelang.results import read_records

    path = Path(args.run)
    path = path / "episodes.jsonl" if path.is_dir() else path
    if not path.exists():
        print(f"no episode records at {path}", file=sys.stderr)
        return 2
    records = read_records(path)
    print(summary.labels(records))
    print(summary.suite_mode_table(records))
    print(summary.timing_line(records))
    return 0


def _table(args) -> int:
    """Write a run's per-task table (JSON with config and versions, and markdown)."""
    from bridgelang import summary
    from bridgelang.results import git_commit, read_records

    run = Path(args.run)
    records = read_records(run / "episodes.jsonl")
    meta = json.loads((run / "run.json").read_text()) if (run / "run.json").exists() else {}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    commit = args.commit or meta.get("commit") or f"{git_commit()} (HEAD when tabled; the run did not record one)"
    body = {"source_run": run.name, "commit": commit, "config": meta.get("config"), "versions": records[0]["versions"] if records else {},
            "labels": summary.labels(records) if records else "", "suites": summary.suite_mode_table(records),
            "tasks": summary.per_task_rows(records)}
    out.with_suffix(".json").write_text(json.dumps(body, indent=1) + "\n")
    md = [f"# Per-task results of run {run.name}", "", f"Code: commit `{body['commit']}`. {body['labels']}", "", "```", body["suites"], "```", "",
          summary.per_task_markdown(records), "", f"Versions: `{json.dumps(body['versions'])}`", ""]
    out.with_suffix(".md").write_text("\n".join(md))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')} ({len(records)} episodes)")
    return 0


def _build_planner(args):
    from bridgelang.bench_config import planner_options
    from bridgelang.planners import PLANNERS

    return PLANNERS.build(PLANNERS.check(args.planner), **planner_options(args.planner_option))


def _plan(args) -> int:
    """Plan every (task, init state) of a suite once into the cache; a rerun only fills gaps."""
    from tqdm import tqdm

    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import check_suite, tasks
    from bridgelang.instruct import first_frame
    from bridgelang.planners.cache import PlanCache
    from bridgelang.rollout import reset_and_settle

    suite = check_suite(args.suite)
    if not 1 <= args.episodes <= 50:
        raise ValueError(f"--episodes must be 1..50, got {args.episodes}")
    cache = PlanCache(_build_planner(args), Path(args.cache))
    protocol, info = get_protocol(args.protocol), cache.info
    statuses: dict[str, int] = {}
    from bridgelang.envs.libero_env import LiberoEnv

    with tqdm(total=len(tasks(suite)) * args.episodes, desc=f"plans {suite}", unit="plan") as bar:
        for task in tasks(suite):
            with LiberoEnv(task, cameras=info.needs_image, camera_size=protocol.camera_size) as env:
                for init in range(args.episodes):
                    reset_and_settle(env, init, protocol)
                    image, scene = first_frame(env, info, task.language)
                    result = cache.plan(image, task.language, scene)
                    statuses[result.status] = statuses.get(result.status, 0) + 1
                    bar.update(1)
    print(f"{cache.calls} planner calls made, {cache.hits} plans already cached; statuses {statuses}; cache {args.cache} "
          f"({len(cache)} plans)")
    cache.close()
    return 0


def _serve_planner(args) -> int:
    from bridgelang.serve import serve

    planner = _build_planner(args)
    print(f"serving planner {planner.info.name} ({planner.info.kind}) on http://{args.host}:{args.port}/v1", flush=True)
    serve(planner, args.host, args.port, args.model_name)
    return 0


def _planner_args(p) -> None:
    p.add_argument("--planner", default="scene", help="planner backend name (default: scene)")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE", help="planner option, repeatable")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bridgelang", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("tasks", help="list the tasks of suites")
    p.add_argument("--suite", action="append", help="suite name (repeatable)")
    p.set_defaults(func=_tasks)
    p = sub.add_parser("versions", help="print the simulator and package versions results record")
    p.set_defaults(func=_versions)
    p = sub.add_parser("summary", help="print the results table of a run")
    p.add_argument("run", help="reports/<run-id> or its episodes.jsonl")
    p.set_defaults(func=_summary)
    p = sub.add_parser("table", help="write a run's per-task table as JSON and markdown")
    p.add_argument("run", help="reports/<run-id>")
    p.add_argument("--out", required=True, help="output path without suffix, e.g. baselines/scripted-none")
    p.add_argument("--commit", help="the commit the run's code was at, if run.json does not record it")
    p.set_defaults(func=_table)
    p = sub.add_parser("plan", help="pre-generate a suite's plans into the plan cache (resumable)")
    p.add_argument("--suite", required=True)
    p.add_argument("--episodes", type=int, default=50, help="init states 0..N-1 (default 50)")
    p.add_argument("--cache", default="reports/plan_cache.sqlite", help="the bench's plan cache")
    p.add_argument("--protocol", default="openvla")
    _planner_args(p)
    p.set_defaults(func=_plan)
    p = sub.add_parser("serve-planner", help="serve a planner on an OpenAI-compatible /v1/chat/completions route")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--model-name", default="planner", help="the model id the server reports")
    _planner_args(p)
    p.set_defaults(func=_serve_planner)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"bridgelang: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
