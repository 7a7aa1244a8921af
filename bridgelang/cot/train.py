"""``bridgelang train``: prompt-based instruction fine-tuning of the planner on Bridge-CoT.

The shared prompt, the image and the task go in through the model's chat template; the loss is
only on the teacher's three-part text (and the end-of-turn token), each token weighted by the
section it lies in: objects : relations : subgoals, 1:1:2 by default (the paper's Table 4 best).
Weights come from the character spans of the tags, mapped onto tokens by the tokenizer's
offsets; tokens outside the three sections weigh 1. With every weight 1 the loss is the plain
mean cross-entropy over the text's tokens (a test checks it against transformers' own).

AdamW with transformers.Trainer's defaults: gradients clipped to norm 1, linear warm-up over
5% of the steps, then linear decay. Checkpoints (``save_pretrained`` model + processor, optimizer and step) go to ``<out>/checkpoint``
every ``save_every`` steps and at the end, ``--resume`` continues from one, and ``<out>/final``
loads back through the ``hf`` planner by path. LoRA (``--lora``) needs ``peft``. A held-out split
is evaluated at the end: the fraction of generated outputs the strict parser accepts (the paper's
"format-consistent planner") and the clause agreement with the teacher.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelang.cot.build import DROPPED, RECORDS, read_jsonl
from bridgelang.extras import require
from bridgelang.planners.hf import HFPlanner, load_processor
from bridgelang.text.clean import clean_plan
from bridgelang.text.plan import PlanError, parse_strict
from bridgelang.text.prompt import DEFAULT_PROMPT

SECTIONS = ("objects", "relations", "subgoals")


@dataclass(frozen=True)
class TrainConfig:
    weights: tuple[float, float, float] = (1.0, 1.0, 2.0)  # objects, relations, subgoals
    steps: int = 100
    lr: float = 1e-4
    seed: int = 0
    eval_fraction: float = 0.1
    save_every: int = 50
    max_new_tokens: int = 128
    lora: bool = False
    with_qc_drops: bool = False  # also the records only QC dropped (see training_records)

    def __post_init__(self):
        if len(self.weights) != 3 or any(not math.isfinite(w) or w < 0 for w in self.weights):
            raise ValueError(f"weights must be three numbers >= 0 (objects:relations:subgoals), got {self.weights!r}")
        if self.steps < 1 or self.lr <= 0 or not 0 <= self.eval_fraction < 1:
            raise ValueError(f"need steps >= 1, lr > 0 and 0 <= eval_fraction < 1, got {self.steps}, {self.lr}, "
                             f"{self.eval_fraction}")


MAX_GRAD_NORM = 1.0  # transformers.Trainer's defaults: clipped gradients, warm-up then linear decay
WARMUP_FRACTION = 0.05


def learning_rate(step: int, config: TrainConfig) -> float:
    """The rate of step ``step`` (0-based): linear warm-up, then linear decay to 0 at the last
    step. A function of the step alone, so a resumed run continues the same schedule."""
    warmup = max(1, round(WARMUP_FRACTION * config.steps))
    if step < warmup:
        return config.lr * (step + 1) / warmup
    return config.lr * max(0.0, (config.steps - step) / max(1, config.steps - warmup))


def parse_weights(spec: str) -> tuple[float, float, float]:
    """``"1:1:2"`` -> (1.0, 1.0, 2.0)."""
    parts = spec.split(":")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ValueError(f"--weights must be objects:relations:subgoals, e.g. 1:1:2, got {spec!r}")
    return values  # type: ignore[return-value]


def section_spans(text: str) -> list[tuple[int, int, int]]:
    """(start, end, section index) of each tagged section, tags included."""
    spans = []
    for i, name in enumerate(SECTIONS):
        m = re.search(rf"<{name}>.*?</{name}>", text, re.S)
        if m:
            spans.append((m.start(), m.end(), i))
    return spans


def token_weights(text: str, offsets: list[tuple[int, int]], weights) -> list[float]:
    """A weight per token of ``text``: its section's, by where the token starts."""
    spans = section_spans(text)
    out = []
    for start, end in offsets:
        section = next((i for a, b, i in spans if a <= start < b), None)
        out.append(float(weights[section]) if section is not None else 1.0)
    return out


