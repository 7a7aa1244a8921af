"""Properties of the lenient parser on what chat models write (issue 34), one per family: tags
named otherwise, HTML-escaped markup, labels and tables in the subgoals section, an answer cut
inside its last step, invisible characters, steps numbered in words or letters, remarks after
the steps; and the degenerate guard under the same dress. 1,000 examples per property by
default, 10,000 under the fuzz profile:

    HYPOTHESIS_PROFILE=fuzz .venv/bin/pytest tests/test_chat_families.py --hypothesis-show-statistics
"""

import pytest
from hypothesis import given

from bridgelang.text.clean import clean_plan
from bridgelang.text.lenient import parse_lenient
from bridgelang.text.plan import Plan, Subgoal
from tests.strategies import CHAT_FAMILIES, chat_degenerate


def canonical(steps) -> str:
    return clean_plan(Plan(subgoals=tuple(Subgoal(s) for s in steps)))


def check_family(text: str, want) -> None:
    result = parse_lenient(text)
    assert "INTERNAL" not in result.codes
    if isinstance(want, tuple):  # cut inside the last step: truncation, the steps before kept
        _, before = want
        assert result.degenerate == "truncation", result.findings
        assert (clean_plan(result.partial) if result.partial else "") == canonical(before)
        return
    assert result.degenerate is None, result.findings
    assert clean_plan(result.plan) == canonical(want)


@given(CHAT_FAMILIES["tag_names"])
def test_tags_named_otherwise_give_the_canonical_clauses(case):
    check_family(*case)


@given(CHAT_FAMILIES["html_escaped"])
def test_html_escaped_answers_give_the_canonical_clauses(case):
    check_family(*case)


@given(CHAT_FAMILIES["section_labels"])
def test_labels_and_tables_inside_the_section_are_not_steps(case):
    check_family(*case)


@given(CHAT_FAMILIES["cut_last_clause"])
def test_a_step_cut_inside_an_object_name_is_dropped_and_the_plan_truncated(case):
    check_family(*case)


@given(CHAT_FAMILIES["invisible_chars"])
def test_invisible_characters_anywhere_change_nothing(case):
    check_family(*case)


@given(CHAT_FAMILIES["word_numbering"])
def test_steps_numbered_in_words_or_letters_give_the_canonical_clauses(case):
    check_family(*case)


@given(CHAT_FAMILIES["trailing_prose"])
def test_remarks_after_the_steps_are_dropped(case):
    check_family(*case)


@given(chat_degenerate())
def test_loops_refusals_and_empty_sections_stay_degenerate_in_every_dress(case):
    text, want = case
    result = parse_lenient(text)
    assert result.plan is None and result.degenerate == want, result.findings


@pytest.mark.parametrize("text, want", [
    ("<subgoals> 1:grasp bowl 2:place bowl on plate </subgoals>", ["grasp bowl", "place bowl on plate"]),
    ("<objects> bowl:black:1 </objects> <subgoals> 1:grasp bowl 2:place bowl on pl", ["grasp bowl", "place bowl on pl"]),
])
def test_the_checks_can_fail(text, want):
    """``check_family`` rejects a wrong expectation, and a fragment that begins no object name
    (``pl`` with only ``bowl``) is a complete step: the property's truncations come from the names."""
    check_family(text, want)
    with pytest.raises(AssertionError):
        check_family(text, want[:1])
    with pytest.raises(AssertionError):
        check_family(text, ("truncation", want[:1]))
