"""The ``bridgelang`` command: one module per command group, each adding its own sub-parsers.

The bench itself stays plain pytest (``pytest bench``). ``bridgelang --help`` lists the
commands; ``docs/cli.md`` is generated from this parser (``python -m bridgelang.cli.docs``),
and a test checks the two agree.
"""

from __future__ import annotations

import argparse
import sys

from bridgelang.envs import runtime

runtime.pin_blas_kernel()  # before the command groups load numpy: episodes the CLI plays match the bench's

from bridgelang.cli import (  # noqa: E402
    catalog, datasets, delivery, demos, exporting, gating, language, planning, runs, sequential, serving)
from bridgelang.cli.common import formatter  # noqa: E402
from bridgelang.core.errors import StoreError  # noqa: E402

GROUPS = (catalog, runs, sequential, exporting, gating, language, delivery, planning, serving, datasets, demos)
DESCRIPTION = "The Plug-and-Think planner and its LIBERO benchmark harness (the bench itself: pytest bench)."


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bridgelang", description=DESCRIPTION, formatter_class=formatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:  # bad input: what was wrong and what was expected
        print(f"bridgelang: error: {exc}", file=sys.stderr)
        return 2
    except StoreError as exc:  # a run's file could not be written: the path, the cause, what was left
        print(f"bridgelang: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
