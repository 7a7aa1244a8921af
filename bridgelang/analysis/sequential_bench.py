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

With ``--gate`` the plan also holds the gate's comparisons: every (suite, mode) of the run against
the recorded baseline of its configuration, arm A the baseline's record of the same case (carried
in the plan, so every process decides from the same outcomes), arm B the new episode; a case the
baseline lacks is not a pair. They are played in the same stratified order and their alpha is
split over them (Bonferroni), so the gate's family-wise rate of a false "differs" stays at most
alpha as the fixed gate's Holm family does. A case is skipped only once every comparison that
needs it is decided: a ``mode`` case needs its mode's comparison against ``none`` and its mode's
against the baseline; a ``none`` case every comparison of its suite against ``none`` and its own
against the baseline.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from bridgelang.analysis.sequential import Decision, Design, SequentialPairedTest, stratified_order
from bridgelang.core.case import Case
from bridgelang.core.record import counts_as_success

REFERENCE = "none"
BASELINE = "the baseline"  # arm A of the gate's comparisons: the recorded baseline of the configuration
PLAN = "sequential.json"  # in the run directory: the comparisons and their order, for the summary


@dataclass(frozen=True)
class Comparison:
    suite: str
    mode: str  # arm B
    order: tuple[tuple, ...]  # the pair keys (suite, task, init state, seed) in the order they are played
    against: str = REFERENCE  # arm A: the run's ``none`` cases, or BASELINE (the gate's comparisons)

    @property
    def name(self) -> str:
        return f"{self.mode} vs {self.against} on {self.suite}"

    @property
    def gates(self) -> bool:
        return self.against == BASELINE

    def case_ids(self, key: tuple) -> tuple[str, str]:
        """The ids of a pair's two arms' outcomes: (none's case or the baseline's, mode's case)."""
        mode_case = Case(*key, self.mode).id
        return (baseline_id(mode_case) if self.gates else Case(*key, REFERENCE).id), mode_case

    def needs(self, case: Case) -> bool:
        """Whether ``case`` is one of this comparison's arms (a ``none`` case is arm A of every
        comparison against ``none`` of its suite)."""
        if case.suite != self.suite or case.pair_key not in self.order:
            return False
        return case.mode == self.mode or (not self.gates and case.mode == REFERENCE)


def baseline_id(case_id: str) -> str:
    """The key of the baseline's outcome of a case, beside the run's own case ids."""
    return f"baseline:{case_id}"


@dataclass(frozen=True)
class SequentialPlan:
    alpha: float
    effect: float
    seed: int
    comparisons: tuple[Comparison, ...]
    baseline: dict = field(default_factory=dict)  # case id -> success: arm A of the gate's comparisons

    @property
    def gate_comparisons(self) -> tuple[Comparison, ...]:
        return tuple(c for c in self.comparisons if c.gates)

    @property
    def gate_alpha(self) -> float:
        """Each gate comparison's alpha: the plan's split over them (Bonferroni)."""
        return self.alpha / max(1, len(self.gate_comparisons))

    def design(self, comparison: Comparison) -> Design:
        alpha = self.gate_alpha if comparison.gates else self.alpha
        return Design(alpha=alpha, effect=self.effect, max_pairs=len(comparison.order))

    def to_dict(self) -> dict:
        return {"alpha": self.alpha, "effect": self.effect, "seed": self.seed,
                "comparisons": [{"suite": c.suite, "mode": c.mode, "against": c.against,
                                 "order": [list(k) for k in c.order]} for c in self.comparisons],
                "baseline": self.baseline}

    @classmethod
    def from_dict(cls, data: dict) -> SequentialPlan:
        comparisons = tuple(Comparison(c["suite"], c["mode"], tuple(tuple(k) for k in c["order"]),
                                       c.get("against", REFERENCE)) for c in data["comparisons"])
        return cls(float(data["alpha"]), float(data["effect"]), int(data["seed"]), comparisons,
                   dict(data.get("baseline") or {}))


