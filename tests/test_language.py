"""The scripted policy's instruction compiler: pure text."""

import pytest

from bridgelang.text.grammar import LanguageError, Skill, clauses, compile_instruction, split_instruction


def test_pick_with_spatial_qualifier_then_place():
    assert compile_instruction("pick up the black bowl between the plate and the ramekin and place it on the plate") == [
        Skill("pick", "black bowl", qualifier=("between", "plate and ramekin")),
        Skill("place", "it", "on", "plate"),
    ]


@pytest.mark.parametrize("text, expected", [
    ("put the bowl on top of the cabinet", [Skill("place", "bowl", "on", "cabinet")]),
    ("open the top drawer and put the bowl inside", [Skill("open", "top drawer"), Skill("place", "bowl", "in", "it")]),
    ("turn on the stove and put the moka pot on it", [Skill("turn_on", "stove"), Skill("place", "moka pot", "on", "it")]),
    ("put both moka pots on the stove", [Skill("place", "each moka pots", "on", "stove")]),
    ("put both the alphabet soup and the tomato sauce in the basket",
     [Skill("place", "alphabet soup", "in", "basket"), Skill("place", "tomato sauce", "in", "basket")]),
    ("put the white mug on the plate and put the chocolate pudding to the right of the plate",
     [Skill("place", "white mug", "on", "plate"), Skill("place", "chocolate pudding", "right_of", "plate")]),
    ("put the black bowl in the bottom drawer of the cabinet and close it",
     [Skill("place", "black bowl", "in", "bottom drawer of cabinet"), Skill("close", "it")]),
    ("push the plate to the front of the stove", [Skill("push", "plate", "front_of", "stove")]),
])
def test_libero_instructions(text, expected):
    assert compile_instruction(text) == expected


def test_plans_use_the_same_grammar():
    assert compile_instruction("grasp black_bowl; place black_bowl on plate") == [
        Skill("pick", "black bowl"), Skill("place", "black bowl", "on", "plate")]


def test_split_task_and_plan():
    assert split_instruction("put the bowl on the plate? grasp bowl; place bowl on plate.") == (
        "put the bowl on the plate", "grasp bowl; place bowl on plate")
    assert split_instruction("put the bowl on the plate") == ("put the bowl on the plate", None)


def test_and_splits_only_before_a_verb():
    assert clauses("pick up the bowl between the plate and the ramekin and place it on the plate") == [
        "pick up the bowl between the plate and the ramekin", "place it on the plate"]


@pytest.mark.parametrize("bad", ["", "dance with the bowl", "turn the stove", "put the bowl"])
def test_nonsense_raises_language_error_naming_it(bad):
    with pytest.raises(LanguageError):
        compile_instruction(bad)