def split_records(records: list[dict], fraction: float, seed: int) -> tuple[list[dict], list[dict]]:
    """(train, held out), by a seeded hash of each record's id: stable as records are added."""
    def held(r):
        h = hashlib.sha256(f"{seed}|{r['id']}".encode()).digest()
        return int.from_bytes(h[:4], "big") / 2**32 < fraction
    return [r for r in records if not held(r)], [r for r in records if held(r)]


def training_records(data: str | Path, with_qc_drops: bool = False) -> list[dict]:
    """The build's kept records; with ``with_qc_drops`` also the drops whose every reason is QC's
    (the strict parser accepted them: a teacher whose subgoals name things by other words than its
    objects list, say). QC drops whole tasks when a teacher is consistently inconsistent; training
    on them is the trainer's choice, and its summary says which set it was."""
    records = read_jsonl(Path(data) / RECORDS)
    if with_qc_drops:
        records += [r for r in read_jsonl(Path(data) / DROPPED) if r["reasons"] and all(x.startswith("qc:") for x in r["reasons"])]
    if not records:
        raise ValueError(f"{data}: {RECORDS} holds no kept records to train on")
    return sorted(records, key=lambda r: r["id"])


class Example:
    """One record as model inputs: prompt and text tokens, labels only on the text, weights."""

    def __init__(self, processor, record: dict, weights, eos_id: int):
        import torch
        from PIL import Image

        image = Image.open(record["image"]).convert("RGB")
        prompt = processor.apply_chat_template(DEFAULT_PROMPT.messages(record["task"], with_image=True),
                                               add_generation_prompt=True, tokenize=False)
        inputs = processor(text=[prompt], images=[image], return_tensors="pt", return_mm_token_type_ids=True)
        text = processor.tokenizer(record["text"], add_special_tokens=False, return_offsets_mapping=True)
        ids = list(text["input_ids"]) + [eos_id]
        w = token_weights(record["text"], list(text["offset_mapping"]), weights) + [1.0]
        n_prompt = inputs["input_ids"].shape[1]
        self.inputs = {k: v for k, v in inputs.items()}
        extra = torch.tensor([ids])
        self.inputs["input_ids"] = torch.cat([inputs["input_ids"], extra], dim=1)
        self.inputs["attention_mask"] = torch.ones_like(self.inputs["input_ids"])
        if "mm_token_type_ids" in inputs:
            self.inputs["mm_token_type_ids"] = torch.cat([inputs["mm_token_type_ids"], torch.zeros_like(extra)], dim=1)
        self.labels = torch.cat([torch.full((1, n_prompt), -100), extra], dim=1)
        self.weights = torch.cat([torch.zeros(n_prompt), torch.tensor(w)]).unsqueeze(0)


def weighted_loss(model, example: Example):
    """Sum of token weight x cross-entropy over the text's tokens, over the sum of the weights."""
    import torch.nn.functional as F

    logits = model(**example.inputs).logits[:, :-1].float()
    labels, weights = example.labels[:, 1:], example.weights[:, 1:]
    ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1), ignore_index=-100, reduction="none")
    mask = (labels.reshape(-1) != -100).float()
    w = weights.reshape(-1) * mask
    return (ce * w).sum() / w.sum().clamp_min(1e-12)


