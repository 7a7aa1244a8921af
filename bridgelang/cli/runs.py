"""Recorded runs: ``summary``, ``compare``, ``table``, ``merge``, ``launch`` and ``replay``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bridgelang.analysis.retrace import retraced
from bridgelang.cli.common import add
from bridgelang.cli.sequential import sequential_args
from bridgelang.core.store import RECORDS, new_run_id, read_records, read_run
from bridgelang.runner.config import config_differences
from bridgelang.runner.launch import launch
from bridgelang.runner.merge import merge_runs
from bridgelang.runner.replay import replay_case


def add_parsers(sub) -> None:
    p = add(sub, "summary", "print the results table of a run", run_summary)
    p.add_argument("run", help="reports/<run-id> or its episodes.jsonl")
    p = add(sub, "compare", "pair two runs' outcomes on their shared cases (flips, McNemar, same trajectories)",
            run_compare)
    p.add_argument("reference", help="reports/<run-id> of the reference run, e.g. played with --sim stock")
    p.add_argument("other", help="reports/<run-id> of the run compared with it")
    p.add_argument("--sequential", action="store_true",
                   help="also play the sequential paired test over the shared cases (docs/sequential.md)")
    sequential_args(p)
    p.add_argument("--order-seed", type=int, default=0, help="seed of the stratified case order (default 0)")
    p = add(sub, "table", "write the per-task table of one or more runs as JSON and markdown", run_table)
    p.add_argument("run", nargs="+", help="reports/<run-id> (several runs: each case may be in one only)")
    p.add_argument("--modes", help="only these modes, comma-separated (default: all in the runs)")
    p.add_argument("--out", required=True, help="output path without suffix, e.g. baselines/scripted-none")
    p.add_argument("--commit", help="the commit the run's code was at, if run.json does not record it")
    p = add(sub, "merge", "join shards or partial runs of one configuration into one run", run_merge)
    p.add_argument("runs", nargs="+", help="reports/<run-id> directories")
    p.add_argument("--out", required=True, help="the merged run's directory (new)")
    p = add(sub, "launch", "run N shards of `pytest bench` with submitit (Slurm or local) and merge them", run_launch)
    p.add_argument("--executor", default="local", choices=["local", "slurm"])
    p.add_argument("--shards", type=int, required=True)
    p.add_argument("--run-id", help="the merged run's id (default: timestamp + random)")
    p.add_argument("--reports-dir", default="reports")
    p.add_argument("--partition", help="Slurm partition")
    p.add_argument("--cpus-per-task", type=int, help="Slurm cpus per task")
    p.add_argument("--timeout-min", type=int, help="per-shard time limit in minutes (default 1440)")
    p.add_argument("bench_args", nargs=argparse.REMAINDER,
                   help="after --: the `pytest bench` options, e.g. -- --suites libero_goal")
    p = add(sub, "replay", "play a recorded case again (camera on), check outcome and trajectory hash", run_replay)
    p.add_argument("run", help="reports/<run-id>")
    p.add_argument("case_id", help="e.g. libero_goal-t03-i07-s7-none")
    p.add_argument("--video", help="write the agentview camera to this MP4")


def run_summary(args) -> int:
    from bridgelang.analysis import summary  # scipy and statsmodels: only for the commands that use them

    path = Path(args.run)
    path = path / RECORDS if path.is_dir() else path
    if not path.exists():
        print(f"no episode records at {path}", file=sys.stderr)
        return 2
    for line in summary.short_form(read_records(path)):
        print(line)
    return 0


def run_compare(args) -> int:
    from bridgelang.analysis.pairs import compare_runs

    if args.sequential:
        from bridgelang.analysis.sequential import Design

        Design(alpha=args.alpha, effect=args.effect)  # bad --alpha or --effect: one line, before reading runs
    (meta_a, ref), (meta_b, other) = (read_run(Path(r), need_meta=False) for r in (args.reference, args.other))
    config_a, config_b = ((m.run_config if m is not None else None) or {} for m in (meta_a, meta_b))
    changes = config_differences(config_a, config_b) if config_a and config_b else []
    print(f"{args.other} against {args.reference}" + (f" (config: {'; '.join(changes)})" if changes else ""))
    rows = compare_runs(ref, other)
    if not rows:
        print("no shared cases: the runs played different cases", file=sys.stderr)
        return 2
    for row in rows:
        p = row.paired
        print(f"{row.suite}: {p.n} pairs; reference {p.reference_rate}, other {p.other_rate}; "
              f"flipped {p.fixes + p.breaks} ({p.fixes} to success, {p.breaks} to failure), "
              f"exact McNemar p = {p.p_value:.3f}; identical trajectories {row.same_trajectory}/{p.n}")
    for group in retraced(ref, other):  # another CPU class retraces otherwise; the same class is a real change
        print(group.text("reference", "other"))
    if args.sequential:
        print(_sequential_line(ref, other, args))
    return 0


def _sequential_line(ref: list, other: list, args) -> str:
    """The sequential test over every shared (case, mode) pair, beside the fixed design's McNemar."""
    from bridgelang.analysis.pairs import pair
    from bridgelang.analysis.sequential import Design, run_pairs
    from bridgelang.analysis.sequential_summary import fixed_decision

    a = {(*r.pair_key, r.mode): r.succeeded for r in ref}
    b = {(*r.pair_key, r.mode): r.succeeded for r in other}
    n = len(a.keys() & b.keys())
    design = Design(alpha=args.alpha, effect=args.effect, max_pairs=n)
    decision = run_pairs(a, b, design, args.order_seed)
    return (f"sequential (alpha {args.alpha:g}, effect {args.effect:g}, order seed {args.order_seed}): "
            f"{decision.text()}, {n - decision.pairs} of {n} pairs unneeded; "
            f"fixed design ({n} pairs, exact McNemar): {fixed_decision(pair(a, b), args.alpha)}")


def run_table(args) -> int:
    from bridgelang.analysis.table import write_table

    modes = args.modes.split(",") if args.modes else None
    json_path, md_path, n = write_table([Path(r) for r in args.run], Path(args.out), modes, args.commit)
    print(f"wrote {json_path} and {md_path} ({n} episodes)")
    return 0


def run_merge(args) -> int:
    meta, n = merge_runs([Path(r) for r in args.runs], Path(args.out))
    print(f"merged {len(args.runs)} runs into {args.out}: {n} episodes, config {meta.config_hash}")
    return 0


def run_launch(args) -> int:
    slurm = {k: v for k, v in (("slurm_partition", args.partition), ("cpus_per_task", args.cpus_per_task),
                               ("timeout_min", args.timeout_min)) if v is not None}
    bench_args = [a for a in args.bench_args if a != "--"]
    out = launch(bench_args, shards=args.shards, run_id=args.run_id or new_run_id(), reports_dir=Path(args.reports_dir),
                 executor=args.executor, slurm=slurm)
    print(f"{len(out.shards)} shards (exit codes {list(out.shard_exit_codes)}) merged into {out.run_dir}: "
          f"{out.episodes} episodes")
    for line in out.failed:
        print(f"shard failed: {line}", file=sys.stderr)
    return 1 if out.failed or not out.episodes else 0


def run_replay(args) -> int:
    done = replay_case(Path(args.run), args.case_id, Path(args.video) if args.video else None)
    print(done.line())
    return 0 if done.same else 1
