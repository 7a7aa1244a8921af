"""Pairing episodes across arms, and the asymmetry check built on it.

Two arms are compared only on the same (suite, task, init state, seed) cases. For a planner
mode against ``none`` the discordant pairs are the whole story: a *fix* failed without the
plan and succeeded with it, a *break* succeeded without it and failed with it. The paper's
claim that the plan "rarely" breaks what worked is the break count, its ratio to the fixes,
and the exact McNemar p-value.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

from bridgelang.analysis.stats import Rate, mcnemar_exact
from bridgelang.core.case import mode_order, suite_order

ALL = "all suites"


def success_rate(records: list) -> Rate:
    return Rate(sum(r.succeeded for r in records), len(records))


def outcomes(records: list, mode: str) -> dict[tuple, bool]:
    """Case -> success for one mode; a case played twice keeps its last record."""
    return {r.pair_key: r.succeeded for r in records if r.mode == mode}


@dataclass(frozen=True)
class Paired:
    """Outcomes of two arms on their shared cases."""

    both: int  # success in both
    neither: int
    fixes: int  # failure in the reference arm, success in the other
    breaks: int  # success in the reference arm, failure in the other

    @property
    def n(self) -> int:
        return self.both + self.neither + self.fixes + self.breaks

    @property
    def reference_rate(self) -> Rate:
        return Rate(self.both + self.breaks, self.n)

    @property
    def other_rate(self) -> Rate:
        return Rate(self.both + self.fixes, self.n)

    @property
    def break_fix_ratio(self) -> float:
        """breaks / fixes: inf when something broke and nothing was fixed, nan when neither."""
        if self.fixes:
            return self.breaks / self.fixes
        return math.inf if self.breaks else math.nan

    @property
    def p_value(self) -> float:
        return mcnemar_exact(self.fixes, self.breaks)


def pair(reference: dict[tuple, bool], other: dict[tuple, bool]) -> Paired:
    counts = defaultdict(int)
    for key in reference.keys() & other.keys():
        counts[(reference[key], other[key])] += 1
    return Paired(both=counts[(True, True)], neither=counts[(False, False)],
                  fixes=counts[(False, True)], breaks=counts[(True, False)])


@dataclass(frozen=True)
class AsymmetryRow:
    mode: str
    suite: str
    paired: Paired


def asymmetry(records: list, reference_mode: str = "none") -> list[AsymmetryRow]:
    """Every other mode against ``reference_mode`` on identical cases, per suite and over all."""
    modes = [m for m in mode_order({r.mode for r in records}) if m != reference_mode]
    suites = suite_order({r.suite for r in records})
    ref = outcomes(records, reference_mode)
    rows = []
    for mode in modes:
        other = outcomes(records, mode)
        for suite in suites:
            rows.append(AsymmetryRow(mode, suite, pair(_only(ref, suite), _only(other, suite))))
        if len(suites) > 1:
            rows.append(AsymmetryRow(mode, ALL, pair(ref, other)))
    return [r for r in rows if r.paired.n] if ref else []


def _only(outcome: dict[tuple, bool], suite: str) -> dict[tuple, bool]:
    return {k: v for k, v in outcome.items() if k[0] == suite}


def flips(reference: dict[tuple, bool], other: dict[tuple, bool]) -> list[tuple[tuple, bool, bool]]:
    """The shared cases whose outcome differs: (case, reference outcome, other outcome)."""
    return sorted((k, reference[k], other[k]) for k in reference.keys() & other.keys() if reference[k] != other[k])


def ratio_text(value: float) -> str:
    if math.isnan(value):
        return "-"
    return "inf" if math.isinf(value) else f"{value:.2f}"


@dataclass(frozen=True)
class RunPairRow:
    """One suite (or all suites) of two runs compared on their shared cases."""

    suite: str
    paired: Paired
    same_trajectory: int  # pairs whose trajectory hashes are equal: the same actions and final state


def compare_runs(reference: list, other: list) -> list[RunPairRow]:
    """Two runs of the same cases (say ``--sim stock`` and ``--sim fast``), pair by pair: each
    case with its mode is one pair; a case only one run played is left out."""
    ref = {(r.pair_key, r.mode): r for r in reference}
    oth = {(r.pair_key, r.mode): r for r in other}
    shared = ref.keys() & oth.keys()
    suites = suite_order({key[0][0] for key in shared})
    rows = []
    for suite in suites + ([ALL] if len(suites) > 1 else []):
        keys = [k for k in shared if suite == ALL or k[0][0] == suite]
        paired = pair({k: ref[k].succeeded for k in keys}, {k: oth[k].succeeded for k in keys})
        same = sum(ref[k].trajectory_hash is not None and ref[k].trajectory_hash == oth[k].trajectory_hash for k in keys)
        rows.append(RunPairRow(suite, paired, same))
    return rows


@dataclass(frozen=True)
class NullRow:
    """The noise floor of the asymmetry check for one suite (or all): ``none`` against ``none``
    replayed under other seeds on the same (suite, task, init state). No text changed, so every
    discordant pair here is what a seed change alone flips."""

    suite: str
    reference_seeds: tuple[int, ...]
    other_seeds: tuple[int, ...]
    paired: Paired

    @property
    def flips(self) -> int:
        return self.paired.fixes + self.paired.breaks

    @property
    def flip_rate(self) -> Rate:
        return Rate(self.flips, self.paired.n)

    def text(self) -> str:
        return f"{self.flips}/{self.paired.n} ({100 * self.flip_rate.value:.1f}%)"


def split_null(records: list) -> tuple[list, list]:
    """(the arms' records, the extra ``none`` records that measure the noise floor).

    The arms are the seeds any other mode was played under; ``none`` records under other seeds
    are the null replay. A run of ``none`` alone under several seeds keeps its first seed as the
    arm and the rest as the replay. Without a second seed there is no replay."""
    arm_seeds = {r.seed for r in records if r.mode != "none"}
    if not arm_seeds:
        seeds = sorted({r.seed for r in records})
        arm_seeds = set(seeds[:1])
    arms = [r for r in records if r.seed in arm_seeds]
    replay = [r for r in records if r.seed not in arm_seeds and r.mode == "none"]
    return arms, replay


def null_floor(arms: list, replay: list) -> list[NullRow]:
    """Per suite and over all: each replayed ``none`` case against the arm's ``none`` on the same
    (suite, task, init state), under the arm's lowest seed."""
    reference: dict[tuple, tuple[int, bool]] = {}
    for r in sorted((r for r in arms if r.mode == "none"), key=lambda r: r.seed, reverse=True):
        reference[(r.suite, r.task_id, r.init_state)] = (r.seed, r.succeeded)
    ref, other, ref_seeds, other_seeds = {}, {}, set(), set()
    for r in replay:
        key = (r.suite, r.task_id, r.init_state)
        if key in reference:
            seed, ok = reference[key]
            ref[(*key, r.seed)], other[(*key, r.seed)] = ok, r.succeeded
            ref_seeds.add(seed)
            other_seeds.add(r.seed)
    if not ref:
        return []
    suites = suite_order({k[0] for k in ref})
    rows = [NullRow(s, tuple(sorted(ref_seeds)), tuple(sorted(other_seeds)), pair(_only(ref, s), _only(other, s)))
            for s in suites]
    if len(suites) > 1:
        rows.append(NullRow(ALL, tuple(sorted(ref_seeds)), tuple(sorted(other_seeds)), pair(ref, other)))
    return rows


def null_by_suite(records: list) -> dict[str, NullRow]:
    arms, replay = split_null(records)
    return {row.suite: row for row in null_floor(arms, replay)}
