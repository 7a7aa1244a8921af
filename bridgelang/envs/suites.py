"""The LIBERO task catalog: suite -> tasks (id, name, language, BDDL path, init states).

Reads LIBERO's own benchmark tables (task order 0, the identity order) so that task ids match
the ones OpenVLA and LeRobot report.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
from dataclasses import dataclass

from bridgelang.registry import check_name

MAIN_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
SUITES = MAIN_SUITES + ("libero_90",)
N_INIT_STATES = 50


@dataclass(frozen=True)
class TaskSpec:
    suite: str
    task_id: int
    name: str
    language: str
    bddl_path: str
    init_states_path: str

    @property
    def key(self) -> str:
        return f"{self.suite}-t{self.task_id:02d}"


def check_suite(suite: str) -> str:
    return check_name("suite", suite, list(SUITES))


@functools.cache
def _benchmark(suite: str):
    from libero.libero import benchmark  # heavy-ish: reads LIBERO tables

    with contextlib.redirect_stdout(io.StringIO()):  # it prints its task order
        return benchmark.get_benchmark_dict()[suite](task_order_index=0)


@functools.cache
def tasks(suite: str) -> tuple[TaskSpec, ...]:
    from libero.libero import get_libero_path

    bench = _benchmark(check_suite(suite))
    out = []
    for i in range(bench.n_tasks):
        t = bench.get_task(i)
        init_path = os.path.join(get_libero_path("init_states"), t.problem_folder, t.init_states_file)
        out.append(TaskSpec(suite, i, t.name, t.language, bench.get_task_bddl_file_path(i), init_path))
    return tuple(out)


def get_task(suite: str, task_id: int) -> TaskSpec:
    all_tasks = tasks(suite)
    if not 0 <= task_id < len(all_tasks):
        raise ValueError(f"task id {task_id} out of range for {suite}: expected 0..{len(all_tasks) - 1}")
    return all_tasks[task_id]


@functools.cache
def init_states(suite: str, task_id: int):
    """The task's fixed initial MuJoCo states, shape (50, n)."""
    return _benchmark(check_suite(suite)).get_task_init_states(task_id)
