"""The scene planner's text parts that need no simulator: subgoals from the instruction."""

import pytest

from bridgelang.planners.scene import colour_of, subgoals_for
from bridgelang.text.clean import clean_text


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


class _Box:
    def __init__(self, lo, hi):
        import numpy as np

        self.lo, self.hi = np.array(lo, float), np.array(hi, float)
        self.center = (self.lo + self.hi) / 2


class _StandInScene:
    """A stand-in scene: three boxes, no simulator."""

    objects = {"plate_1": "plate", "akita_black_bowl_1": "akita_black_bowl", "cookies_1": "cookies"}
    fixtures = {"main_table": "table"}
    boxes = {"plate_1": _Box([0, 0, 0.90], [0.14, 0.14, 0.92]),
             "akita_black_bowl_1": _Box([0.02, 0.02, 0.92], [0.12, 0.12, 0.97]),
             "cookies_1": _Box([0.02, 0.16, 0.90], [0.10, 0.22, 0.98])}

    def has_body(self, name):
        return name in self.boxes

    def box(self, name):
        return self.boxes[name]


def test_relations_and_objects_come_from_geometry():
    from bridgelang.planners.scene import object_items, plan_text, relation

    scene = _StandInScene()
    assert relation(scene, "akita_black_bowl_1", "plate_1") == "on"
    assert relation(scene, "cookies_1", "plate_1") == "right_of"  # +y is right from the front camera
    assert relation(scene, "plate_1", "cookies_1") == "left_of"
    assert sorted(object_items(scene)) == ["akita_black_bowl:black:1", "cookies:plain:1", "plate:plain:1"]
    text = plan_text(scene, "put the bowl on the plate")
    assert "akita_black_bowl:on:plate" in text and text.endswith("<subgoals> 1:place bowl on plate </subgoals>")
