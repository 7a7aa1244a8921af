"""Recovery demonstrations (expert takeover from the learner's states) and training on several
data sets with a warm start: what runs without the simulator."""

from __future__ import annotations

import json

import numpy as np

from bridgelang.core.case import scene_seed
from bridgelang.demos.collect import demo_seed
from bridgelang.demos.recovery import SwitchRule, recovery_seed
from bridgelang.policies.learned.dataset import read_episodes
from bridgelang.policies.scripted.skills import CLOSE_STEPS, MIN_HELD_GAP
from tests.factories import write_demo_set

OPEN, CLOSE = np.array([0, 0, 0, 0, 0, 0, -1.0]), np.array([0, 0, 0, 0, 0, 0, 1.0])


class FakeScene:
    """A stand-in for SceneView: only the gripper's gap and whether it touches the bowl."""

    objects = {"bowl_1": "bowl"}

    def __init__(self):
        self.gap, self.touching = 0.08, False

    def gripper_gap(self):
        return self.gap

    def gripper_touches(self, name):
        return self.touching


def test_a_missed_grasp_switches_once_the_fingers_have_shut_on_nothing():
    scene, rule = FakeScene(), SwitchRule(random_step=10_000)
    scene.gap = MIN_HELD_GAP / 2
    reasons = [rule.update(scene, t, CLOSE) for t in range(1, CLOSE_STEPS + 6)]
    assert reasons[:-1] == [None] * (CLOSE_STEPS + 4) and reasons[-1] == "missed_grasp"


def test_the_random_switch_waits_for_an_empty_hand():
    scene, rule = FakeScene(), SwitchRule(random_step=5)
    assert [rule.update(scene, t, OPEN) for t in range(1, 5)] == [None] * 4
    scene.gap, scene.touching = 0.03, True  # holding the bowl at the random step: wait
    assert rule.update(scene, 5, CLOSE) is None and rule.update(scene, 6, CLOSE) is None
    scene.touching = False  # it slipped out; the fingers are still apart
    assert rule.update(scene, 7, CLOSE) == "random"


def test_no_switch_once_the_learner_has_let_go_of_what_it_held():
    scene, rule = FakeScene(), SwitchRule(random_step=3)
    scene.gap, scene.touching = 0.03, True
    rule.update(scene, 1, CLOSE)
    rule.update(scene, 2, CLOSE)
    scene.touching = False
    assert rule.update(scene, 3, OPEN) is None and rule.let_go
    scene.gap = MIN_HELD_GAP / 2
    assert all(rule.update(scene, t, CLOSE) is None for t in range(4, 40))


def test_a_resuming_expert_may_take_over_after_a_let_go():
    scene, rule = FakeScene(), SwitchRule(random_step=3, after_let_go=True)
    scene.gap, scene.touching = 0.03, True
    rule.update(scene, 1, CLOSE)
    scene.touching = False
    assert rule.update(scene, 2, OPEN) is None and rule.let_go
    assert rule.update(scene, 3, OPEN) == "random"


class PlacedScene(FakeScene):
    """A stand-in scene with one object: its centre, its bottom, and whether the hand touches it."""

    def __init__(self, xy, bottom, touching=False):
        super().__init__()
        self.xy, self.bottom, self.touching = np.asarray(xy, float), bottom, touching

    def pos(self, name):
        return np.array([*self.xy, self.bottom + 0.02])

    def box(self, name):
        from types import SimpleNamespace

        return SimpleNamespace(lo=np.array([*(self.xy - 0.02), self.bottom]))


def test_already_placed_wants_the_object_near_the_target_down_on_it_and_out_of_the_hand():
    from bridgelang.grounding.phrases import Place
    from bridgelang.policies.scripted.policy import already_placed

    plate = Place(np.array([0.1, 0.2]), 0.90, inside=False, name="plate_1")
    basket = Place(np.array([0.1, 0.2]), 0.85, inside=True, name="basket_1")
    assert already_placed(PlacedScene([0.12, 0.21], 0.905), "bowl_1", "on", plate)
    assert not already_placed(PlacedScene([0.12, 0.21], 0.905, touching=True), "bowl_1", "on", plate)  # held
    assert not already_placed(PlacedScene([0.20, 0.21], 0.905), "bowl_1", "on", plate)  # 10 cm off
    assert not already_placed(PlacedScene([0.12, 0.21], 0.99), "bowl_1", "on", plate)  # still above it
    assert already_placed(PlacedScene([0.15, 0.17], 0.87), "soup_1", "in", basket)  # 6 cm off, inside
    assert not already_placed(PlacedScene([0.15, 0.17], 0.97), "soup_1", "in", basket)  # over the rim


def test_recovery_seeds_are_their_own_namespace():
    rec = {recovery_seed("libero_goal", t, k, 0) for t in range(10) for k in range(20)}
    demo = {demo_seed("libero_goal", t, k, 0) for t in range(10) for k in range(20)}
    cases = {scene_seed("libero_goal", t, i, 7) for t in range(10) for i in range(50)}
    assert len(rec) == 200 and not rec & demo and not rec & cases


def test_several_sets_read_as_one_with_unique_episodes(tmp_path):
    from bridgelang.policies.learned.train import data_hash, read_sets

    write_demo_set(tmp_path / "a", 3, "put the bowl on the plate")
    write_demo_set(tmp_path / "b", 2, "put the bowl on the plate", {"source": "recovery", "switch_step": 40})
    meta = read_episodes(tmp_path / "b")[1]
    assert (meta["source"], meta["switch_step"]) == ("recovery", 40)  # the takeover is in the episode's meta
    episodes, frames = read_sets([tmp_path / "a", tmp_path / "b"])
    assert [e["episode_index"] for e in episodes] == [0, 1, 2, 3, 4]
    assert sorted(frames["episode_index"].unique()) == [0, 1, 2, 3, 4] and len(frames) == 30
    assert data_hash(tmp_path / "a") == data_hash([tmp_path / "a"]) != data_hash([tmp_path / "a", tmp_path / "b"])


def test_a_warm_start_keeps_the_first_models_statistics_and_records_both_sets(tmp_path):
    from bridgelang.policies.learned.checkpoint import load_checkpoint
    from bridgelang.policies.learned.model import ModelConfig
    from bridgelang.policies.learned.train import TrainConfig, train

    write_demo_set(tmp_path / "a", 4, "put the bowl on the plate", frames=20)
    write_demo_set(tmp_path / "b", 4, "put the bowl on the plate", {"source": "recovery"}, frames=20)
    small = ModelConfig(d_model=16, layers=1, ff=32, chunk=2)
    first = train(tmp_path / "a", tmp_path / "ck0", small, TrainConfig(epochs=1, batch=16, val_fraction=0.25),
                  log=lambda *_: None)
    second = train([tmp_path / "a", tmp_path / "b"], tmp_path / "ck1", None,
                   TrainConfig(epochs=2, batch=16, val_fraction=0.25, lr=1e-4), log=lambda *_: None,
                   init=tmp_path / "ck0")
    assert second["stats"] == first["stats"] and second["model"] == first["model"]
    assert second["init"]["weights_sha256"] == first_weights(tmp_path / "ck0")
    assert second["data"]["episodes"] == 8 and [s["root_name"] for s in second["data"]["sets"]] == ["a", "b"]
    assert second["data"]["sets"][1]["collection"]["kind"] == "test set"
    net, meta = load_checkpoint(tmp_path / "ck1")
    assert meta["weights_sha256"] != second["init"]["weights_sha256"]  # the fine-tune moved the weights


def first_weights(ck):
    return json.loads((ck / "checkpoint.json").read_text())["weights_sha256"]
