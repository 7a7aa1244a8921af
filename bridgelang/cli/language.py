"""The language instrument: ``language record``, ``language summary`` and ``language report``."""

from __future__ import annotations

from pathlib import Path

from bridgelang.cli.common import add, warn_if_dirty


def add_parsers(sub) -> None:
    p = add(sub, "language", "the language table: record a policy's runs, write the summary, write the report", None)
    lsub = p.add_subparsers(dest="language_command", required=True, metavar="ACTION")
    q = add(lsub, "record", "keep a policy's runs (arms, null replay, probe) as one compact language run", run_record)
    q.add_argument("runs", nargs="+", help="reports/<run-id> of one configuration, a language run (.json) recorded before "
                   "(to extend it), or recorded baselines (baselines/recorded/*.json) of one run")
    q.add_argument("--label", required=True, help="the policy's label in the table, e.g. learned-state-token-reader")
    q.add_argument("--positive-control", action="store_true", help="the policy was built to read the plan")
    q.add_argument("--out", default="baselines/language/runs", help="where language runs are kept")
    q = add(lsub, "summary", "write baselines/language/summary.json from the language runs", run_summary)
    q.add_argument("--runs", default="baselines/language/runs")
    q.add_argument("--out", default="baselines/language/summary.json")
    q = add(lsub, "report", "write the language table as markdown and HTML from the language runs", run_report)
    q.add_argument("--runs", default="baselines/language/runs")
    q.add_argument("--out", default="baselines/reports/language", help="output path without suffix")


def run_record(args) -> int:
    from bridgelang.analysis.language import record_runs  # scipy: only for these commands

    path = record_runs([Path(r) for r in args.runs], args.label, args.positive_control, Path(args.out))
    print(f"wrote {path}")
    return 0


def run_summary(args) -> int:
    from bridgelang.analysis.language import write_summary

    print(f"wrote {write_summary(Path(args.runs), Path(args.out))}")
    return 0


def run_report(args) -> int:
    from bridgelang.analysis.language_report import write_language_report

    warn_if_dirty()  # before writing: the commit the report names
    md, page = write_language_report(Path(args.runs), Path(args.out))
    print(f"wrote {md} and {page}")
    return 0
