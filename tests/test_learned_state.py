"""The learned-state policy's pieces: the demonstration data set, the disjointness of
demonstration scenes from evaluation init states, the checkpoint's verification, and the
shipped checkpoint acting on recorded scenes (no simulator unless marked ``sim``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridgelang.core.case import scene_seed
from bridgelang.demos.collect import EVAL_STATE_TOLERANCE, demo_seed, distance_to_eval_states, is_noisy
from bridgelang.demos.recovery import recovery_seed
from bridgelang.envs.snapshot import load_snapshot
from bridgelang.policies.learned.dataset import MAX_TOKENS, DatasetWriter, Episode, read_episodes, read_frames
from bridgelang.policies.learned.features import STATE_DIM, TOKEN_DIM, Layout, state_features, token_features, words

SCENES = Path(__file__).resolve().parents[1] / "fixtures" / "scenes"


def test_names_read_as_words():
    assert words("wooden_cabinet_1_top_level") == "wooden cabinet top level"
    assert words("akita_black_bowl") == "akita black bowl"


def test_tokens_of_a_recorded_scene():
    scene = load_snapshot(SCENES / "libero_goal-t00.json")
    layout = Layout.of(scene)
    kinds = [k for k, _, _ in layout.tokens]
    assert kinds.count("object") == 4 and kinds.count("fixture") == 3 and kinds.count("joint") == 4  # no table
    feats = token_features(scene, layout)
    assert feats.shape == (11, TOKEN_DIM) and np.all(np.isfinite(feats))
    assert np.allclose(feats[0, 3:6], scene.pos("akita_black_bowl_1") - scene.eef_pos(), atol=1e-6)
    assert state_features(scene).shape == (STATE_DIM,)


def test_every_main_suite_scene_fits_the_token_budget():
    sizes = [len(Layout.of(load_snapshot(p)).tokens) for p in sorted(SCENES.glob("*.json"))]
    assert len(sizes) == 40 and max(sizes) <= MAX_TOKENS


def test_demo_seeds_are_not_case_seeds():
    demo = {demo_seed("libero_goal", t, k, 0) for t in range(10) for k in range(50)}
    cases = {scene_seed("libero_goal", t, i, 7) for t in range(10) for i in range(50)}
    assert len(demo) == 500 and not demo & cases


def test_noise_is_spread_over_the_scenes():
    assert [is_noisy(k, 0.5) for k in range(4)] == [False, True, False, True]
    assert not any(is_noisy(k, 0.0) for k in range(5)) and all(is_noisy(k, 1.0) for k in range(5))


def test_the_distance_check_sees_an_evaluation_state():
    evals = np.random.default_rng(0).normal(size=(50, 1 + 2 * 9))
    assert distance_to_eval_states(evals[7], evals) == 0.0
    moved = evals[7].copy()
    moved[3] += 0.01  # one qpos coordinate 1 cm off
    assert distance_to_eval_states(moved, evals) == pytest.approx(0.01)
    moved = evals[7].copy()
    moved[-1] += 5  # a velocity differs: still the same scene
    assert distance_to_eval_states(moved, evals) == 0.0


def test_the_data_set_is_lerobot_shaped_and_pandas_reads_it(tmp_path):
    writer = DatasetWriter(tmp_path / "d")
    for e in range(2):
        ep = Episode("libero_goal", e, f"task {e}", 11 + e, 0.1 * e, ["plate", "bowl"], np.zeros(5))
        for t in range(3 + e):
            ep.add(np.full(STATE_DIM, t), np.ones((2, TOKEN_DIM)), np.full(7, e), np.full(7, e + 0.5))
        writer.write(ep)
    writer.close({"totals": {}})
    frames, episodes = read_frames(tmp_path / "d"), read_episodes(tmp_path / "d")
    assert list(frames.columns) == ["observation.state", "observation.environment_state", "action", "action.executed",
                                    "timestamp", "frame_index", "episode_index", "index", "task_index", "next.done"]
    assert len(frames) == 7 and frames["index"].tolist() == list(range(7)) and frames["next.done"].sum() == 2
    assert len(frames["observation.environment_state"][0]) == MAX_TOKENS * TOKEN_DIM
    assert [e["length"] for e in episodes] == [3, 4] and episodes[1]["token_names"] == ["plate", "bowl"]
    info = json.loads((tmp_path / "d" / "meta" / "info.json").read_text())
    assert info["total_frames"] == 7 and info["features"]["action"]["shape"] == [7]
    # LeRobot v2.1's own fields (its v2.1 -> v3.0 converter reads them), and per-episode statistics
    assert (info["total_chunks"], info["total_videos"], info["splits"], info["video_path"]) == (1, 0, {"train": "0:2"}, None)
    stats = [json.loads(x) for x in (tmp_path / "d" / "meta" / "episodes_stats.jsonl").read_text().splitlines()]
    assert [s["episode_index"] for s in stats] == [0, 1] and stats[1]["stats"]["action"]["count"] == [4]
    assert stats[1]["stats"]["action"]["mean"] == [1.0] * 7 and stats[0]["stats"]["observation.state"]["max"] == [2.0] * STATE_DIM
    assert set(stats[0]["stats"]) == set(frames.columns)
    with pytest.raises(FileExistsError):
        DatasetWriter(tmp_path / "d")


# ---- checkpoints ----------------------------------------------------------------------------

@pytest.fixture
def tiny_checkpoint(tmp_path):
    from bridgelang.policies.learned.checkpoint import save_checkpoint
    from bridgelang.policies.learned.model import ModelConfig, StatePolicyNet

    cfg = ModelConfig(d_model=16, layers=1, ff=32, chunk=2)
    stats = {"state_mean": [0.0] * STATE_DIM, "state_std": [1.0] * STATE_DIM,
             "token_mean": [0.0] * TOKEN_DIM, "token_std": [1.0] * TOKEN_DIM}
    save_checkpoint(tmp_path / "ck", StatePolicyNet(cfg), {"model": cfg.as_dict(), "stats": stats})
    return tmp_path / "ck"


def test_a_checkpoint_loads_and_its_weights_are_verified(tiny_checkpoint):
    from bridgelang.policies.learned.checkpoint import CheckpointError, load_checkpoint

    net, meta = load_checkpoint(tiny_checkpoint)
    assert net.cfg.d_model == 16 and meta["weights_bytes"] == (tiny_checkpoint / "model.pt").stat().st_size
    data = bytearray((tiny_checkpoint / "model.pt").read_bytes())
    data[-10] ^= 0xFF
    (tiny_checkpoint / "model.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="sha256 .* the weights were changed"):
        load_checkpoint(tiny_checkpoint)


def test_a_checkpoint_whose_config_lies_is_refused(tiny_checkpoint):
    from bridgelang.policies.learned.checkpoint import CheckpointError, load_checkpoint

    meta = json.loads((tiny_checkpoint / "checkpoint.json").read_text())
    meta["model"]["d_model"] = 32
    (tiny_checkpoint / "checkpoint.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="does not fit the network"):
        load_checkpoint(tiny_checkpoint)


def test_a_missing_checkpoint_says_how_to_build_one(tmp_path):
    from bridgelang.policies.learned.checkpoint import CheckpointError, load_checkpoint
    with pytest.raises(CheckpointError, match="bridgelang train-policy"):
        load_checkpoint(tmp_path)


def test_a_missing_checkpoint_is_the_policy_unavailable_before_any_episode(tmp_path):
    # the bench plugin's health check turns BackendUnavailable into a usage error naming the folder
    from bridgelang.core.errors import BackendUnavailable
    from bridgelang.policies.learned.policy import LearnedStatePolicy

    policy = LearnedStatePolicy(checkpoint=str(tmp_path / "nowhere"))
    with pytest.raises(BackendUnavailable, match=r"nowhere is not a learned-state checkpoint.*one of: plan-trained, recovery"):
        policy.health()


# ---- the shipped checkpoint -------------------------------------------------------------------

@pytest.fixture(scope="module")
def shipped():
    from bridgelang.policies.learned.policy import LearnedStatePolicy

    policy = LearnedStatePolicy()
    policy.health()
    return policy


def _obs(scene, instruction):
    from bridgelang.core.observation import Observation

    return Observation(instruction, scene.eef_pos(), np.array([0, 0, 0, 1.0]), scene.gripper_qpos(), scene=scene)


def test_the_shipped_checkpoint_acts_and_hears_the_text(shipped):
    meta = shipped.meta
    # 39 of the 40 tasks: the scripted expert never completes libero_10 t08 (both moka pots), so it has no demos
    assert meta["data"]["tasks"] >= 39 and meta["weights_bytes"] < 5_000_000
    scene = load_snapshot(SCENES / "libero_goal-t00.json")
    task = json.loads((SCENES / "libero_goal-t00.json").read_text())["language"]
    shipped.reset(task, 7)
    a = shipped.act(_obs(scene, task))
    shipped.reset(task, 7)
    assert np.array_equal(a, shipped.act(_obs(scene, task)))  # deterministic
    assert a.shape == (7,) and np.all(np.abs(a) <= 1) and a[6] in (-1.0, 1.0)
    shipped.reset(f"{task}? grasp black_bowl; place black_bowl on plate.", 7)
    assert not np.array_equal(a, shipped.act(_obs(scene, task)))  # the fused text reaches it


def test_an_embedding_does_not_depend_on_what_was_embedded_before():
    # a worker's earlier episodes must not change a later episode's inputs, or an episode is not a
    # function of its case: batching texts of different lengths shifts embeddings by ~1e-7
    from bridgelang.policies.learned.features import TextEncoder

    text = "put the black bowl on the plate"
    alone = TextEncoder()([text])
    after = TextEncoder()
    after(["akita black bowl", "a much longer instruction that pads every shorter text in its batch"])
    beside = after(["wooden cabinet top level", text])[1]
    assert np.array_equal(alone[0], beside)


def test_a_chunk_is_played_replan_actions_long_before_the_next_prediction(monkeypatch):
    from bridgelang.policies.learned.policy import LearnedStatePolicy

    policy = LearnedStatePolicy(replan=3)
    calls = []
    chunk = np.tile(np.linspace(-0.8, 0.8, 8)[:, None], (1, 7)).astype(np.float32)
    monkeypatch.setattr(policy, "_predict", lambda obs: calls.append(obs) or chunk)
    policy.reset("put the bowl on the plate", 7)
    actions = [policy.act(None) for _ in range(7)]
    assert len(calls) == 3  # steps 0, 3 and 6 predict; the rest play the chunk's next action
    assert [a[0] for a in actions[:3]] == pytest.approx(list(chunk[:3, 0])) and actions[3][0] == pytest.approx(chunk[0, 0])
    assert all(a[6] in (-1.0, 1.0) for a in actions)  # the gripper is the sign, whichever action of the chunk
    policy.reset("put the bowl on the plate", 7)
    policy.act(None)
    assert len(calls) == 4  # a reset drops what was left of the chunk
    with pytest.raises(ValueError, match="replan must be >= 1, got 0"):
        LearnedStatePolicy(replan=0)


def test_the_shipped_checkpoint_records_its_data_and_training(shipped):
    meta = shipped.meta
    data = meta["data"]
    assert data["episodes"] > 0 and data["frames"] > data["episodes"] and len(meta["curve"]) == meta["train"]["epochs"]
    assert meta["collection"]["totals"]["equal_to_eval_state"] == 0
    assert meta["collection"]["totals"]["min_distance_to_eval"] > EVAL_STATE_TOLERANCE


# ---- with the simulator: demonstrations never start from an evaluation init state ----------------

@pytest.mark.sim
@pytest.mark.parametrize("suite", ["libero_spatial", "libero_object", "libero_goal", "libero_10"])
def test_demonstration_scenes_are_not_evaluation_init_states(suite):
    """Sampled demonstration and recovery scenes against the task's 50 evaluation init states; and the same
    check on an evaluation reset, which must find it (the check can fail)."""
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task, init_states

    task = get_task(suite, 0)
    evals = np.asarray(init_states(suite, 0))
    with LiberoEnv(task, cameras=False) as env:
        for k in range(3):
            for seed in (demo_seed(suite, 0, k, 0), recovery_seed(suite, 0, k, 0)):  # demonstrations, recoveries
                state = env.reset_sampled(seed)
                assert distance_to_eval_states(state, evals) > 1e-3  # objects sampled elsewhere, by centimetres
        env.reset(4, scene_seed(suite, 0, 4, 7))
        evaluation = np.asarray(env._env.env.sim.get_state().flatten())
        assert distance_to_eval_states(evaluation, evals) < EVAL_STATE_TOLERANCE


def test_the_recovery_checkpoint_is_a_fine_tune_of_the_shipped_one_on_its_own_recoveries():
    """Provenance, read from the files: the recovery checkpoint started from the shipped weights,
    and its recovery data set was played by that same learner."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, sha256

    meta = json.loads((NAMED["recovery"] / "checkpoint.json").read_text())
    shipped = sha256(DEFAULT / "model.pt")
    assert meta["init"]["weights_sha256"] == shipped != meta["weights_sha256"]
    base, recovery = (s["collection"] for s in meta["data"]["sets"])
    assert base["totals"]["equal_to_eval_state"] == recovery["totals"]["equal_to_eval_state"] == 0
    assert recovery["kind"].startswith("recovery") and recovery["learner_weights_sha256"] == shipped
    assert meta["data"]["episodes"] == base["totals"]["kept"] + recovery["totals"]["kept"]


