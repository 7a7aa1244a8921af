"""``pytest bench --sequential``: every (suite, mode) comparison against ``none`` played in the
sequential test's stratified order (``analysis.sequential``) and stopped once it is decided.

A comparison's pairs are the run's cases of one suite that have both a ``none`` and a ``mode``
case (the same task, init state and seed). The cases are played pair by pair in the order of
``stratified_order`` over those pair keys (seeded; every suite's comparisons share one order,
so a ``none`` case is played once for all of them), ``none`` first, then the other modes.

The decision is always computed from the run's store, never from what one process saw: the
pairs are fed in the fixed order and feeding stops at the first pair whose two records are not
both there. That prefix is exactly what a serial run would have fed by then, so the decision,
its direction and its number of pairs are the serial run's whatever the number of workers; with
xdist a worker may only see it later (a pair still in flight on another worker holds it back),
so a few more cases get played than serially. Once decided, the comparison's remaining cases
are skipped, and a ``none`` case once every comparison of its suite is decided.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from bridgelang.analysis.sequential import Decision, Design, SequentialPairedTest, stratified_order
from bridgelang.core.case import Case

REFERENCE = "none"
PLAN = "sequential.json"  # in the run directory: the comparisons and their order, for the summary


@dataclass(frozen=True)
class Comparison:
    suite: str
    mode: str  # arm B; arm A is always ``none``
    order: tuple[tuple, ...]  # the pair keys (suite, task, init state, seed) in the order they are played

    @property
    def name(self) -> str:
        return f"{self.mode} vs {REFERENCE} on {self.suite}"

    def case_ids(self, key: tuple) -> tuple[str, str]:
        """The ids of a pair's two cases: (none, mode)."""
        return tuple(Case(*key, m).id for m in (REFERENCE, self.mode))


@dataclass(frozen=True)
class SequentialPlan:
    alpha: float
    effect: float
    seed: int
    comparisons: tuple[Comparison, ...]

    def design(self, comparison: Comparison) -> Design:
        return Design(alpha=self.alpha, effect=self.effect, max_pairs=len(comparison.order))

    def to_dict(self) -> dict:
        return {"alpha": self.alpha, "effect": self.effect, "seed": self.seed,
                "comparisons": [{"suite": c.suite, "mode": c.mode, "order": [list(k) for k in c.order]}
                                for c in self.comparisons]}

    @classmethod
    def from_dict(cls, data: dict) -> SequentialPlan:
        comparisons = tuple(Comparison(c["suite"], c["mode"], tuple(tuple(k) for k in c["order"]))
                            for c in data["comparisons"])
        return cls(float(data["alpha"]), float(data["effect"]), int(data["seed"]), comparisons)


def check_options(alpha: float, effect: float, modes) -> None:
    """Raises ValueError naming the bad value: the design's own checks, and the modes."""
    Design(alpha=alpha, effect=effect)
    others = [m for m in modes if m != REFERENCE]
    if REFERENCE not in modes or not others:
        raise ValueError(f"--sequential compares every mode against {REFERENCE}: --modes must hold {REFERENCE} "
                         f"and at least one other mode, got {','.join(modes)}")


def make_plan(cases, alpha: float, effect: float, seed: int) -> SequentialPlan:
    """The comparisons of these cases (per suite, every mode that shares pairs with ``none``)."""
    by_suite: dict[str, dict[str, set]] = {}
    for case in cases:
        by_suite.setdefault(case.suite, {}).setdefault(case.mode, set()).add(case.pair_key)
    comparisons = []
    for suite, modes in by_suite.items():
        reference = modes.get(REFERENCE, set())
        paired = {m: reference & keys for m, keys in modes.items() if m != REFERENCE and reference & keys}
        if not paired:
            continue
        order = stratified_order(set().union(*paired.values()), seed)
        for mode, keys in paired.items():
            comparisons.append(Comparison(suite, mode, tuple(k for k in order if k in keys)))
    return SequentialPlan(alpha, effect, seed, tuple(comparisons))


def play_order(cases, plan: SequentialPlan) -> list:
    """The cases in the order they are played: each suite's pairs in its stratified order, a
    pair's ``none`` case first; cases no comparison uses keep their place after them."""
    rank = {}
    for c in plan.comparisons:
        for position, key in enumerate(c.order):
            rank.setdefault(key, (len(rank), position))
    modes = list(dict.fromkeys(case.mode for case in cases))
    modes.sort(key=lambda m: m != REFERENCE)

    def place(case):
        if case.pair_key not in rank:
            return (1, 0, 0)
        return (0, rank[case.pair_key][0], modes.index(case.mode))

    return sorted(cases, key=place)


def decide(comparison: Comparison, design: Design, outcomes: dict[str, bool]) -> Decision:
    """The comparison's decision from the recorded outcomes (case id -> success): its pairs fed in
    order up to the first pair not yet recorded in full."""
    test = SequentialPairedTest(design)
    for key in comparison.order:
        a, b = comparison.case_ids(key)
        if a not in outcomes or b not in outcomes:
            break
        decision = test.update(outcomes[a], outcomes[b])
        if decision.stopped:
            return decision
    return test.decision


def decisions(plan: SequentialPlan, outcomes: dict[str, bool]) -> dict[Comparison, Decision]:
    return {c: decide(c, plan.design(c), outcomes) for c in plan.comparisons}


def skip_reason(case: Case, plan: SequentialPlan, decided: dict[Comparison, Decision]) -> str | None:
    """Why ``case`` need not be played, or None: its comparison is decided (a ``none`` case:
    every comparison of its suite that pairs it)."""
    users = [c for c in plan.comparisons if c.suite == case.suite and case.pair_key in c.order
             and (case.mode == REFERENCE or c.mode == case.mode)]
    if not users or not all(decided[c].stopped for c in users):
        return None
    return "; ".join(decided_text(c, decided[c]) for c in users)


def decided_text(comparison: Comparison, decision: Decision) -> str:
    """'sequential: cleaned vs none on libero_goal decided 'differs (B worse)' after 34 pairs'."""
    return f"sequential: {comparison.name} decided '{decision.label}' after {decision.pairs} pairs"


def outcomes_of(lines: list[dict]) -> dict[str, bool]:
    """case id -> success as every table counts it (an error is a failure), from the store's lines."""
    return {d["case_id"]: bool(d.get("success")) and d.get("status", "ok") == "ok" for d in lines}


def summary_lines(plan: SequentialPlan, outcomes: dict[str, bool]) -> list[str]:
    """The verdict of every comparison, for the terminal summary."""
    lines = [(f"sequential paired test (alpha {plan.alpha:g}, effect {plan.effect:g}, order seed {plan.seed}; "
              f"docs/sequential.md): each mode against {REFERENCE}")]
    for c, decision in decisions(plan, outcomes).items():
        played = sum(1 for key in c.order if all(i in outcomes for i in c.case_ids(key)))
        lines.append(f"{c.name}: {decision.text()}; {played} of {len(c.order)} pairs played")
    return lines


def write_plan(run_dir: Path, plan: SequentialPlan) -> Path:
    """Written by every process that collects (the same plan each time), read by the controller."""
    path = Path(run_dir) / PLAN
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{PLAN}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(plan.to_dict()) + "\n")
    tmp.replace(path)
    return path


def read_plan(run_dir: Path) -> SequentialPlan | None:
    path = Path(run_dir) / PLAN
    return SequentialPlan.from_dict(json.loads(path.read_text())) if path.exists() else None
