"""``baselines/sequenced/summary.json``: the delivery comparison's figures per policy, from
compact delivery runs (``baselines/sequenced/runs/<label>.json``, ``analysis.compact_runs``).

Per policy label and per sequenced arm (keyed by its detector for delivery ``sequenced``, by
``DELIVERY_DETECTOR`` for another delivery), pooled over the suites played: the pairs, the
arm's rate, the arm against ``none`` and against its mode appended (fixes, breaks, exact
McNemar p), and planner calls per episode (replans included). Beside them ``none``'s and the
appended arm's rates, and the null flips of ``none`` replayed under another seed where played.
Nothing that is not computed from the runs; a test recomputes the committed file from them.
"""

from __future__ import annotations

import json
from pathlib import Path

from bridgelang.analysis.compact_runs import read_compact, record_compact
from bridgelang.analysis.delivery import REFERENCE, sequenced_arms
from bridgelang.analysis.language import EPISODE_FIELDS, _p
from bridgelang.analysis.pairs import null_floor, outcomes, pair
from bridgelang.analysis.stats import Rate
from bridgelang.core.case import Arm
from bridgelang.core.record import EpisodeRecord

KIND = "delivery-runs"
RUNS_DIR = Path("baselines") / "sequenced" / "runs"
SUMMARY = Path("baselines") / "sequenced" / "summary.json"
FIELDS = EPISODE_FIELDS + ("plan_status", "plan_latency_s", "plan_cached", "sequenced")


def record_delivery_runs(sources: list[Path], label: str, out_dir: Path = RUNS_DIR) -> Path:
    """Write ``out_dir/<label>.json`` from the bench runs (or a compact run and the runs that
    extend it) of one policy configuration's delivery comparison."""
    return record_compact(sources, kind=KIND, label=label, fields=FIELDS, head={}, out_dir=out_dir)


def read_delivery_runs(runs_dir: Path = RUNS_DIR) -> dict[str, tuple[dict, list[EpisodeRecord]]]:
    return read_compact(runs_dir, KIND, "bridgelang delivery record")


def arm_key(arm: Arm) -> str:
    return arm.detector if arm.delivery == "sequenced" else f"{arm.delivery}_{arm.detector}"


def _vs(records, arm: str, against: str) -> dict:
    p = pair(outcomes(records, against), outcomes(records, arm))
    return {"pairs": p.n, "fixes": p.fixes, "breaks": p.breaks, "p": _p(p.p_value)}


def _rate(records, mode: str) -> dict:
    played = [r for r in records if r.mode == mode]
    rate = Rate(sum(r.succeeded for r in played), len(played))
    return {"n": rate.trials, "successes": rate.successes, "rate": round(rate.value, 4) if rate.trials else None,
            "wilson95": [round(x, 4) for x in rate.interval] if rate.trials else None}


def policy_entry(head: dict, records: list[EpisodeRecord]) -> dict:
    seed = min((r.seed for r in records if r.mode != REFERENCE), default=min(r.seed for r in records))
    arms = [r for r in records if r.seed == seed]
    entry = {"policy": head["policy"], "policy_kind": head["policy_kind"], "planner": head["planner"],
             "config_hash": head["config_hash"], "suites": sorted({r.suite for r in arms}),
             "none": _rate(arms, REFERENCE)}
    for name in sequenced_arms(arms):
        arm = Arm.parse(name)
        played = [r for r in arms if r.mode == name]
        entry.setdefault("append", {})[arm.mode] = _rate(arms, arm.mode)
        rate, vs_none = _rate(arms, name), _vs(arms, name, REFERENCE)
        entry[arm_key(arm)] = {
            "arm": name, "detector_kind": played[0].sequenced.detector_kind if played[0].sequenced else None,
            "pairs": vs_none["pairs"], "rate": rate["rate"], "wilson95": rate["wilson95"],
            "vs_none": vs_none, "vs_append": _vs(arms, name, arm.mode),
            "planner_calls_per_episode": round(sum(r.planner_calls for r in played) / len(played), 4),
            "episodes_replanned": sum(bool(r.sequenced and r.sequenced.replans) for r in played)}
    replay = [r for r in records if r.mode == REFERENCE and r.seed != seed]
    rows = null_floor(arms, replay) if replay else []
    pooled = [row for row in rows if row.suite not in entry["suites"]] or rows
    entry["null_flips"] = {"flips": pooled[0].flips, "pairs": pooled[0].paired.n} if pooled else None
    return entry


def summary(runs: dict[str, tuple[dict, list[EpisodeRecord]]]) -> dict:
    commits = sorted({s["commit"] for head, _ in runs.values() for s in head["sources"] if s.get("commit")})
    return {"policies": {label: policy_entry(head, records) for label, (head, records) in sorted(runs.items())},
            "commit": commits[-1] if len(commits) == 1 else commits,
            "config_hashes": sorted({head["config_hash"] for head, _ in runs.values()})}


def write_summary(runs_dir: Path = RUNS_DIR, out: Path = SUMMARY) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary(read_delivery_runs(runs_dir)), indent=1, sort_keys=True) + "\n")
    return out
