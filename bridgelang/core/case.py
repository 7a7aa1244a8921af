"""A case: one episode's identity — suite, task, init state, seed and fusion mode.

Its id is the pytest id (``libero_goal-t03-i07-s7-cleaned``), the key of its record in the
store, and what ``-k``, ``--resume``, ``merge`` and ``replay`` select by. Two arms are paired on
the case without its mode (``pair_key``); the scene is seeded from the same four values, so
every mode of a case sees the same scene.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bridgelang.core.seeds import CASE, DONOR, derive_seed

# The paper's suite order, used wherever suites are listed; other suites follow alphabetically.
MAIN_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
DEFAULT_SEED = 7  # the OpenVLA protocol's seed
# Fusion modes in the order of the paper's tables (none first: every mode is compared with it)...
PAPER_MODES = ("none", "cleaned", "raw", "full", "random", "common_action")
# ... then the controls that isolate one factor each (text.fuse says what each one sends)
CONTROL_MODES = ("blank", "shuffled", "other_plan", "subgoals_only")
MODES = PAPER_MODES + CONTROL_MODES

_ID = re.compile(r"^(?P<suite>[A-Za-z0-9_.]+)-t(?P<task>\d+)-i(?P<init>\d+)-s(?P<seed>-?\d+)-(?P<mode>[a-z_]+)$")


@dataclass(frozen=True, order=True)
class Case:
    suite: str
    task_id: int
    init_state: int
    seed: int
    mode: str

    @property
    def id(self) -> str:
        return f"{self.suite}-t{self.task_id:02d}-i{self.init_state:02d}-s{self.seed}-{self.mode}"

    @property
    def task_key(self) -> str:
        return f"{self.suite}-t{self.task_id:02d}"

    @property
    def pair_key(self) -> tuple[str, int, int, int]:
        """What pairs episodes across arms: the same suite, task, init state and seed."""
        return (self.suite, self.task_id, self.init_state, self.seed)

    @property
    def scene_seed(self) -> int:
        return scene_seed(*self.pair_key)

    @classmethod
    def parse(cls, case_id: str) -> "Case":
        m = _ID.match(case_id.strip())
        if not m:
            raise ValueError(f"not a case id: {case_id!r}; expected SUITE-tNN-iNN-sSEED-MODE, e.g. libero_goal-t03-i07-s7-none")
        return cls(m["suite"], int(m["task"]), int(m["init"]), int(m["seed"]), m["mode"])


def scene_seed(suite: str, task_id: int, init_state: int, seed: int) -> int:
    """The seed of a case's scene, policy sampling and controls: a function of the case alone
    (not of what ran before it, nor of the worker), the same for every mode."""
    return derive_seed(CASE, suite, task_id, init_state, seed)


def donor_task(suite: str, task_id: int, n_tasks: int) -> int:
    """The other task of the suite whose plan mode ``other_plan`` appends: every task of a suite
    is shifted by one seeded offset in 1..n-1, so no task is its own donor and each task is one
    task's donor."""
    if n_tasks < 2:
        raise ValueError(f"{suite} has {n_tasks} task; mode other_plan needs another task of the same suite")
    return (task_id + 1 + derive_seed(DONOR, suite) % (n_tasks - 1)) % n_tasks


def suite_order(suites) -> list[str]:
    """Suites in the paper's order (spatial, object, goal, 10), the others after, sorted."""
    present = set(suites)
    return [s for s in MAIN_SUITES if s in present] + sorted(present - set(MAIN_SUITES))


def mode_order(modes) -> list[str]:
    """Modes in the tables' order (none first), unknown ones after, sorted."""
    present = set(modes)
    return [m for m in MODES if m in present] + sorted(present - set(MODES))
