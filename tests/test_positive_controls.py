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


# -- subgoal segments: a learned-state policy that can be driven one subgoal at a time ----------
TWO_STEP = "grasp bowl; place bowl on plate"
SEGMENTS = [{"clause": 0, "start": 0}, {"clause": 1, "start": 8}]


def test_each_frame_is_told_its_clause_as_a_sequenced_delivery_words_it(tmp_path):
    from bridgelang.policies.learned.train import instructions_of
    from bridgelang.text.fuse import subgoal_instruction

    write_demo_set(tmp_path, 24, TASK, {"segments": SEGMENTS}, frames=20, task_id=8, plan=TWO_STEP)
    episodes = read_episodes(tmp_path)
    told = [instructions_of(e, "subgoal-segments") for e in episodes]
    assert all(len(t) == 20 for t in told)
    alone = [t for t in told if t[0] == "grasp bowl."]
    with_task = [t for t in told if t[0] == subgoal_instruction(TASK, "sequenced_task", "grasp bowl")]
    bare = [t for t in told if t == [TASK] * 20]  # the none arm's instruction, on every frame
    assert len(alone) + len(with_task) + len(bare) == 24 and min(len(alone), len(with_task), len(bare)) >= 2
    assert alone[0] == ["grasp bowl."] * 8 + ["place bowl on plate."] * 12  # the clause in progress, frame by frame
    assert with_task[0][8:] == [f"{TASK}? place bowl on plate."] * 12
    assert told == [instructions_of(e, "subgoal-segments") for e in episodes]
    plain = tmp_path / "plain"
    write_demo_set(plain, 2, TASK, task_id=8, plan=TWO_STEP)
    with pytest.raises(ValueError, match="no clause segments: collect the demonstrations with `collect-demos --follow plan`"):
        instructions_of(read_episodes(plain)[0], "subgoal-segments")


def test_a_subgoal_trained_policy_trains_and_hears_each_clause(tmp_path):
    write_demo_set(tmp_path / "demos", 8, TASK, {"segments": SEGMENTS}, frames=20, task_id=8, plan=TWO_STEP)
    meta = train(tmp_path / "demos", tmp_path / "ck", ModelConfig(**SMALL),
                 TrainConfig(epochs=1, batch=16, val_fraction=0.25, instructions="subgoal-segments"), log=lambda *_: None)
    assert meta["train"]["instructions"] == "subgoal-segments"
    policy = LearnedStatePolicy(checkpoint=str(tmp_path / "ck"))
    scene = load_snapshot(SCENES / "libero_goal-t08.json")
    policy.reset("grasp bowl.", 7)
    first = policy.act(_obs(scene, "grasp bowl."))
    policy.reset("grasp bowl.", 7)
    policy.set_instruction("place bowl on plate.")  # a sequenced delivery's next subgoal, no reset
    assert not np.array_equal(first, policy.act(_obs(scene, "place bowl on plate.")))


def test_plan_segments_label_each_run_of_one_skill_with_its_clause():
    from bridgelang.demos.collect import plan_segments

    class Expert:
        followed, skills = "plan", ["pick", "place"]

    assert plan_segments(Expert(), TWO_STEP, [0, 0, 0, 1, 1, 2, 2]) == [{"clause": 0, "start": 0}, {"clause": 1, "start": 3}]
    assert plan_segments(Expert(), TWO_STEP, [1, 1]) == [{"clause": 1, "start": 0}]  # a skipped clause has no segment
    Expert.followed = "task"
    assert plan_segments(Expert(), TWO_STEP, [0, 1]) is None  # the expert fell back to the task sentence
    Expert.followed, Expert.skills = "plan", ["place"]
    assert plan_segments(Expert(), TWO_STEP, [0, 1]) is None  # not one skill per clause


@pytest.mark.sim
def test_a_demonstration_played_from_the_plan_is_split_at_the_experts_skill_boundaries():
    from bridgelang.demos.collect import CollectConfig, collect_task

    episodes, counts = collect_task("libero_goal", 8, CollectConfig(scenes=1, noisy_fraction=0.0, follow="plan"))
    assert counts.kept == 1 and counts.no_plan == 0
    ep = episodes[0]
    assert ep.extra["plan"] == PLAN and ep.extra["segments"] == [{"clause": 0, "start": 0}]
    libero_10, counts = collect_task("libero_10", 0, CollectConfig(scenes=1, noisy_fraction=0.0, follow="plan"))
    segments = libero_10[0].extra["segments"]
    assert [s["clause"] for s in segments] == sorted(s["clause"] for s in segments) and len(segments) >= 2
    assert segments[0]["start"] == 0 and all(a["start"] < b["start"] for a, b in zip(segments, segments[1:]))
    assert 0 < segments[-1]["start"] < len(libero_10[0])
