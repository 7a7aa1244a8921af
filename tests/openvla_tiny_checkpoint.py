"""A tiny checkpoint of OpenVLA's own classes, random weights, built offline.

Run with the OpenVLA venv's python (``make openvla-venv``: transformers 4.40.1, tokenizers 0.19.1,
timm 0.9.16), never the project's main venv::

    .venv-openvla/bin/python tests/openvla_tiny_checkpoint.py THIRD_PARTY_DIR OUT_DIR

``build(third_party_dir, out_dir)`` imports ``OpenVLAForActionPrediction``, ``PrismaticProcessor``
and ``PrismaticImageProcessor`` from ``THIRD_PARTY_DIR/openvla/prismatic_hf`` (OpenVLA's unmodified
Hugging Face code) and writes a checkpoint folder laid out as OpenVLA's released ones are:

- ``config.json``: ``OpenVLAConfig`` of the fused dino-siglip layout (``dinosiglip-vit-so-224px``,
  ``no-align+fused-gelu-mlp``, ``resize-naive``) with ``auto_map``, so that
  ``AutoModelForVision2Seq.from_pretrained(dir, trust_remote_code=True)`` loads it. Only its sizes
  are small: the two featurizers are timm's ``vit_tiny_patch16_224`` (``timm_model_ids`` and
  ``image_sizes`` override the values the backbone id derives; created with ``pretrained=False``,
  as OpenVLA's code always does), the Llama-2 text model has 2 layers, 64 wide, Llama-2's vocabulary
  of 32,000 ids plus ``<PAD>``, padded to 32,064;
- the weights: random (``torch.manual_seed(seed)``, OpenVLA's own ``_init_weights`` with
  ``initializer_range`` 0.1 rather than Llama's 0.02, so that the tiny model's action follows the image), except the
  language-model head, whose rows outside the 256 action ids (the last 256 ids below 32,000) are
  zeroed: with a random head nearly every greedy token falls outside them; this way the model
  emits action tokens and its action depends on the image. ``bridgelang_random_weights: true``
  and the folder's name say so, and ``openvla-local`` labels such a checkpoint's records;
- the processor: OpenVLA's image processor with the constants OpenVLA's checkpoints carry
  (``resize-naive``, 224 px, bicubic, DINOv2's ImageNet mean/std and SigLIP's 0.5), taken from
  timm's pretrained configs of the backbones OpenVLA's configuration file names for
  ``dinosiglip-vit-so-224px``, and a Llama-2-layout tokenizer built here with ``tokenizers``
  (byte-fallback BPE, ``<unk>``/``<s>``/``</s>`` = 0/1/2, the 256 byte tokens, ``"▁"`` = 29871,
  ``<PAD>`` = 32000 added);
- ``dataset_statistics.json`` (and ``norm_stats`` in the config): the four LIBERO suites'
  ``*_no_noops`` keys with plausible q01/q99/mask statistics;
- OpenVLA's three ``*_prismatic.py`` files copied beside the weights, which is how a
  ``trust_remote_code`` checkpoint carries its code. The folder is a test's tmp dir, never the repository.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

NAME = "openvla-tiny-random-weights"
KEYS = ("libero_spatial_no_noops", "libero_object_no_noops", "libero_goal_no_noops", "libero_10_no_noops")
VOCAB, PAD_ID, SPACE_ID, N_BINS, PAD_TO = 32000, 32000, 29871, 256, 64
BACKBONE = "dinosiglip-vit-so-224px"
# OpenVLA's _init_weights draws every linear and embedding weight from N(0, initializer_range); at Llama's 0.02
# this tiny model gives openvla-local's self-check pair (a noise image, and it with its top half inverted) one
# action; at 0.1 the pair, and other images, get different actions
INIT_STD = 0.1
TINY_TIMM = ["vit_tiny_patch16_224", "vit_tiny_patch16_224"]
CODE = ("configuration_prismatic.py", "modeling_prismatic.py", "processing_prismatic.py")
# what openvla/openvla-7b's preprocessor_config.json holds; the builder derives them and checks
PUBLISHED = {"means": [[0.485, 0.456, 0.406], [0.5, 0.5, 0.5]], "stds": [[0.229, 0.224, 0.225], [0.5, 0.5, 0.5]],
             "interpolations": ["bicubic", "bicubic"]}


def openvla_code(third_party_dir: Path) -> Path:
    code = Path(third_party_dir) / "openvla" / "prismatic_hf"
    missing = [f for f in CODE if not (code / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{code} lacks {missing}: pass the folder holding openvla/prismatic_hf/")
    return code


def llama2_layout_tokenizer():
    """A tokenizer with Llama-2's layout and ids that matter to OpenVLA, built offline: the
    specials and byte tokens first, ``"▁"`` at 29871 followed by the printable ASCII characters,
    letter pairs (with merges) and single CJK/Hangul characters filling the other ids, as rare
    characters fill Llama-2's last ids (the action tokens)."""
    from tokenizers import Tokenizer, decoders, normalizers, processors
    from tokenizers.models import BPE

    vocab = {"<unk>": 0, "<s>": 1, "</s>": 2}
    vocab.update({f"<0x{b:02X}>": 3 + b for b in range(256)})
    singles = ["▁"] + [chr(c) for c in range(33, 127)]
    letters = "▁abcdefghijklmnopqrstuvwxyz"
    pairs = [a + b for a in letters for b in letters if a + b not in singles]
    fill = (chr(c) for c in [*range(0x4E00, 0xA000), *range(0xAC00, 0xD7A4)])
    for i, tok in enumerate(singles):
        vocab[tok] = SPACE_ID + i
    free = [i for i in range(259, VOCAB) if not SPACE_ID <= i < SPACE_ID + len(singles)]
    for i, tok in zip(free, [*pairs, *fill]):
        vocab[tok] = i
    assert len(vocab) == VOCAB and vocab["▁"] == SPACE_ID
    merges = [(a, b) for a in letters for b in letters if a + b in vocab and a + b not in singles]
    tok = Tokenizer(BPE(vocab=vocab, merges=merges, unk_token="<unk>", fuse_unk=True, byte_fallback=True))
    tok.normalizer = normalizers.Sequence([normalizers.Prepend("▁"), normalizers.Replace(" ", "▁")])
    tok.decoder = decoders.Sequence([decoders.Replace("▁", " "), decoders.ByteFallback(), decoders.Fuse(),
                                     decoders.Strip(" ", 1, 0)])
    tok.post_processor = processors.TemplateProcessing(single="<s> $A", pair="<s> $A <s> $B",
                                                       special_tokens=[("<s>", 1)])
    from transformers import LlamaTokenizerFast

    fast = LlamaTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>", unk_token="<unk>",
                              add_bos_token=True, add_eos_token=False, padding_side="right", model_max_length=2048)
    fast.add_special_tokens({"pad_token": "<PAD>"})
    assert fast.pad_token_id == PAD_ID, fast.pad_token_id
    return fast


