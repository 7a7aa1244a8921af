"""The scene planner's text parts that need no simulator: subgoals from the instruction."""

import pytest

from bridgelang.clean import clean_text
from bridgelang.planners.scene import colour_of, subgoals_for


@pytest.mark.parametrize("task, expected", [
    ("pick up the black bowl between the plate and the ramekin and place it on the plate",
     ["grasp black_bowl between plate and ramekin", "place black_bowl on plate"]),
    ("turn on the stove and put the moka pot on it", ["turn on stove", "place moka_pot on stove"]),
    ("put both moka pots on the stove", ["place both moka_pots on stove"]),
    ("put the black bowl in the bottom drawer of the cabinet and close it",
     ["place black_bowl in bottom_drawer_of_cabinet", "close bottom_drawer_of_cabinet"]),
    ("put the white mug on the plate and put the chocolate pudding to the right of the plate",
     ["place white_mug on plate", "place chocolate_pudding to the right of plate"]),
    ("push the plate to the front of the stove", ["push plate in front of stove"]),
])
def test_subgoals_follow_the_instruction(task, expected):
    assert subgoals_for(task) == expected


def test_numbered_subgoals_clean_into_the_papers_form():
    text = " ".join(f"{i}:{s}" for i, s in enumerate(subgoals_for("put the bowl on the plate"), 1))
    assert text == "1:place bowl on plate" and clean_text(text) == "place bowl on plate"


def test_an_instruction_it_cannot_compile_raises_with_the_clause():
    with pytest.raises(ValueError, match="no known verb"):
        subgoals_for("dance with the bowl")


def test_colour_comes_from_the_category():
    assert colour_of("akita_black_bowl") == "black" and colour_of("plate") == "plain"
