"""A case: one episode's identity — suite, task, init state, seed and arm.

Its id is the pytest id (``libero_goal-t03-i07-s7-cleaned``), the key of its record in the
store, and what ``-k``, ``--resume``, ``merge`` and ``replay`` select by. Two arms are paired on
the case without its mode (``pair_key``); the scene is seeded from the same four values, so
every mode of a case sees the same scene.

A case's ``mode`` is its arm (``Arm``): the fusion mode, and, when the plan is delivered one
subgoal at a time instead of appended once, the delivery and the detector that says a subgoal
is done after a dash (``cleaned-sequenced_oracle``). Every table, pairing and baseline keys on
``mode``, so a sequenced arm is an arm of its own; the paper's appended delivery keeps the bare
mode name, and with it every case id and baseline recorded before deliveries existed.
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

# How the plan reaches the policy: appended once (the paper's), or one subgoal at a time, alone
# or after the task sentence (runner.sequencing)...
DELIVERIES = ("append", "sequenced", "sequenced_task")
# ... and, for the sequenced ones, what says a subgoal is done: the privileged scene (oracle) or
# the hand's stall (non-privileged)
DETECTORS = ("oracle", "stall")
SEQUENCED_MODES = ("cleaned",)  # the modes whose plan is a list of cleaned subgoals to deliver one by one
PLANLESS = ("none", "blank")  # no plan, so nothing to sequence: played once, appended

_ID = re.compile(r"^(?P<suite>[A-Za-z0-9_.]+)-t(?P<task>\d+)-i(?P<init>\d+)-s(?P<seed>-?\d+)-(?P<mode>[a-z_]+(?:-[a-z_]+)?)$")


@dataclass(frozen=True)
class Arm:
    """What one arm delivers: a fusion mode, how its plan reaches the policy, and (sequenced)
    what says a subgoal is done. ``name`` is the case's and record's ``mode``."""

    mode: str
    delivery: str = "append"
    detector: str | None = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"unknown fusion mode {self.mode!r}; available: {', '.join(MODES)}")
        if self.delivery not in DELIVERIES:
            raise ValueError(f"unknown delivery {self.delivery!r}; available: {', '.join(DELIVERIES)}")
        if self.delivery == "append":
            if self.detector is not None:
                raise ValueError(f"delivery append takes no detector, got {self.detector!r}")
            return
        if self.mode not in SEQUENCED_MODES:
            raise ValueError(f"delivery {self.delivery} gives the policy the cleaned plan's subgoals one at a time: it "
                             f"applies to mode {', '.join(SEQUENCED_MODES)}, not {self.mode!r}")
        if self.detector not in DETECTORS:
            raise ValueError(f"delivery {self.delivery} needs a detector, one of {', '.join(DETECTORS)}; "
                             f"got {self.detector!r}")

    @property
    def sequenced(self) -> bool:
        return self.delivery != "append"

    @property
    def name(self) -> str:
        return self.mode if not self.sequenced else f"{self.mode}-{self.delivery}_{self.detector}"

    @classmethod
    def parse(cls, name: str) -> "Arm":
        """``cleaned`` -> Arm("cleaned"); ``cleaned-sequenced_task_oracle`` -> Arm("cleaned",
        "sequenced_task", "oracle"); anything else is refused with what is expected."""
        mode, dash, rest = name.partition("-")
        if not dash:
            return cls(mode)
        delivery, _, detector = rest.rpartition("_")
        if delivery not in DELIVERIES[1:] or detector not in DETECTORS:
            raise ValueError(f"not an arm: {name!r}; expected MODE or MODE-DELIVERY_DETECTOR with DELIVERY one of "
                             f"{', '.join(DELIVERIES[1:])} and DETECTOR one of {', '.join(DETECTORS)}, "
                             "e.g. cleaned-sequenced_oracle")
        return cls(mode, delivery, detector)


def arms(modes, deliveries=("append",), detectors=("oracle",)) -> tuple[str, ...]:
    """The arms of ``modes`` under ``deliveries``: each plan mode once per delivery (and per
    detector for a sequenced one). ``none`` and ``blank`` have no plan to deliver, so they are
    played once, appended, whatever the deliveries; a plan mode that cannot be sequenced under
    a sequenced delivery is refused (``Arm``)."""
    out = []
    for mode in modes:
        if mode in PLANLESS:
            out.append(mode)
            continue
        for delivery in deliveries:
            out += [Arm(mode).name] if delivery == "append" else [Arm(mode, delivery, d).name for d in detectors]
    return tuple(dict.fromkeys(out))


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

    @property
    def arm(self) -> Arm:
        return Arm.parse(self.mode)

    @classmethod
    def parse(cls, case_id: str) -> "Case":
        m = _ID.match(case_id.strip())
        if not m:
            raise ValueError(f"not a case id: {case_id!r}; expected SUITE-tNN-iNN-sSEED-MODE, e.g. libero_goal-t03-i07-s7-none "
                             "or libero_10-t00-i00-s7-cleaned-sequenced_oracle")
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
    """Modes in the tables' order (none first), each fusion mode's sequenced arms right after it,
    unknown ones after, sorted."""
    present = set(modes)
    known = [m for m in MODES if m in present]
    sequenced = sorted(m for m in present - set(MODES) if m.partition("-")[0] in MODES)
    placed = [a for m in known for a in [m, *(s for s in sequenced if s.partition("-")[0] == m)]]
    orphans = [s for s in sequenced if s not in placed]  # a sequenced arm played without its appended mode
    return placed + orphans + sorted(present - set(MODES) - set(sequenced))
