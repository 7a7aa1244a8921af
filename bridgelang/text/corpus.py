"""The planner-output corpus (``fixtures/planner_outputs/``) and how much of it the pipeline reads
as expected, per family: one JSONL file a family, each line an answer (``text``) with either the
cleaned ``clauses`` it must give or the ``degenerate`` class it must get (and, for a truncation
inside the subgoals, the ``complete_clauses`` before the cut); ``dedup: "embedding"`` where
cleaning uses the MiniLM dedup.

    from bridgelang.text.corpus import load_corpus, match_rates, rate_table
    print(rate_table(match_rates(load_corpus())))

or ``.venv/bin/python -m bridgelang.text.corpus [folder]``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from bridgelang.text.clean import CleanConfig, clean_plan
from bridgelang.text.lenient import parse_lenient

CORPUS = Path(__file__).resolve().parents[2] / "fixtures" / "planner_outputs"


def load_corpus(root: Path = CORPUS) -> list[dict]:
    rows = []
    for path in sorted(Path(root).glob("*.jsonl")):
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.strip():
                rows.append({**json.loads(line), "family": path.stem})
    return rows


def _clauses(plan, row: dict) -> list[str]:
    cleaned = clean_plan(plan, CleanConfig(dedup=row.get("dedup", "rules")))
    return cleaned.split("; ") if cleaned else []


def recovered(row: dict):
    """What the pipeline makes of an entry: its cleaned clauses, or ``degenerate:<class>``."""
    result = parse_lenient(row["text"])
    if result.plan is None:
        return f"degenerate:{result.degenerate}"
    return _clauses(result.plan, row)


def recovered_before_cut(row: dict) -> list[str] | None:
    """The cleaned complete steps a truncated answer held before its cut, or None."""
    partial = parse_lenient(row["text"]).partial
    return _clauses(partial, row) if partial is not None else None


def expected(row: dict):
    return f"degenerate:{row['degenerate']}" if "degenerate" in row else row["clauses"]


def matches(row: dict) -> bool:
    if recovered(row) != expected(row):
        return False
    return "complete_clauses" not in row or recovered_before_cut(row) == row["complete_clauses"]


def match_rates(rows: list[dict]) -> dict[str, tuple[int, int]]:
    """Per family: (entries read as expected, entries)."""
    rates: dict[str, tuple[int, int]] = {}
    for row in rows:
        hits, total = rates.get(row["family"], (0, 0))
        rates[row["family"]] = (hits + matches(row), total + 1)
    return dict(sorted(rates.items()))


def rate_table(rates: dict[str, tuple[int, int]]) -> str:
    lines = [f"{'family':20s} {'matched':>7s} {'outputs':>7s} {'rate':>7s}"]
    for family, (hits, total) in rates.items():
        lines.append(f"{family:20s} {hits:7d} {total:7d} {hits / total:7.1%}")
    hits, total = sum(h for h, _ in rates.values()), sum(t for _, t in rates.values())
    lines.append(f"{'all':20s} {hits:7d} {total:7d} {hits / max(total, 1):7.1%}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(rate_table(match_rates(load_corpus(Path(sys.argv[1]) if len(sys.argv) > 1 else CORPUS))))
