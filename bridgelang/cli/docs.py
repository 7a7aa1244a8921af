"""``docs/cli.md``, generated from the parser: ``python -m bridgelang.cli.docs [--check]``.

The page is ``bridgelang --help`` and every command's ``--help``, exactly as they print (the
help layout has a fixed width), so the documented command list cannot drift from the command.
``--check`` exits 1 when the page on disk differs; a test runs it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bridgelang.cli import build_parser

PAGE = Path(__file__).resolve().parents[2] / "docs" / "cli.md"
INTRO = ("Generated from the parser by `python -m bridgelang.cli.docs`; a test checks it equals what "
         "`bridgelang --help` and each command's `--help` print. The bench itself is plain pytest: its options are "
         "in `pytest bench --help` under \"bridgelang benchmark\" and in [benchmark.md](benchmark.md).")


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps its sub-parsers only here
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def page() -> str:
    parser = build_parser()
    parts = ["# The command line", "", INTRO, "", "```text", "$ bridgelang --help", parser.format_help().rstrip(), "```"]
    for name, sub in subparsers(parser).items():
        parts += ["", f"## {name}", "", "```text", f"$ bridgelang {name} --help", sub.format_help().rstrip(), "```"]
        for inner, subsub in subparsers(sub).items():
            parts += ["", f"### {name} {inner}", "", "```text", f"$ bridgelang {name} {inner} --help",
                      subsub.format_help().rstrip(), "```"]
    return "\n".join(parts) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bridgelang.cli.docs", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/cli.md differs instead of writing it")
    text = page()
    if ap.parse_args(argv).check:
        if PAGE.read_text() != text:
            print(f"{PAGE} differs from the parser's help: run `python -m bridgelang.cli.docs`", file=sys.stderr)
            return 1
        print(f"{PAGE} matches `bridgelang --help`")
        return 0
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
