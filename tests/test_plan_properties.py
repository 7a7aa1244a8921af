"""Properties of the plan text pipeline: parse, check, clean, fuse (hypothesis)."""

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bridgelang.text.clean import clean_plan, clean_text
from bridgelang.text.fuse import _END, MODES, fuse
from bridgelang.text.lenient import parse_lenient
from bridgelang.text.plan import Plan, PlanError, Subgoal, parse_strict, render
from tests.strategies import adversarial, justified_repeats, non_latin_outputs, plans, tasks, wild_outputs

LEADING_NUMBER = re.compile(r"^\s*(step\s*)?\d+\s*[:.)]?(\s|$)", re.I)


@given(plans)
def test_parse_of_render_is_the_identity(plan):
    assert parse_strict(render(plan)) == plan
    result = parse_lenient(render(plan))
    assert result.plan == plan and result.findings == () and result.degenerate is None


@given(adversarial)
def test_strict_raises_only_plan_error_and_lenient_never_raises(text):
    try:
        parse_strict(text)
    except PlanError as exc:
        assert exc.code and str(exc)
    result = parse_lenient(text)
    assert (result.plan is None) == (result.degenerate is not None)
    assert "INTERNAL" not in result.codes


@given(st.one_of(adversarial, plans.map(lambda p: p.subgoal_text())))
def test_cleaning_is_idempotent_and_clean(text):
    cleaned = clean_text(text)
    assert clean_text(cleaned) == cleaned
    assert "<" not in cleaned and ">" not in cleaned
    clauses = cleaned.split("; ") if cleaned else []
    assert all(c.strip() and c == c.strip() for c in clauses)
    assert len(set(clauses)) == len(clauses)
    assert not any(LEADING_NUMBER.match(c) for c in clauses)


@given(tasks, plans, st.integers(0, 49), st.integers(0, 10_000))
def test_fusion(task, plan, init_state, seed):
    assert fuse(task, "none", plan) == task and fuse(task, "blank", plan) == ""
    cleaned = clean_plan(plan)
    assert fuse(task, "subgoals_only", plan, cleaned) == cleaned.strip().rstrip(_END) + "."
    for mode in [m for m in MODES if m not in ("none", "blank", "subgoals_only")]:
        fused = fuse(task, mode, plan, cleaned, init_state=init_state, seed=seed)
        assert fused == fuse(task, mode, plan, cleaned, init_state=init_state, seed=seed)  # seeded: same case, same text
        head = task.rstrip(_END) + "? "
        assert fused.startswith(head) and fused.endswith(".") and not fused.endswith("..")
        assert not re.search(r"[.?!]\s*[.?!]", fused.replace("</subgoals>.", "")), fused
        appended = fused[len(head):-1]
        if mode in ("random", "common_action"):
            assert len(appended) == len(cleaned)
        if mode in ("cleaned", "other_plan"):
            assert appended == cleaned
        if mode == "shuffled":
            assert sorted(appended.split("; ")) == sorted(cleaned.split("; "))


def test_the_papers_example_fuses_exactly():
    text = ("<objects> black_bowl:black:1 plate:gray:1 ramekin\n:gray:1 </objects>\n"
            "<relations> black_bowl:near:plate black_bowl:near\n:ramekin </relations>\n"
            "<subgoals> 1:grasp black_bowl 2:place black_bowl\non plate </subgoals>")
    task = "Pick up the black bowl between the plate and the ramekin and place it on the plate"
    result = parse_lenient(text)
    assert result.degenerate is None and set(result.codes) == {"WHITESPACE"}
    assert fuse(task, "cleaned", result.plan, clean_plan(result.plan)) == (
        "Pick up the black bowl between the plate and the ramekin and place it on the plate? "
        "grasp black_bowl; place black_bowl on plate.")
    with pytest.raises(PlanError, match="BAD_ITEM"):
        parse_strict(text)  # the paper's line breaks inside items fail the dataset's strict QC


@given(wild_outputs())
def test_a_plan_in_any_form_models_write_gives_its_canonical_clauses(case):
    family, text, steps = case
    result = parse_lenient(text)
    assert result.degenerate is None, (family, result.findings)
    canonical = clean_plan(Plan(subgoals=tuple(Subgoal(s) for s in steps)))
    assert clean_plan(result.plan) == canonical, family


@given(non_latin_outputs())
def test_non_latin_subgoals_are_kept_as_text(case):
    text, steps = case
    result = parse_lenient(text)
    assert result.degenerate is None and clean_plan(result.plan).split("; ") == steps


@given(justified_repeats())
def test_repeats_the_objects_justify_are_kept(case):
    text, steps = case
    assert clean_plan(parse_lenient(text).plan).split("; ") == steps
