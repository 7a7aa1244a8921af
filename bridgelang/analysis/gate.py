"""The regression gate: a run's records against the recorded baseline of its configuration.

For every mode, over all suites, per suite and per task, the run is compared with the
baseline. Where every episode of the run has its (task, init state, seed) case in the baseline
the test is an exact one-sided McNemar test on the discordant pairs; otherwise a one-sided
Fisher exact test on the totals. All comparisons of a gate form one family, Holm-corrected.
A comparison regresses when its adjusted p-value is below ``alpha`` *and* the success rate
fell by at least ``min_effect``. The gate also fails on an error rate above
``max_error_rate``, and, with ``strict``, on any paired episode whose outcome flipped.

With a sequential plan (``pytest bench --gate --sequential``) each (suite, mode) comparison with
the baseline was played in the sequential test's order until decided, and its decision gates
that suite and mode: "differs (B worse)" is a regression when the rate fell by at least
``min_effect`` over the pairs it used; "no difference above delta" and "differs (B better)"
pass; an undecided one is gated by the fixed tests above, on the cases played, as without
``--sequential``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from bridgelang.analysis import baselines as bl
from bridgelang.analysis.pairs import ALL, flips, outcomes, pair
from bridgelang.analysis.retrace import Retraced, retraced
from bridgelang.analysis.sequential import DIFFERS, UNDECIDED, Decision
from bridgelang.analysis.sequential_bench import SequentialPlan, decisions
from bridgelang.analysis.settings import GateSettings
from bridgelang.analysis.stats import Rate, fisher_one_sided, holm, mcnemar_one_sided
from bridgelang.core.run import RunMeta
from bridgelang.core.store import read_run
from bridgelang.runner.config import config_differences


@dataclass
class Comparison:
    mode: str
    suite: str  # a suite or ALL
    task_id: int | None  # None for a suite or all suites
    test: str  # "mcnemar" (paired) or "fisher" (unpaired)
    base: Rate
    run: Rate
    fixes: int | None = None
    breaks: int | None = None
    p: float = 1.0
    p_adjusted: float = 1.0
    regressed: bool = False
    deferred: bool = False  # --gate --sequential: its suite and mode were decided sequentially, which gates

    @property
    def drop(self) -> float:
        return self.base.value - self.run.value

    @property
    def scope(self) -> str:
        task = "" if self.task_id is None else f" t{self.task_id:02d}"
        return f"{self.suite}{task} [{self.mode}]"

    def text(self) -> str:
        pairs = f", {self.breaks} breaks vs {self.fixes} fixes" if self.test == "mcnemar" else ""
        return (f"{self.scope}: {100 * self.base.value:.1f}% -> {100 * self.run.value:.1f}% "
                f"({0.0 - 100 * self.drop:+.1f} points, n={self.base.trials}/{self.run.trials}{pairs}; "
                f"{self.test} p={self.p:.3g}, Holm-adjusted p={self.p_adjusted:.3g})")


@dataclass
class SequentialVerdict:
    """One (suite, mode) comparison of the run with its baseline, decided sequentially."""

    suite: str
    mode: str
    pairs_total: int  # the comparison's pairs: its cases the baseline holds (the cap)
    decision: Decision
    regressed: bool = False

    @property
    def decided(self) -> bool:
        return self.decision.verdict != UNDECIDED

    @property
    def drop(self) -> float:
        """The fall in success rate over the pairs used: (breaks - fixes) / pairs."""
        d = self.decision
        return (d.breaks - d.fixes) / d.pairs if d.pairs else 0.0

    @property
    def scope(self) -> str:
        return f"{self.suite} [{self.mode}]"

    def text(self) -> str:
        d = self.decision
        return (f"{self.mode} vs the baseline on {self.suite}: {d.label} after {d.pairs} of {self.pairs_total} pairs "
                f"({d.breaks} breaks vs {d.fixes} fixes, {0.0 - 100 * self.drop:+.1f} points over them)")

    def as_record(self) -> dict:
        return {"suite": self.suite, "mode": self.mode, "pairs": self.decision.pairs, "pairs_total": self.pairs_total,
                "decision": self.decision.label, "fixes": self.decision.fixes, "breaks": self.decision.breaks,
                "stopped": self.decision.stopped, "drop": self.drop, "regressed": self.regressed}


@dataclass
class SequentialGate:
    """The sequential procedure of a gate: the family's alpha split over its comparisons."""

    alpha: float
    alpha_each: float
    effect: float
    seed: int
    verdicts: list[SequentialVerdict] = field(default_factory=list)

    @property
    def pairs_used(self) -> int:
        return sum(v.decision.pairs for v in self.verdicts)

    @property
    def pairs_total(self) -> int:
        return sum(v.pairs_total for v in self.verdicts)

    @property
    def regressions(self) -> list[SequentialVerdict]:
        return [v for v in self.verdicts if v.regressed]

    def decided(self, suite: str, mode: str) -> bool:
        return any(v.decided for v in self.verdicts if (v.suite, v.mode) == (suite, mode))

    def header(self, min_effect: float) -> str:
        return (f"gate: sequential paired test against the recorded baseline, {len(self.verdicts)} comparisons "
                f"(suite x mode), alpha {self.alpha:g} split over them ({self.alpha_each:.3g} each), effect "
                f"{self.effect:g}, minimum effect {100 * min_effect:.0f} points, order seed {self.seed} "
                f"(docs/sequential.md): {self.pairs_used} of {self.pairs_total} pairs used")

    def as_record(self) -> dict:
        return {"procedure": "sequential", "alpha": self.alpha, "alpha_each": self.alpha_each, "effect": self.effect,
                "seed": self.seed, "pairs_used": self.pairs_used, "pairs_total": self.pairs_total,
                "comparisons": [v.as_record() for v in self.verdicts]}


