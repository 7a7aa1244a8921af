"""Plan executability against outcomes: do the plans a reference executor cannot ground fix less
and break more?

Each planned episode records ``plan_executable`` (``grounding.executable``): the share of its
cleaned clauses the shared grammar grounds in the first frame. Here every mode's pairs with
``none`` are split by it, fully grounded plans apart from the rest, and counted as fixes and
breaks, over all suites together.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridgelang.analysis.pairs import Paired, outcomes, pair
from bridgelang.analysis.summary import modes_of

BINS = ("all clauses ground", "some clause does not ground", "not computed or no plan")


def executability_bin(record) -> str:
    value = record.plan_executable
    if value is None:
        return BINS[2]
    return BINS[0] if value >= 1.0 else BINS[1]


@dataclass(frozen=True)
class ExecutabilityRow:
    mode: str
    bin: str
    mean: float | None  # mean plan_executable over the mode's planned episodes (all bins)
    paired: Paired
    reasons: tuple[str, ...]  # the commonest reasons a clause did not ground, in this bin


def executability_rows(records: list) -> list[ExecutabilityRow]:
    reference = outcomes(records, "none")
    rows = []
    for mode in modes_of(records):
        if mode == "none":
            continue
        mine = [r for r in records if r.mode == mode]
        values = [r.plan_executable for r in mine if r.plan_executable is not None]
        mean = sum(values) / len(values) if values else None
        for b in BINS:
            group = [r for r in mine if executability_bin(r) == b]
            if not group:
                continue
            paired = pair(reference, {r.pair_key: r.succeeded for r in group})
            rows.append(ExecutabilityRow(mode, b, mean, paired, _common_reasons(group)))
    return rows


def _common_reasons(records: list, top: int = 2) -> tuple[str, ...]:
    counts: dict[str, int] = {}
    for r in records:
        for reason in r.plan_unexecutable or []:
            key = reason.split(": ", 1)[-1][:80]
            counts[key] = counts.get(key, 0) + 1
    return tuple(k for k, _ in sorted(counts.items(), key=lambda kv: -kv[1])[:top])
