"""The ``bridgelang`` command. The bench itself stays plain pytest (``pytest bench``).

Subcommands now: ``tasks`` (the catalog), ``versions``, ``summary RUN``. Later issues add
``plan``, ``report``, ``gate``, ``serve-policy``, ``merge``, ``dataset`` and ``train``.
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
