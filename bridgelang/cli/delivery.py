"""The delivery comparison's committed figures: ``delivery record`` and ``delivery summary``."""

from __future__ import annotations

from pathlib import Path

from bridgelang.cli.common import add


def add_parsers(sub) -> None:
    p = add(sub, "delivery", "the delivery comparison (a plan appended against one subgoal at a time): record a "
                             "policy's runs, write baselines/sequenced/summary.json", None)
    dsub = p.add_subparsers(dest="delivery_command", required=True, metavar="ACTION")
    q = add(dsub, "record", "keep a policy's delivery runs (its arms, and none under another seed) as one compact run",
            run_record)
    q.add_argument("runs", nargs="+", help="reports/<run-id> of one configuration, or a delivery run (.json) "
                                           "recorded before, to extend it")
    q.add_argument("--label", required=True, help="the policy's label in the summary, e.g. learned-state-subgoal-segments")
    q.add_argument("--out", default="baselines/sequenced/runs", help="where delivery runs are kept")
    q = add(dsub, "summary", "write baselines/sequenced/summary.json from the delivery runs", run_summary)
    q.add_argument("--runs", default="baselines/sequenced/runs")
    q.add_argument("--out", default="baselines/sequenced/summary.json")


def run_record(args) -> int:
    from bridgelang.analysis.delivery_summary import record_delivery_runs  # scipy: only for these commands

    print(f"wrote {record_delivery_runs([Path(r) for r in args.runs], args.label, Path(args.out))}")
    return 0


def run_summary(args) -> int:
    from bridgelang.analysis.delivery_summary import write_summary

    print(f"wrote {write_summary(Path(args.runs), Path(args.out))}")
    return 0
