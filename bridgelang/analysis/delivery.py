"""The delivery comparison: a plan appended once against the same plan delivered one subgoal at a
time (``runner.sequencing``), paired on identical cases.

Per suite (and pooled), each delivery of a plan mode is set against ``none`` and each sequenced
arm against its mode appended (``cleaned`` vs ``cleaned-sequenced_oracle``): fixes, breaks, the
exact McNemar p-value, and the noise floor (``none`` against ``none`` under another seed) they
are read against. Beside them, what the delivery costs: planner calls per episode (replans
included), their latency (the planner's own figure; a plan cache hit reports the stored one),
the episodes that replanned, and the instruction changes per episode.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from bridgelang.analysis.pairs import ALL, NullRow, Paired, outcomes, pair
from bridgelang.core.case import Arm, mode_order, suite_order

REFERENCE = "none"
HEADERS = ["suite", "arm", "against", "pairs", "against: rate", "arm: rate", "fixes", "breaks", "exact McNemar p",
           "null flips (none vs none)", "planner calls / episode", "latency / call (mean, median s)",
           "episodes replanned", "instruction changes / episode"]


@dataclass(frozen=True)
class DeliveryRow:
    suite: str
    arm: str
    against: str
    paired: Paired
    calls_per_episode: float
    latency: tuple[float, float] | None  # (mean, median) seconds per planner call; None without latencies
    replanned: int
    changes_per_episode: float | None  # None for an appended arm: its instruction never changes


def sequenced_arms(records) -> list[str]:
    return [m for m in mode_order({r.mode for r in records}) if Arm.parse(m).sequenced]


def delivery_rows(records) -> list[DeliveryRow]:
    """Every delivery of the plan modes that have a sequenced arm, per suite and pooled; empty
    without a sequenced arm."""
    sequenced = sequenced_arms(records)
    if not sequenced:
        return []
    appended = list(dict.fromkeys(Arm.parse(m).mode for m in sequenced))
    suites = suite_order({r.suite for r in records})
    rows = []
    for suite in suites + ([ALL] if len(suites) > 1 else []):
        mine = [r for r in records if suite == ALL or r.suite == suite]
        for mode in appended:
            arms = [mode] + [m for m in sequenced if Arm.parse(m).mode == mode]
            for arm in arms:
                for against in ([REFERENCE] + ([mode] if arm != mode else [])):
                    row = _row(suite, mine, arm, against)
                    if row is not None:
                        rows.append(row)
    return rows


def _row(suite: str, records, arm: str, against: str) -> DeliveryRow | None:
    paired = pair(outcomes(records, against), outcomes(records, arm))
    played = [r for r in records if r.mode == arm]
    if not paired.n or not played:
        return None
    latencies = [x for r in played for x in _latencies(r)]
    logs = [r.sequenced for r in played if r.sequenced is not None]
    return DeliveryRow(suite, arm, against, paired,
                       calls_per_episode=sum(r.planner_calls for r in played) / len(played),
                       latency=(statistics.fmean(latencies), statistics.median(latencies)) if latencies else None,
                       replanned=sum(log.replans > 0 for log in logs),
                       changes_per_episode=(sum(len(log.instructions) - 1 for log in logs) / len(logs)) if logs else None)


def _latencies(record) -> list[float]:
    if record.sequenced is not None:
        return [p["latency_s"] for p in record.sequenced.plans if p.get("latency_s") is not None]
    return [record.plan_latency_s] if record.plan_latency_s is not None else []


def table_rows(rows: list[DeliveryRow], null: dict[str, NullRow] | None = None) -> list[list]:
    null = null or {}
    out = []
    for row in rows:
        p, floor = row.paired, null.get(row.suite)
        latency = "-" if row.latency is None else f"{row.latency[0]:.3f}, {row.latency[1]:.3f}"
        changes = "-" if row.changes_per_episode is None else f"{row.changes_per_episode:.2f}"
        out.append([row.suite, row.arm, row.against, p.n, str(p.reference_rate), str(p.other_rate), p.fixes, p.breaks,
                    f"{p.p_value:.3g}", floor.text() if floor else "not measured", f"{row.calls_per_episode:.2f}",
                    latency, row.replanned, changes])
    return out


NOTE = ("Each arm against `none`, and each sequenced arm (MODE-DELIVERY_DETECTOR: sequenced, the current subgoal "
        "alone; sequenced_task, after the task sentence; oracle, the subgoal's predicate on the privileged scene; "
        "stall, the hand's stall) against its mode appended, on identical (task, init state, seed) cases. Fixes: "
        "failed under `against`, succeeded under the arm; breaks the reverse; McNemar exact, two-sided. Null flips: "
        "`none` against `none` under another seed on the same cases, the floor a flip count is read against "
        "(not measured: play `--modes none --seeds 8` too and report both runs together). Planner calls include "
        "replans; latency is the planner's own per call (a plan cache hit reports the stored figure).")