def sequential_gate(plan: SequentialPlan, run: list, settings: GateSettings) -> SequentialGate:
    """The plan's gate comparisons decided from the run's records (the baseline's outcomes are
    the plan's): "differs (B worse)" regresses when the drop over the pairs used is at least the
    gate's minimum effect, the fixed gate's rule for a significant fall."""
    decided = decisions(plan, {r.case_id: r.succeeded for r in run})
    verdicts = []
    for c in plan.gate_comparisons:
        v = SequentialVerdict(c.suite, c.mode, len(c.order), decided[c])
        v.regressed = (v.decision.verdict == DIFFERS and v.decision.direction == "B worse"
                       and v.drop >= settings.min_effect - 1e-12)
        verdicts.append(v)
    return SequentialGate(plan.alpha, plan.gate_alpha, plan.effect, plan.seed, verdicts)


def defer_to_sequential(comparisons: list[Comparison], sequential: SequentialGate) -> None:
    """A fixed comparison gates only where the sequential test left its suite and mode undecided;
    one over all suites only where none of its mode's suites was decided. Holm's family stays
    the whole gate's, as without --sequential."""
    for c in comparisons:
        if c.suite == ALL:
            decided = any(sequential.decided(v.suite, c.mode) for v in sequential.verdicts)
        else:
            decided = sequential.decided(c.suite, c.mode)
        c.deferred = decided
        c.regressed = c.regressed and not decided


