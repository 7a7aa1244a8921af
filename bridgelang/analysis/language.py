"""The language instrument: what a policy does with the text, arm by arm, and why.

Read from *language runs*: one file per policy (``baselines/language/runs/<label>.json``) that
keeps every episode of its runs in compact form (the case, the outcome, the trajectory hash and
the probe's shortcut), written by ``bridgelang language record RUN... --label LABEL``. From them:

- **arms**: every mode against ``none`` on identical cases (the four main suites pooled, and per
  suite): the pairs, both rates, fixes, breaks and the exact two-sided McNemar p;
- **contrasts**: the paired comparisons that say why a mode moved the rate. Content: ``cleaned``
  against ``other_plan`` (the same template, another task's plan); order: ``cleaned`` against
  ``shuffled``; the task sentence: ``cleaned`` against ``subgoals_only``; length and wording:
  ``random`` and ``common_action`` against ``none``; the scene alone: ``blank`` against ``none``;
- **following and shortcut**: on the probe suites (``envs.suites``: a scene made for another
  task), the share of episodes that reached the instructed goal and the share that reached the
  scene's own task's goal, each with its interval;
- **null flips**: ``none`` against ``none`` replayed under another seed on the same cases: what a
  seed change alone flips.

``summary`` is ``baselines/language/summary.json``: the same figures, machine-readable, and
nothing that is not computed from the runs (a test recomputes it from the committed runs).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from bridgelang.analysis.compact_runs import CompactRunError, read_compact, record_compact
from bridgelang.analysis.pairs import Paired, null_floor, outcomes, pair
from bridgelang.analysis.stats import Rate
from bridgelang.core.case import MAIN_SUITES, mode_order
from bridgelang.core.record import EpisodeRecord

KIND = "language-runs"
RUNS_DIR = Path("baselines") / "language" / "runs"
SUMMARY = Path("baselines") / "language" / "summary.json"
EPISODE_FIELDS = ("suite", "task_id", "init_state", "seed", "mode", "success", "status", "steps", "trajectory_hash",
                  "shortcut_task", "shortcut_step")
# (name, arm a, arm b, what the pair isolates): a against b on identical cases
CONTRASTS = (
    ("content", "cleaned", "other_plan", "the plan's content: the same template with another task's plan"),
    ("order", "cleaned", "shuffled", "the plan's order and logic: the same clauses, shuffled"),
    ("task sentence", "cleaned", "subgoals_only", "the task sentence beside the plan"),
    ("length", "random", "none", "appended length: random letters"),
    ("wording", "common_action", "none", "appended command-like words"),
    ("scene alone", "blank", "none", "the instruction itself: no text at all"),
)


class LanguageError(ValueError):
    pass


# -- the language runs: compact, committed -------------------------------------------------------
def record_runs(run_dirs: list[Path], label: str, positive_control: bool, out_dir: Path = RUNS_DIR) -> Path:
    """Write ``out_dir/<label>.json`` from bench runs of one policy configuration (its main
    suites' arms, its ``none`` under another seed, its probe suites), or from a language run
    written before and the runs that extend it (``analysis.compact_runs``)."""
    try:
        return record_compact(run_dirs, kind=KIND, label=label, fields=EPISODE_FIELDS,
                              head={"positive_control": positive_control}, out_dir=out_dir)
    except CompactRunError as e:
        raise LanguageError(str(e)) from None


def read_language_runs(runs_dir: Path = RUNS_DIR) -> dict[str, tuple[dict, list[EpisodeRecord]]]:
    """label -> (the file's head, its episodes as records)."""
    try:
        return read_compact(runs_dir, KIND, "bridgelang language record")
    except CompactRunError as e:
        raise LanguageError(str(e)) from None


# -- the figures ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class PairRow:
    name: str  # an arm ("cleaned"), or a contrast ("content")
    a: str  # the arm measured
    b: str  # what it is paired with ("none" for an arm)
    scope: str  # "pooled" or a suite
    paired: Paired  # b as reference, a as other: fixes = a succeeded where b failed

    def record(self) -> dict:
        p = self.paired
        return {"pairs": p.n, "rate": round(p.other_rate.value, 4) if p.n else None,
                "reference_rate": round(p.reference_rate.value, 4) if p.n else None,
                "fixes": p.fixes, "breaks": p.breaks, "p": _p(p.p_value)}


def _p(value: float) -> float:
    return float(f"{value:.4g}")


def main_arms(records: list[EpisodeRecord], seed: int | None = None) -> list[EpisodeRecord]:
    """The arms' episodes: the main suites, under the arms' seed (the lowest any non-``none`` mode was played under)."""
    main = [r for r in records if r.suite in MAIN_SUITES]
    seeds = sorted({r.seed for r in main if r.mode != "none"}) or sorted({r.seed for r in main})
    return [r for r in main if r.seed == (seed if seed is not None else seeds[0])] if seeds else []


def arm_rows(records: list[EpisodeRecord]) -> list[PairRow]:
    """Every mode against ``none``: pooled over the main suites, then per suite."""
    arms = main_arms(records)
    modes = [m for m in mode_order({r.mode for r in arms}) if m != "none"]
    return [row for m in modes for row in _pair_rows(m, m, "none", arms)]


def contrast_rows(records: list[EpisodeRecord]) -> list[PairRow]:
    arms = main_arms(records)
    present = {r.mode for r in arms}
    return [row for name, a, b, _ in CONTRASTS if {a, b} <= present for row in _pair_rows(name, a, b, arms)]


def _pair_rows(name: str, a: str, b: str, records: list) -> list[PairRow]:
    ref, other = outcomes(records, b), outcomes(records, a)
    rows = [PairRow(name, a, b, "pooled", pair(ref, other))]
    for suite in MAIN_SUITES:
        only = {k: v for k, v in ref.items() if k[0] == suite}
        if only:
            rows.append(PairRow(name, a, b, suite, pair(only, {k: v for k, v in other.items() if k[0] == suite})))
    return [r for r in rows if r.paired.n]


# what a positive control must show (issue-level claims, checked on the pooled pairs): the plan
# helps (cleaned against none), and through its content (cleaned against another task's plan)
POSITIVE_CONTROL_CHECKS = (
    ("benefit", "cleaned", "none", "cleaned against none: more fixes than breaks, exact McNemar p < 0.05"),
    ("content", "cleaned", "other_plan", "cleaned against another task's plan: more successes, exact McNemar p < 0.05"),
)
CHECK_ALPHA = 0.05


def positive_control_checks(records: list[EpisodeRecord]) -> dict:
    """name -> {"holds": True/False/None (not measured), and the pooled pair's figures}."""
    arms = main_arms(records)
    present = {r.mode for r in arms}
    out = {}
    for name, a, b, claim in POSITIVE_CONTROL_CHECKS:
        if not {a, b} <= present:
            out[name] = {"a": a, "b": b, "claim": claim, "holds": None}
            continue
        row = PairRow(name, a, b, "pooled", pair(outcomes(arms, b), outcomes(arms, a)))  # the pooled pair only
        holds = row.paired.fixes > row.paired.breaks and row.paired.p_value < CHECK_ALPHA
        out[name] = {"a": a, "b": b, "claim": claim, "holds": holds, **row.record()}
    return out


@dataclass(frozen=True)
class Probe:
    following: Rate  # reached the instructed task's goal
    shortcut: Rate  # reached the scene's own task's goal instead of (or besides) it
    suites: tuple[str, ...]


def probe(records: list[EpisodeRecord]) -> Probe | None:
    played = [r for r in records if r.shortcut_task is not None]
    if not played:
        return None
    return Probe(Rate(sum(r.succeeded for r in played), len(played)), Rate(sum(bool(r.shortcut) for r in played), len(played)),
                 tuple(sorted({r.suite for r in played})))


def null_replay(records: list[EpisodeRecord]) -> list[EpisodeRecord]:
    """``none`` on the main suites under every seed but the arms': the noise floor's replay."""
    arms = main_arms(records)
    seed = arms[0].seed if arms else None
    return [r for r in records if r.suite in MAIN_SUITES and r.mode == "none" and r.seed != seed]


def null_flips(records: list[EpisodeRecord]):
    """The pooled noise-floor row (``none`` under the arms' seed against another seed), or None."""
    arms, replay = main_arms(records), null_replay(records)
    rows = null_floor(arms, replay) if arms and replay else []
    pooled = [row for row in rows if row.suite not in MAIN_SUITES] or rows
    return pooled[0] if pooled else None


def summary(runs: dict[str, tuple[dict, list[EpisodeRecord]]]) -> dict:
    """``baselines/language/summary.json``: every figure of the language table, per policy label."""
    policies, nulls, commits, hashes = {}, {}, set(), set()
    for label, (head, records) in sorted(runs.items()):
        commits |= {s["commit"] for s in head["sources"] if s.get("commit")}
        hashes.add(head["config_hash"])
        arms = main_arms(records)
        none = [r for r in arms if r.mode == "none"]
        entry = {"policy": head["policy"], "policy_kind": head["policy_kind"], "planner": head["planner"],
                 "config_hash": head["config_hash"], "positive_control": head["positive_control"],
                 "none": {"n": len(none), "rate": round(Rate(sum(r.succeeded for r in none), len(none)).value, 4)
                          if none else None},
                 "arms": {row.a: row.record() for row in arm_rows(records) if row.scope == "pooled"},
                 "arms_by_suite": {f"{row.a}/{row.scope}": row.record() for row in arm_rows(records) if row.scope != "pooled"},
                 "contrasts": {row.name: {"a": row.a, "b": row.b, **row.record()} for row in contrast_rows(records)
                               if row.scope == "pooled"}}
        if head["positive_control"]:
            entry["positive_control_checks"] = positive_control_checks(records)
        found = probe(records)
        if found is not None:
            entry["following"] = _rate(found.following)
            entry["shortcut"] = _rate(found.shortcut)
            entry["probe_suites"] = list(found.suites)
        floor = null_flips(records)
        if floor is not None:
            nulls[label] = {"flips": floor.flips, "pairs": floor.paired.n,
                            "seeds": [list(floor.reference_seeds), list(floor.other_seeds)]}
        policies[label] = entry
    return {"policies": policies, "null_flips": nulls, "commit": ", ".join(sorted(commits)),
            "config_hashes": sorted(hashes)}


def _rate(rate: Rate) -> dict:
    lo, hi = rate.interval
    return {"rate": round(rate.value, 4), "n": rate.trials, "successes": rate.successes,
            "wilson95": [round(lo, 4), round(hi, 4)]}


def write_summary(runs_dir: Path = RUNS_DIR, out: Path = SUMMARY) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary(read_language_runs(runs_dir)), indent=1, sort_keys=True) + "\n")
    return out
