"""A run in another tool's format: ``export RUN --format inspect`` (Inspect AI eval logs)."""

from __future__ import annotations

from pathlib import Path

from bridgelang.cli.common import add
from bridgelang.core.run import META
from bridgelang.core.store import RECORDS
from bridgelang.extras import MissingExtraError

FORMATS = ("inspect",)


def add_parsers(sub) -> None:
    p = add(sub, "export", "write a run as Inspect AI eval logs for `inspect view`, one per suite and mode",
            run_export)
    p.add_argument("run", help="reports/<run-id>")
    # no argparse choices: an unknown format is refused in the project's one-line error (exit 2) like other bad input
    p.add_argument("--format", required=True, metavar="FORMAT", help=f"one of: {', '.join(FORMATS)}")
    p.add_argument("--out", help="output directory (default: RUN/inspect)")


def check_run_dir(run: Path) -> None:
    """A folder the bench wrote, before anything is imported or created."""
    if not run.is_dir() or not (run / RECORDS).is_file():
        raise ValueError(f"{str(run)!r} is not a run: expected a run directory (reports/<run-id>) holding {RECORDS} "
                         f"(and {META})")


def run_export(args) -> int:
    if args.format not in FORMATS:
        raise ValueError(f"unknown export format {args.format!r}; expected one of: {', '.join(FORMATS)}")
    run = Path(args.run)
    check_run_dir(run)
    from bridgelang.analysis.inspect_logs import export_run  # scipy (the Wilson interval): only when exporting

    try:
        written = export_run(run, Path(args.out) if args.out else None)
    except MissingExtraError as exc:  # inspect_ai not installed: say which extra, never a traceback
        raise ValueError(str(exc)) from None
    for path, samples in written:
        print(f"wrote {path} ({samples} sample{'' if samples == 1 else 's'})")
    return 0