@dataclass
class GateResult:
    settings: GateSettings
    comparisons: list[Comparison] = field(default_factory=list)
    error_failures: list[str] = field(default_factory=list)
    flipped: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # baselines written by this gate
    regenerated: list[str] = field(default_factory=list)
    retraced: list[Retraced] = field(default_factory=list)  # same outcome, another trajectory, by CPU classes
    notes: list[str] = field(default_factory=list)  # e.g. the run's policy options differ from the baseline's
    sequential: SequentialGate | None = None  # --gate --sequential: the decisions that gate

    @property
    def regressions(self) -> list[Comparison]:
        return [c for c in self.comparisons if c.regressed]

    @property
    def sequential_regressions(self) -> list[SequentialVerdict]:
        return self.sequential.regressions if self.sequential else []

    @property
    def failed(self) -> bool:
        return bool(self.regressions or self.sequential_regressions or self.error_failures or self.missing
                    or self.regenerated or (self.settings.strict and self.flipped))

    def lines(self) -> list[str]:
        s = self.settings
        out = self._sequential_lines()
        deferred = " (they gate only where the sequential test is undecided)" if self.sequential else ""
        out += [f"gate: {len(self.comparisons)} comparisons against the recorded baseline, Holm-corrected as one family"
                f"{deferred}; alpha {s.alpha}, minimum effect {100 * s.min_effect:.0f} points, max error rate "
                f"{100 * s.max_error_rate:.0f}%" + (", strict" if s.strict else "")]
        out += [f"note: {m}" for m in self.notes]
        out += [f"  {c.text()}" + (" [decided sequentially]" if c.deferred else "")
                for c in self.comparisons if c.task_id is None and not c.regressed]
        out += [f"BASELINE REGENERATED (the run fails; review the diff, commit, rerun): {m}" for m in self.regenerated]
        out += [f"MISSING BASELINE: {m}" for m in self.missing]
        for c in self.regressions:
            out.append(f"REGRESSION {c.text()}")
            if c.task_id is None:
                out += self._task_detail(c)
        out += [f"ERROR RATE {m}" for m in self.error_failures]
        if self.flipped:
            label = "FLIPPED" if s.strict else "flipped (not gated without --strict)"
            out += [f"{label}: {len(self.flipped)} paired episodes: " + ", ".join(self.flipped[:12])
                    + (" ..." if len(self.flipped) > 12 else "")]
        # another CPU class is expected to retrace otherwise (a note); the same class is a real change
        out += [(g.text() + " (not gated)") if g.same_cpu_class else f"note: {g.text()}" for g in self.retraced]
        out.append("gate: FAILED" if self.failed else "gate: passed")
        return out

    def _sequential_lines(self) -> list[str]:
        if self.sequential is None:
            return []
        out = [self.sequential.header(self.settings.min_effect)]
        for v in self.sequential.verdicts:
            if v.regressed:
                out.append(f"REGRESSION {v.text()}")
            elif not v.decided:
                out.append(f"  {v.text()}: the fixed tests below gate it")
            elif v.decision.direction == "B worse":
                out.append(f"  {v.text()}: below the minimum effect, not a regression")
            else:
                out.append(f"  {v.text()}")
        return out

    def _task_detail(self, suite: Comparison, most: int = 6) -> list[str]:
        """Where a suite's loss came from: its tasks that lost the most (each may be below significance alone)."""
        tasks = [c for c in self.comparisons if c.task_id is not None and c.mode == suite.mode
                 and (suite.suite == ALL or c.suite == suite.suite) and c.drop > 0]
        tasks.sort(key=lambda c: (-c.drop, c.suite, c.task_id))
        return [f"    from {c.suite} t{c.task_id:02d}: {100 * c.base.value:.0f}% -> {100 * c.run.value:.0f}% "
                f"(n={c.run.trials}, Holm-adjusted p={c.p_adjusted:.3g})" for c in tasks[:most]]

    def as_record(self) -> dict:
        return {"settings": asdict(self.settings), "failed": self.failed, "missing": self.missing,
                "regenerated": self.regenerated, "retraced": sorted(c for g in self.retraced for c in g.case_ids),
                "retraced_by_cpu_class": [g.as_record() for g in self.retraced], "notes": self.notes,
                "error_failures": self.error_failures, "flipped": self.flipped,
                "comparisons": [{**asdict(c), "base": asdict(c.base), "run": asdict(c.run), "scope": c.scope}
                                for c in self.comparisons],
                "sequential": self.sequential.as_record() if self.sequential else None}


def compare(base: list, run: list, settings: GateSettings) -> list[Comparison]:
    """Every (mode, scope) comparison of ``run`` against ``base``, Holm-corrected together."""
    comparisons = []
    for mode in sorted({r.mode for r in run} & {r.mode for r in base}):
        b_mode = [r for r in base if r.mode == mode]
        r_mode = [r for r in run if r.mode == mode]
        suites = sorted({r.suite for r in r_mode})
        scopes = [(ALL, None)] if len(suites) > 1 else []
        scopes += [(s, None) for s in suites]
        scopes += sorted({(r.suite, r.task_id) for r in r_mode})
        for suite, task in scopes:
            comparisons.append(_compare_scope(mode, suite, task, _in(b_mode, suite, task), _in(r_mode, suite, task)))
    comparisons = [c for c in comparisons if c.base.trials]
    for c, p_adj in zip(comparisons, holm([c.p for c in comparisons], settings.alpha)):
        c.p_adjusted = p_adj
        c.regressed = p_adj < settings.alpha and c.drop >= settings.min_effect - 1e-12  # 1e-12: 0.7 - 0.65 < 0.05 in floats
    return comparisons


def _in(records: list, suite: str, task: int | None) -> list:
    return [r for r in records if (suite == ALL or r.suite == suite) and (task is None or r.task_id == task)]


def _compare_scope(mode, suite, task, base: list, run: list) -> Comparison:
    b, r = outcomes(base, mode), outcomes(run, mode)
    if r and set(r) <= set(b):  # every run episode has its case in the baseline: paired
        p = pair(b, r)
        return Comparison(mode, suite, task, "mcnemar", p.reference_rate, p.other_rate, p.fixes, p.breaks,
                          p=mcnemar_one_sided(p.fixes, p.breaks))
    b_rate, r_rate = Rate(sum(b.values()), len(b)), Rate(sum(r.values()), len(r))
    return Comparison(mode, suite, task, "fisher", b_rate, r_rate, p=fisher_one_sided(b_rate, r_rate))