def image_processor_constants(backbone_ids: list[str]) -> dict:
    """Mean, std and interpolation of each backbone, from timm's pretrained configs (how Prismatic
    builds its transforms: timm's data config of each featurizer)."""
    import timm

    cfgs = [timm.models.get_pretrained_cfg(i, allow_unregistered=False) for i in backbone_ids]
    out = {"means": [list(c.mean) for c in cfgs], "stds": [list(c.std) for c in cfgs],
           "interpolations": [c.interpolation for c in cfgs]}
    assert out == PUBLISHED, (out, PUBLISHED)
    return out


def libero_stats() -> dict:
    """Plausible LIBERO statistics (the shape OpenVLA's dataset_statistics.json has): deltas of
    about +-0.9 in position, +-0.2 in rotation, the gripper in [0, 1] and not normalised."""
    stats = {}
    for i, key in enumerate(KEYS):
        s = 0.05 * i
        q01 = [-0.75 - s, -0.8 + s, -0.9, -0.1 - s, -0.15, -0.2 + s, 0.0]
        q99 = [0.9 - s, 0.85, 0.93 + s, 0.15, 0.17 + s, 0.3 - s, 1.0]
        stats[key] = {
            "action": {"mean": [(a + b) / 2 for a, b in zip(q01, q99)], "std": [(b - a) / 4 for a, b in zip(q01, q99)],
                       "min": [a - 0.1 for a in q01[:6]] + [0.0], "max": [b + 0.1 for b in q99[:6]] + [1.0],
                       "q01": q01, "q99": q99, "mask": [True] * 6 + [False]},
            "proprio": {k: [0.0] * 7 for k in ("mean", "std", "min", "max", "q01", "q99")},
            "num_transitions": 50000 + 1000 * i, "num_trajectories": 400 + 10 * i,
        }
    return stats


