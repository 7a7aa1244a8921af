"""The ``learned-state`` checkpoint folder: ``model.pt`` and ``checkpoint.json``.

Loading checks what the weights claim to be: the file's sha256 against the one recorded at
training, and the recorded model config against the network it builds (every tensor's name
and shape), so a swapped or truncated file is refused with what differs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

DEFAULT = Path(__file__).resolve().parent / "checkpoint"
# the shipped checkpoints by name (``--policy-option checkpoint=recovery``); any other value is a path
NAMED = {"shipped": DEFAULT, "recovery": DEFAULT.parent / "checkpoint-recovery",
         "recovery2": DEFAULT.parent / "checkpoint-recovery2",  # a second DAgger round, on ``recovery``'s states
         "recovery3": DEFAULT.parent / "checkpoint-recovery3",  # a third, on ``recovery2``'s
         # the positive controls of the language instrument (docs/learned-state.md)
         "token-reader": DEFAULT.parent / "checkpoint-token-reader", "plan-trained": DEFAULT.parent / "checkpoint-plan-trained",
         "subgoal-segments": DEFAULT.parent / "checkpoint-subgoal-segments",
         "subgoal-finetuned": DEFAULT.parent / "checkpoint-subgoal-finetuned"}
WEIGHTS, META = "model.pt", "checkpoint.json"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, altered, or does not fit the network it names."""


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_checkpoint(out: Path, net, meta: dict) -> None:
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.detach().clone() for k, v in net.state_dict().items()}, out / WEIGHTS)
    meta = {**meta, "weights_sha256": sha256(out / WEIGHTS), "weights_bytes": (out / WEIGHTS).stat().st_size}
    (out / META).write_text(json.dumps(meta, indent=1))


def load_checkpoint(path: Path = DEFAULT):
    """(network in eval mode, meta) from a checkpoint folder, verified."""
    import torch

    from bridgelang.policies.learned.model import ModelConfig, StatePolicyNet

    path = Path(path)
    if not (path / META).exists() or not (path / WEIGHTS).exists():
        raise CheckpointError(f"{path} is not a learned-state checkpoint (needs {META} and {WEIGHTS}); build one with "
                              "`bridgelang train-policy`")
    meta = json.loads((path / META).read_text())
    digest = sha256(path / WEIGHTS)
    if digest != meta.get("weights_sha256"):
        raise CheckpointError(f"{path / WEIGHTS} has sha256 {digest[:16]}..., the checkpoint recorded "
                              f"{str(meta.get('weights_sha256'))[:16]}...: the weights were changed or truncated")
    try:
        cfg = ModelConfig(**meta["model"])
    except TypeError as exc:
        raise CheckpointError(f"{path / META}: its model config does not fit this code's ModelConfig: {exc}") from None
    net = StatePolicyNet(cfg)
    state = torch.load(path / WEIGHTS, map_location="cpu", weights_only=True)
    want = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in state.items()}
    if want != got:
        diff = sorted(set(want.items()) ^ set(got.items()))[:4]
        raise CheckpointError(f"{path / WEIGHTS} does not fit the network its config builds: {diff}")
    net.load_state_dict(state)
    return net.eval(), meta
