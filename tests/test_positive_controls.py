"""The language instrument's positive controls, on stand-in data sets (no simulator): the token
reader (the encoder's token states read by attention) and the plan-trained instructions."""

import json
from pathlib import Path

import numpy as np
import pytest

from bridgelang.core.observation import Observation
from bridgelang.envs.snapshot import load_snapshot
from bridgelang.policies.learned.checkpoint import load_checkpoint
from bridgelang.policies.learned.dataset import read_episodes
from bridgelang.policies.learned.features import TextEncoder
from bridgelang.policies.learned.model import ModelConfig
from bridgelang.policies.learned.policy import LearnedStatePolicy
from bridgelang.policies.learned.train import TrainConfig, instruction_of, paraphrase, train
from tests.factories import write_demo_set

SCENES = Path(__file__).resolve().parents[1] / "fixtures" / "scenes"
TASK = "put the bowl on the plate"  # libero_goal t08
PLAN = "place bowl on plate"
SMALL = dict(d_model=16, layers=1, ff=32, chunk=2)


def test_paraphrase_plan_instructions_never_use_libero_s_own_sentence(tmp_path):
    write_demo_set(tmp_path, 24, TASK, task_id=8, plan=PLAN)
    episodes = read_episodes(tmp_path)
    told = [instruction_of(e, "paraphrase-plan") for e in episodes]
    sentence = paraphrase("libero_goal", 8)
    assert sentence != TASK and {instruction_of(e, "bare") for e in episodes} == {TASK}
    assert set(told) == {sentence, f"{sentence}? {PLAN}."}  # both forms, and only these
    assert 6 <= sum(t.endswith(f"{PLAN}.") for t in told) <= 18  # about half carry the plan
    assert told == [instruction_of(e, "paraphrase-plan") for e in episodes]  # seeded by the scene
    bare = tmp_path / "bare"
    write_demo_set(bare, 2, TASK, task_id=8)
    with pytest.raises(ValueError, match="records no plan: collect the demonstrations again"):
        instruction_of(read_episodes(bare)[0], "paraphrase-plan")


def test_token_states_are_per_text_and_padded_to_the_longest():
    enc = TextEncoder()
    short, long = "open the drawer", "put the black bowl on the plate? grasp black_bowl; place black_bowl on plate."
    states, pad = enc.tokens([short, long])
    alone, _ = enc.tokens([short])
    assert states.shape[0] == 2 and states.shape[2] == TextEncoder.DIM and pad.shape == states.shape[:2]
    n = int((~pad[0]).sum())
    assert pad[1].sum() == 0 and n < states.shape[1] and np.array_equal(states[0, :n], alone[0])


def _obs(scene, instruction):
    return Observation(instruction, scene.eef_pos(), np.array([0, 0, 0, 1.0]), scene.gripper_qpos(), scene=scene)


@pytest.mark.parametrize("reader, instructions", [("tokens", "bare"), ("pooled", "paraphrase-plan")])
def test_a_control_trains_loads_and_hears_its_instruction(tmp_path, reader, instructions):
    write_demo_set(tmp_path / "demos", 8, TASK, frames=20, task_id=8, plan=PLAN)
    meta = train(tmp_path / "demos", tmp_path / "ck", ModelConfig(**SMALL, text_reader=reader),
                 TrainConfig(epochs=1, batch=16, val_fraction=0.25, instructions=instructions), log=lambda *_: None)
    assert meta["model"]["text_reader"] == reader and meta["train"]["instructions"] == instructions
    net, _ = load_checkpoint(tmp_path / "ck")
    assert net.cfg.text_reader == reader
    policy = LearnedStatePolicy(checkpoint=str(tmp_path / "ck"))
    scene = load_snapshot(SCENES / "libero_goal-t08.json")
    task = json.loads((SCENES / "libero_goal-t08.json").read_text())["language"]
    policy.reset(task, 7)
    a = policy.act(_obs(scene, task))
    policy.reset(task, 7)
    assert np.array_equal(a, policy.act(_obs(scene, task))) and a.shape == (7,)
    policy.reset(f"{task}? {PLAN}.", 7)
    assert not np.array_equal(a, policy.act(_obs(scene, task)))  # the appended plan reaches it


@pytest.mark.sim
def test_a_demonstration_records_the_scene_planners_plan_of_its_scene():
    from bridgelang.demos.collect import CollectConfig, collect_task

    episodes, counts = collect_task("libero_goal", 8, CollectConfig(scenes=1, noisy_fraction=0.0))
    assert counts.kept == 1 and episodes[0].extra["plan"] == PLAN
