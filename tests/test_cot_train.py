"""``bridgelang train`` on the tiny random-weight Qwen2.5-VL (a stand-in model): the weighted
loss, equal to the plain mean cross-entropy with all weights 1; a few steps in which the loss
falls; the checkpoint, resumed; the result planning as the ``hf`` planner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridgelang.cot.train import Example, TrainConfig, Trainer, parse_weights, token_weights, weighted_loss
from tests import tiny_qwen
from tests.factories import build_dataset, make_tree


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    return tiny_qwen.build(tmp_path_factory.mktemp("tiny-qwen") / "model")


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cot")
    build_dataset(make_tree(root / "bridge", n=12), root / "data")  # a stand-in teacher: 4 kept records
    return root / "data"


def test_weights_follow_the_tags():
    offsets = [(0, 9), (10, 22), (23, 33), (34, 45), (46, 57), (58, 70)]
    text = "<objects> bowl:black:1 </objects> <relations> </relations> <subgoals> 1:grasp bowl </subgoals>"
    assert token_weights(text, offsets, (1, 3, 2))[:2] == [1.0, 1.0] and token_weights(text, [(60, 61)], (1, 3, 2)) == [2.0]
    assert parse_weights("1:1:2") == (1.0, 1.0, 2.0)
    with pytest.raises(ValueError, match="objects:relations:subgoals"):
        parse_weights("1:2")


def test_with_every_weight_one_the_loss_is_the_plain_mean_cross_entropy(tiny_model, data):
    import torch
    import transformers

    from bridgelang.planners.hf import load_processor

    processor = load_processor(tiny_model)
    model = transformers.AutoModelForImageTextToText.from_pretrained(tiny_model, dtype=torch.float32).eval()
    record = json.loads((data / "records.jsonl").read_text().splitlines()[0])
    eos = processor.tokenizer.convert_tokens_to_ids("<|im_end|>")
    plain = Example(processor, record, (1, 1, 1), eos)
    with torch.no_grad():
        ours = weighted_loss(model, plain)
        theirs = model(**plain.inputs, labels=plain.labels).loss
        weighted = weighted_loss(model, Example(processor, record, (1, 1, 2), eos))
    assert abs(float(ours) - float(theirs)) < 1e-5
    assert abs(float(weighted) - float(ours)) > 1e-6  # the subgoals' weight changes it


def test_a_few_steps_lower_the_loss_save_resume_and_plan_as_hf(tiny_model, data, tmp_path):
    from bridgelang.planners import PLANNERS

    config = TrainConfig(weights=(1, 1, 2), steps=4, lr=3e-3, eval_fraction=0.0, save_every=2)
    first = Trainer(tiny_model, data, tmp_path / "run", config).run()
    assert first["steps"] == 4 and first["last_loss"] < first["first_loss"] and not first["resumed"]
    assert (tmp_path / "run" / "checkpoint" / "trainer_state.json").exists()
    more = Trainer(tiny_model, data, tmp_path / "run", TrainConfig(weights=(1, 1, 2), steps=6, lr=3e-3,
                                                                    eval_fraction=0.0, save_every=2))
    assert more.resumed and more.step == 4
    assert more.run()["steps"] == 6 and len(more.log) == 6
    planner = PLANNERS.build("hf", model_path=str(tmp_path / "run" / "final"), max_new_tokens="8")
    frame = np.zeros((24, 32, 3), dtype=np.uint8)
    assert planner.plan(frame, "put the bowl on the plate").raw  # it writes, whatever it writes
    more.eval_records = more.train_records[:2]  # the held-out evaluation: strict parse rate, clause agreement
    held = more.evaluate(tmp_path / "run" / "final")
    assert held["records"] == 2 and 0 <= held["strict_parse"] <= 1 and 0 <= held["clause_agreement"] <= 1


def test_lora_trains_adapters_only_resumes_and_merges_into_a_planner(tiny_model, data, tmp_path):
    import torch
    import transformers

    from bridgelang.planners import PLANNERS

    config = TrainConfig(weights=(1, 1, 2), steps=4, lr=1e-2, eval_fraction=0.0, save_every=2, lora=True)
    trainer = Trainer(tiny_model, data, tmp_path / "run", config)
    total = sum(p.numel() for p in trainer.model.parameters())
    first = trainer.run()
    assert first["lora"] and 0 < first["trainable_parameters"] < 0.5 * total
    assert first["last_loss"] < first["first_loss"]
    assert (tmp_path / "run" / "checkpoint" / "adapter_config.json").exists()  # the adapters, not the model
    more = Trainer(tiny_model, data, tmp_path / "run", TrainConfig(**{**config.__dict__, "steps": 6}))
    assert more.resumed and more.step == 4 and more.trainable == first["trainable_parameters"]
    assert more.run()["steps"] == 6
    with pytest.raises(ValueError, match="trained with lora=True"):
        Trainer(tiny_model, data, tmp_path / "run", TrainConfig(**{**config.__dict__, "steps": 8, "lora": False}))
    final = tmp_path / "run" / "final"
    merged = transformers.AutoModelForImageTextToText.from_pretrained(final, dtype=torch.float32).state_dict()
    base = transformers.AutoModelForImageTextToText.from_pretrained(tiny_model, dtype=torch.float32).state_dict()
    assert merged.keys() == base.keys() and any(not torch.equal(merged[k], base[k]) for k in base)
    planner = PLANNERS.build("hf", model_path=str(final), max_new_tokens="8")
    assert planner.plan(np.zeros((24, 32, 3), dtype=np.uint8), "put the bowl on the plate").raw


def test_bad_options_name_the_value():
    with pytest.raises(ValueError, match="weights must be three numbers"):
        TrainConfig(weights=(1, -1, 2))
    with pytest.raises(ValueError, match="need steps >= 1"):
        TrainConfig(steps=0)
    from bridgelang.cot.tiny import TinySize

    with pytest.raises(ValueError, match="multiple of 8"):
        TinySize(hidden=100, heads=4)


def test_rotary_sections_split_half_the_head_in_qwens_proportions():
    from bridgelang.cot.tiny import mrope_section

    assert mrope_section(128) == [16, 24, 24]  # Qwen2.5-VL's own
    for head_dim in (16, 32, 64):
        assert sum(mrope_section(head_dim)) == head_dim // 2 and min(mrope_section(head_dim)) > 0


def test_train_from_tiny_builds_a_tokenizer_of_the_data_and_trains(data, tmp_path, capsys):
    """``bridgelang train --model tiny``: a random-init model (labelled so) whose tokenizer knows
    the data's words, so a plan is a short sequence."""
    from bridgelang.cli import main
    from bridgelang.planners.hf import load_processor

    out = tmp_path / "run"
    assert main(["train", "--data", str(data), "--model", "tiny", "--out", str(out), "--steps", "3", "--lr", "3e-3",
                 "--eval-fraction", "0", "--tiny-hidden", "32", "--tiny-layers", "1", "--tiny-vocab", "400"]) == 0
    said = capsys.readouterr().out
    assert "tiny random-init Qwen2.5-VL (not pretrained)" in said and "3 steps" in said
    assert json.loads((out / "init" / "TINY.json").read_text())["size"]["hidden"] == 32
    tok = load_processor(out / "final").tokenizer
    text = json.loads((data / "records.jsonl").read_text().splitlines()[0])["text"]
    generic = tiny_qwen.tiny.build_tokenizer(["unrelated words only"] * 5, 400)
    assert len(tok(text)["input_ids"]) < len(generic(text)["input_ids"]) / 2


