"""``suites``, ``tasks`` and ``versions``: what the installed LIBERO offers and what results record."""

from __future__ import annotations

import json

from bridgelang.cli.common import add
from bridgelang.core.case import MAIN_SUITES
from bridgelang.core.record import versions
from bridgelang.envs.protocol import base_suite
from bridgelang.envs.suites import available_suites, check_suite, n_init_states, tasks


def add_parsers(sub) -> None:
    p = add(sub, "tasks", "list the tasks of suites (default: the four main suites)", run_tasks)
    p.add_argument("--suite", action="append", help="suite name (repeatable)")
    add(sub, "suites", "list every suite the installed LIBERO provides", run_suites)
    add(sub, "versions", "print the simulator and package versions results record", run_versions)


def run_tasks(args) -> int:
    for suite in args.suite or MAIN_SUITES:
        for t in tasks(check_suite(suite)):
            print(f"{t.key}\t{t.language}")
    return 0


def run_suites(args) -> int:
    for suite in available_suites():
        print(f"{suite}\t{len(tasks(suite))} tasks\t{n_init_states(suite)} init states\tstep limit of {base_suite(suite)}")
    return 0


def run_versions(args) -> int:
    print(json.dumps(versions(), indent=2))
    return 0
