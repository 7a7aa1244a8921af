"""The planner-output corpus (``fixtures/planner_outputs/``): planner answers in the forms
zero-shot and fine-tuned VLMs write them, each with the clauses cleaning must recover or the
degenerate class it must get. Matched exactly.

    .venv/bin/python -m tests.test_planner_outputs     # size per family and exact-match rate
    .venv/bin/python -m bridgelang.text.corpus         # match rate per family
"""

from __future__ import annotations

from collections import Counter

import pytest

from bridgelang.text.corpus import expected, load_corpus, match_rates, rate_table, recovered, recovered_before_cut

FAMILIES = ("cjk_punctuation", "repeated_subgoals", "stray_tags", "prose", "no_tags", "non_latin",
            "long_outputs", "embedding_dedup", "canonical_variants", "degenerate")
# what chat models write that the first ten did not hold (issue 34)
CHAT_FAMILIES = ("tag_names", "html_escaped", "section_labels", "cut_last_clause", "invisible_chars",
                 "word_numbering", "trailing_prose")

ROWS = load_corpus()


def test_the_corpus_covers_every_family():
    sizes = Counter(r["family"] for r in ROWS)
    assert set(FAMILIES + CHAT_FAMILIES) <= set(sizes) and len(ROWS) >= 250, sizes
    assert all(n >= 10 for n in sizes.values()), sizes
    assert len({r["id"] for r in ROWS}) == len(ROWS)
    assert all(("clauses" in r) != ("degenerate" in r) for r in ROWS)
    assert all(r["degenerate"] == "truncation" for r in ROWS if "complete_clauses" in r)


@pytest.mark.parametrize("row", [r for r in ROWS if "complete_clauses" in r], ids=lambda r: r["id"])
def test_a_cut_answer_keeps_the_steps_before_its_cut_and_drops_the_fragment(row):
    assert recovered_before_cut(row) == row["complete_clauses"]


def test_every_family_matches_in_full_and_the_rates_are_printed(capsys):
    rates = match_rates(ROWS)
    table = rate_table(rates)
    with capsys.disabled():
        print("\n" + table)
    assert set(CHAT_FAMILIES) <= set(rates)
    assert all(hits == total for hits, total in rates.values()), table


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