def build(third_party_dir, out_dir, *, seed: int = 0) -> Path:
    """Write the checkpoint into ``out_dir/openvla-tiny-random-weights`` (a tmp dir); return it."""
    import torch

    code = openvla_code(Path(third_party_dir))
    sys.path.insert(0, str(code.parent))
    try:
        from prismatic_hf.configuration_prismatic import VISION_BACKBONE_TO_TIMM_ID, OpenVLAConfig
        from prismatic_hf.modeling_prismatic import OpenVLAForActionPrediction
        from prismatic_hf.processing_prismatic import PrismaticImageProcessor, PrismaticProcessor
    finally:
        sys.path.remove(str(code.parent))
    out = Path(out_dir) / NAME
    out.mkdir(parents=True, exist_ok=True)
    stats = libero_stats()
    text = {"vocab_size": VOCAB + PAD_TO, "hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2,
            "num_attention_heads": 4, "num_key_value_heads": 4, "max_position_embeddings": 2048,
            "pad_token_id": PAD_ID, "torch_dtype": "float32"}
    config = OpenVLAConfig(
        norm_stats=stats, n_action_bins=N_BINS, vision_backbone_id=BACKBONE, llm_backbone_id="llama2-7b-pure",
        arch_specifier="no-align+fused-gelu-mlp", use_fused_vision_backbone=True, image_resize_strategy="resize-naive",
        text_config=text, llm_max_length=2048, pad_token_id=PAD_ID, pad_to_multiple_of=PAD_TO,
        timm_model_ids=TINY_TIMM, timm_override_act_layers=[None, None], image_sizes=[224, 224],
        torch_dtype="float32", initializer_range=INIT_STD, bridgelang_random_weights=True,
        bridgelang_note=f"OpenVLA's own model code (openvla/openvla prismatic_hf) with random weights, seed {seed}, "
                        f"{'x'.join(TINY_TIMM)} featurizers and a 2-layer 64-wide Llama: a test checkpoint, not a "
                        "trained model",
    )
    torch.manual_seed(seed)
    model = OpenVLAForActionPrediction(config)
    with torch.no_grad():  # only the action ids can win the greedy choice
        head = model.language_model.lm_head.weight
        head[: VOCAB - N_BINS].zero_()
        head[VOCAB:].zero_()
    model.save_pretrained(out, safe_serialization=True)
    cfg = json.loads((out / "config.json").read_text())
    cfg["auto_map"] = {"AutoConfig": "configuration_prismatic.OpenVLAConfig",
                       "AutoModelForVision2Seq": "modeling_prismatic.OpenVLAForActionPrediction"}
    (out / "config.json").write_text(json.dumps(cfg, indent=2))

    images = PrismaticImageProcessor(use_fused_vision_backbone=True, image_resize_strategy="resize-naive",
                                     input_sizes=[(3, 224, 224), (3, 224, 224)],
                                     **image_processor_constants(VISION_BACKBONE_TO_TIMM_ID[BACKBONE]))
    PrismaticProcessor(images, llama2_layout_tokenizer()).save_pretrained(out)
    pre = json.loads((out / "preprocessor_config.json").read_text())
    pre["auto_map"] = {"AutoImageProcessor": "processing_prismatic.PrismaticImageProcessor",
                       "AutoProcessor": "processing_prismatic.PrismaticProcessor"}
    pre["image_processor_type"] = "PrismaticImageProcessor"
    (out / "preprocessor_config.json").write_text(json.dumps(pre, indent=2))
    processor = {"auto_map": {"AutoProcessor": "processing_prismatic.PrismaticProcessor"},
                 "processor_class": "PrismaticProcessor"}
    (out / "processor_config.json").write_text(json.dumps(processor, indent=2))
    tok = json.loads((out / "tokenizer_config.json").read_text())
    tok["auto_map"] = {"AutoProcessor": "processing_prismatic.PrismaticProcessor"}
    (out / "tokenizer_config.json").write_text(json.dumps(tok, indent=2))
    (out / "dataset_statistics.json").write_text(json.dumps(stats, indent=2))
    for f in CODE:
        shutil.copyfile(code / f, out / f)
    return out


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: python tests/openvla_tiny_checkpoint.py THIRD_PARTY_DIR OUT_DIR")
    print(build(sys.argv[1], sys.argv[2]))
