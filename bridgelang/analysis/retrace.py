"""Paired episodes that kept their outcome on another trajectory, told apart by CPU class.

A trajectory hash is bit-for-bit only on one CPU instruction-set class (``core.cpu``), so a
paired episode whose hash differs means one of two things: on another class (or where either
side recorded none: ``CPU class unknown``) it is expected and says nothing about the code; on
the same class the episode really was played otherwise. The gate and ``bridgelang compare``
print the two apart. Each record's class is its own ``versions["cpu_class"]``: a merged run's
shards may have been played on different machines.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from bridgelang.core.cpu import shown
from bridgelang.core.record import CPU_CLASS


@dataclass(frozen=True)
class Retraced:
    """The paired episodes of one (reference class, other class) that kept their outcome on
    another trajectory."""

    reference_class: str | None
    other_class: str | None
    case_ids: tuple[str, ...]

    @property
    def same_cpu_class(self) -> bool:
        return self.reference_class is not None and self.reference_class == self.other_class

    def text(self, reference: str = "baseline", other: str = "run", most: int = 6) -> str:
        listed = ", ".join(self.case_ids[:most]) + (" ..." if len(self.case_ids) > most else "")
        n = len(self.case_ids)
        if self.same_cpu_class:
            return (f"another trajectory, same CPU class ({self.reference_class}): {n} paired episodes kept their "
                    f"outcome on another trajectory, a real change in what was played: {listed}")
        return (f"another trajectory, other CPU class ({reference} {shown(self.reference_class)}, {other} "
                f"{shown(self.other_class)}): {n} paired episodes kept their outcome on another trajectory, as "
                f"expected across CPU classes: {listed}")

    def as_record(self) -> dict:
        return {"reference_cpu_class": self.reference_class, "other_cpu_class": self.other_class,
                "same_cpu_class": self.same_cpu_class, "cases": list(self.case_ids)}


def cpu_class_of(record) -> str | None:
    return (record.versions or {}).get(CPU_CLASS) or None


def retraced(reference: list, other: list) -> list[Retraced]:
    """The other run's episodes whose (mode, case) the reference holds with the same outcome and
    another trajectory hash, grouped by the two records' CPU classes; other-class groups first."""
    theirs = {(r.mode, r.pair_key): r for r in reference if r.trajectory_hash}
    groups = defaultdict(list)
    for r in other:
        ref = theirs.get((r.mode, r.pair_key))
        if ref is None or not r.trajectory_hash or ref.trajectory_hash == r.trajectory_hash:
            continue
        if ref.succeeded == r.succeeded:
            groups[(cpu_class_of(ref), cpu_class_of(r))].append(r.case_id)
    out = [Retraced(a, b, tuple(sorted(ids))) for (a, b), ids in groups.items()]
    return sorted(out, key=lambda g: (g.same_cpu_class, shown(g.reference_class), shown(g.other_class)))