def error_failures(run: list, settings: GateSettings) -> list[str]:
    out = []
    for suite in sorted({r.suite for r in run}):
        rs = [r for r in run if r.suite == suite]
        errors = sum(r.is_error for r in rs)  # a refusal is a failure, not an error
        if errors / len(rs) > settings.max_error_rate:
            out.append(f"{suite}: {errors}/{len(rs)} episodes ended in an error ({100 * errors / len(rs):.1f}% > "
                       f"{100 * settings.max_error_rate:.0f}%)")
    return out


def flipped_episodes(base: list, run: list) -> list[str]:
    out = []
    for mode in sorted({r.mode for r in run}):
        for (suite, task, init, seed), was, now in flips(outcomes(base, mode), outcomes(run, mode)):
            out.append(f"{suite} t{task:02d} i{init:02d} s{seed} [{mode}] {'success' if was else 'failure'}->"
                       f"{'success' if now else 'failure'}")
    return out


def gate_run(run_dir: Path, baselines_dir: Path = bl.DEFAULT_DIR, settings: GateSettings = GateSettings(),
             force_regen: bool = False, against: str | None = None, write_missing: bool = True,
             sequential: SequentialPlan | None = None) -> GateResult:
    """Gate a recorded run (``reports/<run-id>``) against the recorded baselines of its configuration
    (its config hash), or of the configuration ``against`` names.

    A configuration without a baseline gets one written from this run, and the gate fails, so
    that a baseline is never created silently. ``force_regen`` overwrites the baselines instead,
    reports what changed, and fails too: a regeneration is never a green run by accident.
    ``write_missing=False`` (the bench's verdict without --gate) only notes a missing baseline.
    ``sequential`` (the plan of a ``--sequential`` run): its gate comparisons' decisions gate, and
    a missing baseline fails without being written, since the run skipped cases a baseline needs.
    """
    meta, run = read_run(run_dir)
    result = GateResult(settings, error_failures=error_failures(run, settings))
    base_all = []
    for key in bl.keys_of_run(run, meta):
        own = bl.baseline_path(baselines_dir, key)
        if force_regen:
            older = bl.predecessors(baselines_dir, key, meta.require_config()[1].policy_options)
            result.regenerated.append(bl.regenerate(own, key, run, meta, older[-1] if older else None))
            continue
        path = bl.find_baseline(baselines_dir, key, against)
        if path is None:
            if against:
                raise bl.BaselineError(f"no baseline of configuration {against} for {key.suite} with modes "
                                       f"{'+'.join(key.modes)} in {Path(baselines_dir) / 'recorded'}")
            if not write_missing:
                result.notes.append(f"{key.suite}: no baseline of this configuration ({key.filename()}); not gated")
                continue
            if sequential is not None:
                result.missing.append(f"no baseline for {key.filename()}; not written from a --sequential run (its "
                                      "skipped cases would be missing from it): record one without --sequential")
                continue
            bl.regenerate(own, key, run, meta)
            result.missing.append(f"no baseline for {key.filename()}; wrote {own} from run {meta.run_id} "
                                  "(review and commit it, then rerun)")
            continue
        doc = bl.read_baseline(path)
        if path.name != own.name:
            result.notes.append(f"{key.suite}: compared with {path.name}" + _config_note(doc, meta, key))
        base_all += bl.baseline_records(doc)
    if base_all:
        run_in_base = [r for r in run if r.suite in {b.suite for b in base_all}]
        result.comparisons = compare(base_all, run_in_base, settings)
        result.flipped = flipped_episodes(base_all, run_in_base)
        result.retraced = retraced(base_all, run_in_base)
        if sequential is not None and sequential.gate_comparisons:
            result.sequential = sequential_gate(sequential, run_in_base, settings)
            defer_to_sequential(result.comparisons, result.sequential)
    return result


def _config_note(doc: dict, meta: RunMeta, key) -> str:
    changed = config_differences(doc["config"].get("run") or {}, meta.run_config or {})
    if doc["config"].get("config_hash") == key.config_hash:
        return f" (the same configuration; modes {'+'.join(doc['config']['modes'])})"
    return f" (another configuration, {doc['config'].get('config_hash')}: " + ("; ".join(changed) or "differences not recorded") + ")"


def save_gate(result: GateResult, run_dir: Path) -> Path:
    """``reports/<run-id>/gate.json``: the verdict, its lines and every comparison (the report shows it)."""
    path = Path(run_dir) / "gate.json"
    path.write_text(json.dumps({**result.as_record(), "lines": result.lines()}, indent=1, default=str) + "\n")
    return path