def check_options(alpha: float, effect: float, modes, gated: bool = False) -> None:
    """Raises ValueError naming the bad value: the design's own checks, and the modes (with
    ``gated`` every mode has a comparison, against the baseline, so any modes will do)."""
    Design(alpha=alpha, effect=effect)
    others = [m for m in modes if m != REFERENCE]
    if not gated and (REFERENCE not in modes or not others):
        raise ValueError(f"--sequential compares every mode against {REFERENCE}: --modes must hold {REFERENCE} "
                         f"and at least one other mode, got {','.join(modes)} (or add --gate: each mode against its "
                         "recorded baseline)")


def make_plan(cases, alpha: float, effect: float, seed: int, baseline: dict | None = None) -> SequentialPlan:
    """The comparisons of these cases: per suite, every mode that shares pairs with ``none``, and
    with ``baseline`` (case id -> success, the gate's) every mode against the baseline on the
    cases it holds. A suite's comparisons share one stratified order, so each is a subsequence of
    the order its cases are played in."""
    baseline = baseline or {}
    by_suite: dict[str, dict[str, set]] = {}
    for case in cases:
        by_suite.setdefault(case.suite, {}).setdefault(case.mode, set()).add(case.pair_key)
    comparisons, used = [], {}
    for suite, modes in by_suite.items():
        reference = modes.get(REFERENCE, set())
        pairs = [(m, REFERENCE, reference & keys) for m, keys in modes.items() if m != REFERENCE and reference & keys]
        for mode, keys in modes.items():
            held = {k for k in keys if Case(*k, mode).id in baseline}
            pairs += [(mode, BASELINE, held)] if held else []
        if not pairs:
            continue
        order = stratified_order(set().union(*(keys for _, _, keys in pairs)), seed)
        for mode, against, keys in pairs:
            comparisons.append(Comparison(suite, mode, tuple(k for k in order if k in keys), against))
            if against == BASELINE:
                used.update({Case(*k, mode).id: bool(baseline[Case(*k, mode).id]) for k in keys})
    return SequentialPlan(alpha, effect, seed, tuple(comparisons), dict(sorted(used.items())))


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
    """Every comparison's decision from the run's outcomes (case id -> success) and the plan's
    baseline."""
    both = with_baseline(plan, outcomes)
    return {c: decide(c, plan.design(c), both) for c in plan.comparisons}


def with_baseline(plan: SequentialPlan, outcomes: dict[str, bool]) -> dict[str, bool]:
    return {**outcomes, **{baseline_id(i): ok for i, ok in plan.baseline.items()}}


def skip_reason(case: Case, plan: SequentialPlan, decided: dict[Comparison, Decision]) -> str | None:
    """Why ``case`` need not be played, or None: every comparison that needs it is decided."""
    users = [c for c in plan.comparisons if c.needs(case)]
    if not users or not all(decided[c].stopped for c in users):
        return None
    return "; ".join(decided_text(c, decided[c]) for c in users)


def decided_text(comparison: Comparison, decision: Decision) -> str:
    """'sequential: cleaned vs none on libero_goal decided 'differs (B worse)' after 34 pairs'."""
    return f"sequential: {comparison.name} decided '{decision.label}' after {decision.pairs} pairs"


def outcomes_of(lines: list[dict]) -> dict[str, bool]:
    """case id -> success as every table counts it (an error is a failure), from the store's lines."""
    return {d["case_id"]: counts_as_success(d.get("success"), d.get("status", "ok")) for d in lines}


def summary_lines(plan: SequentialPlan, outcomes: dict[str, bool]) -> list[str]:
    """The verdict of every comparison, for the terminal summary."""
    against = f"each mode against {REFERENCE}"
    if plan.gate_comparisons:
        against += (f" and against {BASELINE} (the gate's: alpha {plan.alpha:g} split over "
                    f"{len(plan.gate_comparisons)}, {plan.gate_alpha:.3g} each)")
    lines = [(f"sequential paired test (alpha {plan.alpha:g}, effect {plan.effect:g}, order seed {plan.seed}; "
              f"docs/sequential.md): {against}")]
    both = with_baseline(plan, outcomes)
    for c, decision in decisions(plan, outcomes).items():
        played = sum(1 for key in c.order if all(i in both for i in c.case_ids(key)))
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
