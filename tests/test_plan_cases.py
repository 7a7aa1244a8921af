"""Named cases for strict QC, lenient recovery and degenerate output."""

import pytest

from bridgelang.text.clean import CleanConfig, clean_text
from bridgelang.text.fuse import check_modes, common_action_string, control_rng, fuse, random_string
from bridgelang.text.lenient import parse_lenient
from bridgelang.text.plan import PlanError, parse_strict
from bridgelang.text.prompt import DEFAULT_PROMPT, PlannerPrompt

GOOD = ("<objects> bowl:black:1 </objects> <relations> bowl:on:plate </relations> "
        "<subgoals> 1:grasp bowl 2:place bowl on plate </subgoals>")


@pytest.mark.parametrize("text, code", [
    (GOOD.replace("</objects>", ""), "TAG_COUNT"),
    (GOOD + " <subgoals>", "TAG_COUNT"),
    ("<relations> </relations> <objects> </objects> <subgoals> 1:grasp bowl </subgoals>", "TAG_ORDER"),
    (GOOD.replace("bowl:black:1", "bowl:black"), "BAD_ITEM"),
    (GOOD.replace("bowl:on:plate", "bowl-on-plate"), "BAD_ITEM"),
    (GOOD.replace("1:grasp", "1:juggle"), "UNKNOWN_VERB"),
    (GOOD.replace("2:place", "3:place"), "BAD_NUMBERING"),
    ("Here: " + GOOD, "TAG_ORDER"),
])
def test_strict_qc_names_the_problem(text, code):
    with pytest.raises(PlanError) as err:
        parse_strict(text)
    assert err.value.code == code and code in str(err.value)


@pytest.mark.parametrize("text, codes", [
    ("```\n" + GOOD + "\n```", {"CODE_FENCE"}),
    ("Sure! " + GOOD + " Done.", {"PROSE_OUTSIDE"}),
    (GOOD.replace("<objects>", "<Objects>").replace("</subgoals>", "</SUBGOALS>"), {"TAG_CASE"}),
    (GOOD.replace(" </subgoals>", ""), {"MISSING_CLOSE"}),
    (GOOD.replace("1:grasp bowl 2:place", "Step 1: grasp bowl Step 2: place"), {"NUMBERING_STYLE"}),
    (GOOD.replace("1:grasp bowl 2:place", "1. grasp bowl\n2) place"), {"NUMBERING_STYLE"}),
    (GOOD.replace("1:grasp bowl 2:place bowl on plate", "grasp bowl\nplace bowl on plate"), {"ONE_PER_LINE"}),
    (GOOD.replace(":", "\uff1a"), {"UNICODE_NORMALISED"}),
    (GOOD.replace("bowl:black:1", "bowl : black :  1"), {"WHITESPACE"}),
])
def test_lenient_recovers_and_reports(text, codes):
    result = parse_lenient(text)
    assert result.degenerate is None, result.findings
    assert codes <= set(result.codes)
    assert [s.text for s in result.plan.subgoals] == ["grasp bowl", "place bowl on plate"]


@pytest.mark.parametrize("text, kind", [
    ("<objects> " + "bean : black : 1 " * 60, "repetition"),
    ("<objects> " + "bean : black : 1 " * 6 + "bean : bl", "repetition"),  # cut off mid-repeat
    ("<objects> bowl:black:1 plate:gray:1 </objects> <relations> bowl:on", "truncation"),
    ("<objects> bowl:black:1 </objects> <relations> </relations> <subgoals> </subgoals>", "empty_subgoals"),
    ("I think you should pick up the bowl.", "no_plan"),
    ("", "no_plan"),
])
def test_degenerate_output_is_classified_not_passed_on(text, kind):
    result = parse_lenient(text)
    assert result.plan is None and result.degenerate == kind


def test_a_finished_plan_may_repeat_a_word():
    # found by the fuzz profile: a short repeat inside a closed plan is not a loop
    text = "<objects> </objects> <relations> </relations> <subgoals> 1:grasp a a a a a </subgoals>"
    assert parse_lenient(text).degenerate is None


def test_cleaning_drops_numbering_empties_and_duplicates():
    assert clean_text("1:Grasp the black_bowl. 2:pick up black_bowl 3: ; 4:place black_bowl on plate") == \
        "grasp the black_bowl; place black_bowl on plate"
    assert clean_text("1:grasp black_bowl", CleanConfig(keep_underscores=False)) == "grasp black bowl"
    with pytest.raises(ValueError, match="dedup must be 'rules' or 'embedding', got 'magic'"):
        CleanConfig(dedup="magic")


def test_controls_are_seeded_and_length_matched():
    a = random_string(40, control_rng("t", 3, 7, "random"))
    assert a == random_string(40, control_rng("t", 3, 7, "random")) and len(a) == 40
    assert a != random_string(40, control_rng("t", 4, 7, "random"))
    c = common_action_string(33, control_rng("put the bowl on the plate", 0, 7, "common_action"),
                             avoid="put the bowl on the plate")
    assert len(c) == 33 and "put" not in c.split()


def test_fusing_needs_a_plan_and_known_modes():
    with pytest.raises(ValueError, match="needs a plan"):
        fuse("task", "cleaned")
    assert check_modes("none,cleaned,none") == ("none", "cleaned")


def test_prompt_is_one_shared_object():
    msgs = DEFAULT_PROMPT.messages("put the bowl on the plate")
    assert msgs[0]["role"] == "system" and "<subgoals>" in msgs[0]["content"][0]["text"]
    assert msgs[1]["content"][0] == {"type": "image"} and "put the bowl on the plate" in msgs[1]["content"][1]["text"]
    assert parse_strict(DEFAULT_PROMPT.example)  # the example we show passes our own QC
    assert PlannerPrompt(system="other").digest != DEFAULT_PROMPT.digest
    with pytest.raises(ValueError, match="must contain"):
        PlannerPrompt(user="no placeholder")


def test_an_object_counted_zero_still_lets_its_step_stand():
    # found by the fuzz profile: "a:a:0" must not delete "grasp a"
    from bridgelang.text.clean import clean_plan
    from bridgelang.text.plan import Plan, PlanObject, Subgoal

    assert clean_plan(Plan((PlanObject("a", "a", "0"),), (), (Subgoal("grasp a"),))) == "grasp a"