class Trainer:
    def __init__(self, model_path: str | Path, data: str | Path, out: str | Path, config: TrainConfig = TrainConfig()):
        torch = require("torch")
        transformers = require("transformers")
        self.config, self.out = config, Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        records = training_records(data, config.with_qc_drops)
        self.train_records, self.eval_records = split_records(records, config.eval_fraction, config.seed)
        self.checkpoint = self.out / "checkpoint"
        self.resumed = (self.checkpoint / "trainer_state.json").exists()
        state = json.loads((self.checkpoint / "trainer_state.json").read_text()) if self.resumed else None
        if state is not None and bool(state["config"].get("lora")) != config.lora:
            raise ValueError(f"{self.checkpoint} was trained with lora={bool(state['config'].get('lora'))}; "
                             f"resuming it with lora={config.lora} would train another model")
        source = self.checkpoint if self.resumed else Path(model_path)
        self.processor = load_processor(source)
        # a LoRA checkpoint holds the adapters only: the base comes from model_path, always
        base = Path(model_path) if config.lora else source
        self.model = transformers.AutoModelForImageTextToText.from_pretrained(base, dtype=torch.float32)
        if config.lora:
            peft = require("peft", extra="train")
            if self.resumed:
                self.model = peft.PeftModel.from_pretrained(self.model, self.checkpoint, is_trainable=True)
            else:
                self.model = peft.get_peft_model(self.model, peft.LoraConfig(r=8, lora_alpha=16, target_modules="all-linear"))
        self.trainable = sum(p.numel() for p in self.model.parameters() if p.requires_grad)
        self.eos_id = self.processor.tokenizer.convert_tokens_to_ids("<|im_end|>")
        self.optimizer = torch.optim.AdamW([p for p in self.model.parameters() if p.requires_grad], lr=config.lr)
        self.step, self.log = 0, []
        if state is not None:
            self.step, self.log = state["step"], state["log"]
            self.optimizer.load_state_dict(torch.load(self.checkpoint / "optimizer.pt"))
        torch.manual_seed(config.seed + self.step)

    def run(self, progress=None) -> dict:
        import torch

        examples = [Example(self.processor, r, self.config.weights, self.eos_id) for r in self.train_records]
        order = random.Random(self.config.seed)
        sequence = [i for _ in range(self.config.steps // max(1, len(examples)) + 2)
                    for i in order.sample(range(len(examples)), len(examples))]
        self.model.train()
        start = time.perf_counter()
        while self.step < self.config.steps:
            example = examples[sequence[self.step]]
            loss = weighted_loss(self.model, example)
            self.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), MAX_GRAD_NORM)
            for group in self.optimizer.param_groups:
                group["lr"] = learning_rate(self.step, self.config)
            self.optimizer.step()
            self.step += 1
            value = float(loss.detach())
            self.log.append({"step": self.step, "loss": round(value, 5)})
            if progress is not None:
                progress.set_postfix(loss=f"{value:.3f}")
                progress.update(1)
            if self.step % self.config.save_every == 0:
                self.save(self.checkpoint)
        self.save(self.checkpoint)
        final = self.out / "final"
        (self.model.merge_and_unload() if self.config.lora else self.model).save_pretrained(final)
        self.processor.save_pretrained(final)
        summary = {"steps": self.step, "train_records": len(self.train_records), "eval_records": len(self.eval_records),
                   "weights": list(self.config.weights), "lora": self.config.lora,
                   "trainable_parameters": self.trainable,
                   "records_used": "kept + QC drops" if self.config.with_qc_drops else "kept", "train_s": round(time.perf_counter() - start, 1),
                   "first_loss": self.log[0]["loss"], "last_loss": self.log[-1]["loss"], "resumed": self.resumed,
                   "eval": self.evaluate(final) if self.eval_records else None}
        (self.out / "train_summary.json").write_text(json.dumps({**summary, "log": self.log}, indent=1) + "\n")
        return summary

    def save(self, where: Path) -> None:
        import torch

        where.mkdir(parents=True, exist_ok=True)
        self.model.save_pretrained(where)
        self.processor.save_pretrained(where)
        torch.save(self.optimizer.state_dict(), where / "optimizer.pt")
        (where / "trainer_state.json").write_text(json.dumps({"step": self.step, "log": self.log,
                                                              "config": self.config.__dict__}, default=list) + "\n")

    def evaluate(self, model_dir: Path) -> dict:
        """The trained model as the ``hf`` planner on the held-out records."""
        from PIL import Image

        planner = HFPlanner(model_path=str(model_dir), max_new_tokens=self.config.max_new_tokens)
        strict, agreement = 0, []
        for r in self.eval_records:
            raw = planner.generate(np.asarray(Image.open(r["image"]).convert("RGB")), r["task"])[0]
            try:
                mine = set(clean_plan(parse_strict(raw.strip())).split("; "))
                strict += 1
            except PlanError:
                mine = set()
            teacher = set(clean_plan(parse_strict(r["text"].strip())).split("; "))
            agreement.append(len(mine & teacher) / len(teacher) if teacher else 0.0)
        return {"records": len(self.eval_records), "strict_parse": strict / len(self.eval_records),
                "clause_agreement": sum(agreement) / len(agreement)}
