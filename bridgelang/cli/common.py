"""What several command groups share: the help layout, backend arguments, building a planner."""

from __future__ import annotations

import argparse
import sys

from bridgelang.core.store import git_commit
from bridgelang.envs.protocol import DEFAULT_SIM, SIM_PATHS
from bridgelang.planners import PLANNERS
from bridgelang.runner.config import key_values

HELP_WIDTH = 100  # fixed, so `bridgelang --help` prints the same in every terminal (docs/cli.md is it)


def formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=HELP_WIDTH, max_help_position=32)


def add(sub, name: str, help: str, func, **kw) -> argparse.ArgumentParser:  # noqa: A002 - argparse's word
    """A sub-parser with the shared help layout, running ``func(args)``."""
    p = sub.add_parser(name, help=help, description=help, formatter_class=formatter, **kw)
    p.set_defaults(func=func)
    return p


def warn_if_dirty() -> None:
    """A report names the commit that wrote it: one to be committed is written from a clean tree."""
    commit = git_commit()
    if commit and commit.endswith("+dirty"):
        print(f"note: the report names commit {commit} (uncommitted changes): commit them and write it again "
              "before committing the report", file=sys.stderr)


def planner_args(p) -> None:
    p.add_argument("--planner", default="scene", help="planner backend name (default: scene)")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE", help="planner option, repeatable")


def sim_arg(p) -> None:
    p.add_argument("--sim", default=DEFAULT_SIM, choices=list(SIM_PATHS), help=f"simulator path (default {DEFAULT_SIM})")


def build_planner(args):
    """The planner ``--planner`` and ``--planner-option`` name, options checked first."""
    return PLANNERS.build(PLANNERS.check(args.planner), **key_values(args.planner_option))


def suites_list(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]