def test_the_recovery2_checkpoint_is_a_second_round_on_the_recovery_checkpoints_own_states():
    """Provenance, read from the files: the second round started from the recovery checkpoint's
    weights, every one of its recovery sets was played by that learner (with takeovers while
    holding in two), and its demonstrations are the default collection's, none an evaluation init state."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, sha256

    meta = json.loads((NAMED["recovery2"] / "checkpoint.json").read_text())
    first = sha256(NAMED["recovery"] / "model.pt")
    assert meta["init"]["weights_sha256"] == first != meta["weights_sha256"]
    base, *rounds = (s["collection"] for s in meta["data"]["sets"])
    shipped = json.loads((DEFAULT / "checkpoint.json").read_text())["collection"]
    assert base["config"] == shipped["config"] and base["totals"]["kept"] == shipped["totals"]["kept"]
    assert len(rounds) == 3 and all(r["learner_weights_sha256"] == first for r in rounds)
    assert [r["config"].get("while_holding", False) for r in rounds] == [False, True, True]
    assert len({r["config"]["seed"] for r in rounds}) == 3  # each its own sampled scenes
    assert all(s["totals"]["equal_to_eval_state"] == 0 for s in (base, *rounds))
    assert meta["data"]["episodes"] == sum(s["totals"]["kept"] for s in (base, *rounds))


def test_the_recovery3_checkpoint_is_a_third_round_on_the_recovery2_checkpoints_own_states():
    """Provenance, read from the files: the third round started from recovery2's weights, on every
    set recovery2 was trained on plus two recovery sets recovery2 itself played."""
    from bridgelang.policies.learned.checkpoint import NAMED, sha256

    meta = json.loads((NAMED["recovery3"] / "checkpoint.json").read_text())
    before = json.loads((NAMED["recovery2"] / "checkpoint.json").read_text())
    second = sha256(NAMED["recovery2"] / "model.pt")
    assert meta["init"]["weights_sha256"] == second != meta["weights_sha256"]
    sets = [s["collection"] for s in meta["data"]["sets"]]
    assert sets[:4] == [s["collection"] for s in before["data"]["sets"]]
    new = sets[4:]
    assert len(new) == 2 and all(r["learner_weights_sha256"] == second for r in new)
    assert all(r["config"]["extra_steps"] > 0 for r in new) and [r["config"]["while_holding"] for r in new] == [True, False]
    assert len({r["config"]["seed"] for r in sets[1:]}) == 5  # every recovery set its own sampled scenes
    assert all(s["totals"]["equal_to_eval_state"] == 0 for s in sets)
    assert meta["data"]["episodes"] == sum(s["totals"]["kept"] for s in sets)

def test_the_plan_trained_checkpoint_is_the_positive_control_trained_from_scratch_on_the_default_collection():
    """Provenance, read from the files: the positive control was trained with the paraphrase-plan
    instructions (never LIBERO's own sentences), from no initial weights, on the same scenes as the
    shipped checkpoint (the default collection's config and totals), none of them an evaluation
    init state; and it is the same network family, read by the pooled text vector."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED

    meta = json.loads((NAMED["plan-trained"] / "checkpoint.json").read_text())
    shipped = json.loads((DEFAULT / "checkpoint.json").read_text())
    assert meta["train"]["instructions"] == "paraphrase-plan" and shipped["train"].get("instructions", "bare") == "bare"
    assert meta.get("init") is None and meta["model"]["text_reader"] == "pooled"
    assert {k: meta["model"][k] for k in shipped["model"]} == shipped["model"]  # the shipped config predates text_reader
    assert meta["collection"]["config"] == shipped["collection"]["config"]
    assert {k: meta["collection"]["totals"][k] for k in ("kept", "frames", "equal_to_eval_state")} == \
        {k: shipped["collection"]["totals"][k] for k in ("kept", "frames", "equal_to_eval_state")}
    assert meta["collection"]["totals"]["equal_to_eval_state"] == 0
    # a paraphrase and a paraphrase with its plan per task: twice the shipped checkpoint's texts
    assert meta["data"]["tasks"] == 2 * shipped["data"]["tasks"]


def test_the_token_reader_checkpoint_reads_token_states_and_was_trained_like_the_shipped_one():
    """Provenance, read from the files: the token-level control differs from the shipped checkpoint
    in how it reads the text (the encoder's token states through attention, not one pooled vector)
    and in nothing that decides what it learned from: LIBERO's own sentences, from no initial
    weights, on the same scenes and totals, none an evaluation init state."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, load_checkpoint

    meta = json.loads((NAMED["token-reader"] / "checkpoint.json").read_text())
    shipped = json.loads((DEFAULT / "checkpoint.json").read_text())
    assert meta["model"]["text_reader"] == "tokens" and meta["model"]["text_queries"] >= 1
    assert meta["train"]["instructions"] == "bare" and meta.get("init") is None
    assert {k: meta["model"][k] for k in shipped["model"]} == shipped["model"]
    assert {k: meta["train"][k] for k in ("epochs", "batch", "lr", "seed")} == \
        {k: shipped["train"][k] for k in ("epochs", "batch", "lr", "seed")}
    assert meta["collection"]["config"] == shipped["collection"]["config"]
    assert meta["collection"]["totals"]["equal_to_eval_state"] == 0
    assert {k: meta["data"][k] for k in ("episodes", "frames", "tasks")} == \
        {k: shipped["data"][k] for k in ("episodes", "frames", "tasks")}
    net, loaded = load_checkpoint(NAMED["token-reader"])
    assert loaded["model"]["text_reader"] == "tokens"
    assert sum(p.numel() for p in net.parameters()) == meta["parameters"]


def test_the_subgoal_segments_checkpoint_was_trained_on_the_experts_clause_segments():
    """Provenance, read from the files: the subgoal-following variant was trained, from no initial
    weights, with each frame told its clause in progress (``subgoal-segments``), on libero_10
    demonstrations the expert played from the scene planner's plan (``follow: plan``), freshly
    sampled scenes none of which is an evaluation init state; the same network family as the shipped one."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, load_checkpoint

    meta = json.loads((NAMED["subgoal-segments"] / "checkpoint.json").read_text())
    shipped = json.loads((DEFAULT / "checkpoint.json").read_text())
    assert meta["train"]["instructions"] == "subgoal-segments" and meta.get("init") is None
    assert meta["collection"]["config"]["follow"] == "plan" and meta["collection"]["suites"] == ["libero_10"]
    assert {k: v for k, v in meta["collection"]["config"].items() if k != "follow"} == shipped["collection"]["config"]
    assert meta["collection"]["totals"]["equal_to_eval_state"] == 0 and meta["collection"]["totals"]["kept"] > 100
    assert meta["model"]["text_reader"] == "pooled" and {k: meta["model"][k] for k in shipped["model"]} == shipped["model"]
    assert meta["data"]["tasks"] > 2 * 10  # clauses and task sentences: more texts than libero_10's ten sentences
    net, _ = load_checkpoint(NAMED["subgoal-segments"])
    assert sum(p.numel() for p in net.parameters()) == meta["parameters"]


def test_the_subgoal_finetuned_checkpoint_is_the_shipped_one_fine_tuned_on_the_clause_segments():
    """Provenance: the shipped checkpoint's weights and input statistics, fine-tuned on the same
    clause-segment demonstrations as ``subgoal-segments`` (libero_10, the expert playing the plan)."""
    from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED

    meta = json.loads((NAMED["subgoal-finetuned"] / "checkpoint.json").read_text())
    shipped = json.loads((DEFAULT / "checkpoint.json").read_text())
    scratch = json.loads((NAMED["subgoal-segments"] / "checkpoint.json").read_text())
    assert meta["init"]["weights_sha256"] == shipped["weights_sha256"] and meta["stats"] == shipped["stats"]
    assert meta["train"]["instructions"] == "subgoal-segments" and meta["data"]["hash"] == scratch["data"]["hash"]
    assert meta["collection"] == scratch["collection"] and meta["collection"]["config"]["follow"] == "plan"
