"""A stand-in Qwen2.5-VL built offline: random weights, a tokenizer trained here.

Not a real planner: it writes nonsense by construction. It exists so the ``hf`` and
``openai`` planner paths run end to end through real transformers code: chat template,
image processor, image tokens, generation. ``bridgelang/cot/tiny.py`` builds it; this corpus
is a few lines of the project's own format.
"""

from __future__ import annotations

from pathlib import Path

from bridgelang.cot import tiny

CORPUS = [
    "<objects> black_bowl:black:1 plate:gray:1 ramekin:gray:1 </objects>",
    "<relations> black_bowl:near:plate black_bowl:left_of:ramekin </relations>",
    "<subgoals> 1:grasp black_bowl 2:place black_bowl on plate 3:open top drawer </subgoals>",
    "You are a robot task planner. Look at the image and the task. Answer with exactly three fields.",
    "pick up the black bowl between the plate and the ramekin and place it on the plate",
    "put the wine bottle on top of the cabinet; turn on the stove; push the plate",
]


def build(path: str | Path, seed: int = 0) -> Path:
    """Write a tiny Qwen2.5-VL (model, tokenizer, image processor, chat template) to ``path``."""
    return tiny.build(path, CORPUS * 20, tiny.TinySize(hidden=64, layers=2, heads=4, vocab=600), seed=seed)