def test_qc_drops_join_the_training_set_only_when_asked(tmp_path):
    from bridgelang.cot.train import training_records

    rows = {"records.jsonl": [{"id": "b", "task": "t", "text": "x"}],
            "dropped.jsonl": [{"id": "a", "task": "t", "text": "y", "reasons": ["qc:subgoal_names_unlisted_object:box"]},
                              {"id": "c", "task": "t", "text": "z", "reasons": ["structure:TAG_COUNT"]},
                              {"id": "d", "task": "t", "text": "w", "reasons": ["qc:x", "structure:BAD_ITEM"]}]}
    for name, items in rows.items():
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in items))
    assert [r["id"] for r in training_records(tmp_path)] == ["b"]
    assert [r["id"] for r in training_records(tmp_path, with_qc_drops=True)] == ["a", "b"]
    (tmp_path / "records.jsonl").write_text("")
    with pytest.raises(ValueError, match="no kept records"):
        training_records(tmp_path)


def test_the_rate_warms_up_then_decays_to_zero_by_the_step_alone():
    from bridgelang.cot.train import learning_rate

    config = TrainConfig(steps=100, lr=1e-3)
    rates = [learning_rate(s, config) for s in range(100)]
    assert rates[0] < rates[4] == pytest.approx(1e-3) and max(rates) == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(rates[4:], rates[5:])) and rates[-1] < 2e-5
