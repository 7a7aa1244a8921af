"""Grounding phrases against a stand-in scene (FakeScene: boxes, no simulator)."""

import numpy as np
import pytest

from bridgelang.grounding.phrases import GroundingError, ground_object, match_score
from bridgelang.grounding.places import resolve_place
from tests.fakes import FakeScene

BOWL = (0.1, 0.1, 0.05)


def spatial_scene():
    return FakeScene({
        "akita_black_bowl_1": ("akita_black_bowl", (-0.06, 0.20, 0.925), BOWL),
        "akita_black_bowl_2": ("akita_black_bowl", (-0.19, 0.40, 0.925), BOWL),
        "glazed_rim_porcelain_ramekin_1": ("glazed_rim_porcelain_ramekin", (-0.20, 0.19, 0.92), (0.09, 0.09, 0.04)),
        "plate_1": ("plate", (0.05, 0.20, 0.91), (0.14, 0.14, 0.02)),
        "cookies_1": ("cookies", (0.06, 0.03, 0.91), (0.08, 0.06, 0.02)),
    }, regions={"main_table_table_center": (-0.19, 0.33, 0.90)})


def test_category_names_and_everyday_names():
    assert match_score("black bowl", "akita_black_bowl") == len("black bowl")
    assert match_score("yellow and white mug", "white_yellow_mug") > match_score("yellow and white mug", "porcelain_mug")
    assert match_score("white mug", "porcelain_mug") > match_score("white mug", "white_yellow_mug")
    assert match_score("moka pots", "moka_pot") > 0


@pytest.mark.parametrize("qualifier, expected", [
    (("between", "plate and ramekin"), "akita_black_bowl_1"),
    (("next to", "ramekin"), "akita_black_bowl_1"),
    (("from", "table center"), "akita_black_bowl_2"),
    (("next to", "cookie box"), "akita_black_bowl_1"),
])
def test_spatial_phrases_pick_the_right_bowl(qualifier, expected):
    assert ground_object(spatial_scene(), "black bowl", qualifier) == expected


def test_left_and_right_follow_libero():
    scene = FakeScene({"plate_1": ("plate", (0, -0.3, 0.44), (0.14, 0.14, 0.02)),
                       "plate_2": ("plate", (0, 0.3, 0.44), (0.14, 0.14, 0.02))})
    assert ground_object(scene, "left plate") == "plate_1"
    assert ground_object(scene, "right plate") == "plate_2"


def test_unknown_phrase_lists_what_is_there():
    with pytest.raises(GroundingError, match="'banana' names nothing in the scene; objects: akita_black_bowl"):
        ground_object(spatial_scene(), "banana")


def test_place_targets():
    scene = spatial_scene()
    on_plate = resolve_place(scene, "on", "plate")
    assert np.allclose(on_plate.xy, [0.05, 0.20]) and on_plate.surface_z == pytest.approx(0.92) and not on_plate.inside
    right = resolve_place(scene, "right_of", "plate")
    assert np.allclose(right.xy, [0.05, 0.30])
