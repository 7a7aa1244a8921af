"""The planner-output corpus (``fixtures/planner_outputs/``): planner answers in the forms
zero-shot and fine-tuned VLMs write them, each with the clauses cleaning must recover or the
degenerate class it must get. Matched exactly.

    .venv/bin/python -m tests.test_planner_outputs     # size per family and exact-match rate
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from bridgelang.text.clean import CleanConfig, clean_plan
from bridgelang.text.lenient import parse_lenient

CORPUS = Path(__file__).resolve().parents[1] / "fixtures" / "planner_outputs"
FAMILIES = ("cjk_punctuation", "repeated_subgoals", "stray_tags", "prose", "no_tags", "non_latin",
            "long_outputs", "embedding_dedup", "canonical_variants", "degenerate")


def load_corpus(root: Path = CORPUS) -> list[dict]:
    rows = []
    for path in sorted(root.glob("*.jsonl")):
        for line in path.read_text(encoding="utf-8").splitlines():
            row = json.loads(line)
            row["family"] = path.stem
            rows.append(row)
    return rows


def recovered(row: dict):
    """What the pipeline makes of an entry: its cleaned clauses, or ``degenerate:<class>``."""
    result = parse_lenient(row["text"])
    if result.plan is None:
        return f"degenerate:{result.degenerate}"
    cleaned = clean_plan(result.plan, CleanConfig(dedup=row.get("dedup", "rules")))
    return cleaned.split("; ") if cleaned else []


def expected(row: dict):
    return f"degenerate:{row['degenerate']}" if "degenerate" in row else row["clauses"]


ROWS = load_corpus()


def test_the_corpus_covers_every_family():
    sizes = Counter(r["family"] for r in ROWS)
    assert set(FAMILIES) <= set(sizes) and len(ROWS) >= 150, sizes
    assert all(n >= 10 for n in sizes.values()), sizes
    assert len({r["id"] for r in ROWS}) == len(ROWS)
    assert all(("clauses" in r) != ("degenerate" in r) for r in ROWS)


@pytest.mark.parametrize("row", [r for r in ROWS if r.get("dedup") != "embedding"], ids=lambda r: r["id"])
def test_each_output_gives_its_clauses_or_its_degenerate_class(row):
    assert recovered(row) == expected(row)


@pytest.mark.parametrize("row", [r for r in ROWS if r.get("dedup") == "embedding"], ids=lambda r: r["id"])
def test_embedding_dedup_never_merges_two_actions(row):
    assert recovered(row) == expected(row)


def test_no_family_is_silently_emptied():
    # a plan that parses always yields clauses: emptiness is a degenerate class, never a bare ""
    for row in ROWS:
        got = recovered(row)
        assert got != [] and got != [""], row["id"]


def summary(rows: list[dict]) -> list[str]:
    by_family: dict[str, list[bool]] = {}
    clauses = matched = 0
    for row in rows:
        got, want = recovered(row), expected(row)
        by_family.setdefault(row["family"], []).append(got == want)
        if isinstance(want, list):
            clauses += len(want)
            matched += sum(1 for a, b in zip(got, want) if a == b) if isinstance(got, list) and len(got) == len(want) else 0
    lines = [f"{'family':20s} {'outputs':>7s} {'exact':>7s}"]
    for family, hits in sorted(by_family.items()):
        lines.append(f"{family:20s} {len(hits):7d} {sum(hits):7d}")
    total = sum(len(h) for h in by_family.values())
    exact = sum(sum(h) for h in by_family.values())
    lines.append(f"{'all':20s} {total:7d} {exact:7d}  ({exact / total:.1%} of outputs exact; "
                 f"{matched}/{clauses} expected clauses recovered in place)")
    return lines


if __name__ == "__main__":
    print("\n".join(summary(ROWS)))
