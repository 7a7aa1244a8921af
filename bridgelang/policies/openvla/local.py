"""``openvla-local``: an OpenVLA checkpoint loaded in this process (a GPU machine's own venv).

Loading is OpenVLA's: ``AutoProcessor`` and ``AutoModelForVision2Seq`` from the checkpoint
folder, whose ``auto_map`` names its own model code (``modeling_prismatic.py``), so
``trust_remote_code`` is needed; it is passed only when asked for (``trust_remote_code=true``:
that code runs with this user's rights). ``dataset_statistics.json`` beside the weights holds
the un-normalisation statistics (``norm_stats``). Each action is
``predict_action(**processor(prompt, image), unnorm_key=..., do_sample=False)``.

On load, a self-check: two different images must give different actions. With transformers
4.50 or newer OpenVLA's model code silently drops the image (openvla/openvla issue 346: the
patch embeddings never reach the language model), so the model answers the instruction alone;
such a model is refused with that explanation instead of producing a benchmark of a blind
policy. OpenVLA's pins are transformers 4.40.1, tokenizers 0.19.1, timm 0.9.10-0.9.16.

A checkpoint that runs OpenVLA's own code (its ``auto_map`` names ``modeling_prismatic``) is
refused before loading under any other transformers than 4.40 (``make openvla-venv`` builds a venv
with the pins): 4.57 fails loading it (``_supports_sdpa``), 5.x importing ``PaddingStrategy``.
Two of OpenVLA's own rules are kept, and one of its bugs worked around:
- the prompt: ``deploy.py``'s v01 prompt (its system prompt, ``USER: ... ASSISTANT:``) when the
  checkpoint's path contains "v01", as ``deploy.py`` decides; else ``In: ...?\nOut:``;
- ``predict_action`` appends the empty token 29871 to ``input_ids`` but not to the attention mask,
  which crashes eager attention (``The size of tensor a (N+1) must match ... (N)``; sdpa hides
  it): the ids are given here already ending in 29871 with the mask extended by one, so
  ``predict_action`` appends nothing and every attention implementation sees the same sequence;
- a checkpoint whose config says ``bridgelang_random_weights`` (the tests' tiny checkpoint of
  OpenVLA's real classes) is labelled a stand-in, its description saying real code, random weights.

Served by ``bridgelang serve-policy openvla-local --policy-option path=CKPT --trust-remote-code``
(``act_batch``: the image arrives preprocessed by the client, as with ``deploy.py``), or used
in-process by the bench (``act``: this process preprocesses like the ``openvla`` client).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bridgelang.core.errors import BackendUnavailable
from bridgelang.envs.protocol import base_suite
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo
from bridgelang.policies.actions import check_action, openvla_gripper_to_env
from bridgelang.policies.openvla.client import CAMERA
from bridgelang.policies.openvla.preprocess import openvla_image

PROMPT = "In: What action should the robot take to {instruction}?\nOut:"
# deploy.py's SYSTEM_PROMPT and its prompt for checkpoints whose path contains "v01"
SYSTEM_PROMPT = ("A chat between a curious user and an artificial intelligence assistant. "
                 "The assistant gives helpful, detailed, and polite answers to the user's questions.")
V01_PROMPT = SYSTEM_PROMPT + " USER: What action should the robot take to {instruction}? ASSISTANT:"
EMPTY_TOKEN = 29871  # Llama-2's "▁", which predict_action appends after "Out:" / "ASSISTANT:"
OPENVLA_PINS = "transformers==4.40.1 tokenizers==0.19.1 timm==0.9.16"
OPENVLA_TIMM = {"0.9.10", "0.9.11", "0.9.12", "0.9.16"}  # the versions modeling_prismatic.py accepts
BLIND_MODEL = ("the model gives the same action for two different images: it ignores the image. OpenVLA's "
               "model code does this silently on transformers >= 4.50 (openvla/openvla issue 346); install "
               "OpenVLA's pins (transformers==4.40.1 tokenizers==0.19.1 timm==0.9.16) in the model's venv")


def openvla_prompt(instruction: str, path: str | Path = "") -> str:
    """OpenVLA's prompt (deploy.py's ``get_openvla_prompt``): the v01 form when the checkpoint's
    path contains "v01"."""
    return (V01_PROMPT if "v01" in str(path) else PROMPT).format(instruction=instruction.lower())


def runs_openvla_code(config: dict) -> bool:
    """Whether a checkpoint's ``auto_map`` loads OpenVLA's own model code (``modeling_prismatic``)."""
    return any(str(ref).split(".")[0].endswith("modeling_prismatic") for ref in (config.get("auto_map") or {}).values())


def check_openvla_pins(path: Path) -> None:
    """Refuse, before loading, a transformers that OpenVLA's own code cannot run under."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    import transformers

    version = transformers.__version__
    if version.split(".")[:2] == ["4", "40"]:
        try:
            timm = installed("timm")
        except PackageNotFoundError:
            timm = "none"
        if timm in OPENVLA_TIMM:
            return
        raise BackendUnavailable(f"{path} runs OpenVLA's own model code (modeling_prismatic.py), which accepts timm "
                                 f"{', '.join(sorted(OPENVLA_TIMM))} only; this venv has timm {timm}. OpenVLA's pins: "
                                 f"{OPENVLA_PINS} (`make openvla-venv` builds .venv-openvla)")
    raise BackendUnavailable(
        f"{path} runs OpenVLA's own model code (modeling_prismatic.py), which needs OpenVLA's pins {OPENVLA_PINS}; "
        f"this venv has transformers {version} (4.57 fails loading it: no _supports_sdpa; 5.x fails importing "
        "PaddingStrategy; from 4.50 on, where it loads, it ignores the image: openvla/openvla issue 346). Run it "
        "from a venv with those pins: `make openvla-venv` builds .venv-openvla")


def pick_unnorm_key(norm_stats: dict, suite: str) -> str | None:
    """OpenVLA's rule (run_libero_eval.py): the suite's name, else ``{suite}_no_noops``."""
    if not norm_stats:
        return None
    if not suite:
        return next(iter(norm_stats)) if len(norm_stats) == 1 else None
    key = base_suite(suite)
    if key not in norm_stats and f"{key}_no_noops" in norm_stats:
        key = f"{key}_no_noops"
    if key not in norm_stats:
        raise ValueError(f"un-normalisation key {key!r} not in the checkpoint's norm_stats {sorted(norm_stats)}; "
                         "pass --policy-option unnorm_key=KEY")
    return key


def model_class(path: Path):
    """``AutoModelForVision2Seq`` where transformers still has it (OpenVLA's 4.40.1); on
    transformers 5, which dropped that auto class, the class the checkpoint's ``auto_map`` names
    for it, loaded from the checkpoint's own code."""
    try:
        from transformers import AutoModelForVision2Seq

        return AutoModelForVision2Seq
    except ImportError:
        pass
    from transformers.dynamic_module_utils import get_class_from_dynamic_module

    auto_map = json.loads((path / "config.json").read_text()).get("auto_map", {})
    ref = auto_map.get("AutoModelForVision2Seq") or auto_map.get("AutoModelForImageTextToText")
    if not ref:
        raise BackendUnavailable(f"{path}/config.json has no auto_map entry for AutoModelForVision2Seq: "
                                 "not an OpenVLA checkpoint folder")
    return get_class_from_dynamic_module(ref, str(path))


def with_empty_token(inputs):
    """The processor's inputs ending in the empty token 29871, the attention mask extended with
    it: what ``predict_action`` means to run (it appends the token to ``input_ids`` alone)."""
    import torch

    ids, mask = inputs["input_ids"], inputs.get("attention_mask")
    if bool(torch.all(ids[:, -1] == EMPTY_TOKEN)):
        return inputs
    inputs["input_ids"] = torch.cat([ids, torch.full((ids.shape[0], 1), EMPTY_TOKEN, dtype=ids.dtype)], dim=1)
    if mask is not None:
        inputs["attention_mask"] = torch.cat([mask, torch.ones((mask.shape[0], 1), dtype=mask.dtype)], dim=1)
    return inputs


@dataclass(frozen=True)
class OpenVLALocalOptions:
    path: str = option(help="the checkpoint folder (config.json, the weights, its model code)")
    trust_remote_code: bool = option(False, help="let the checkpoint's own model code run (it needs it)")
    device: str = option("auto", help="auto (cuda:0 if there is one), cpu, cuda:N")
    dtype: str = option("bfloat16", help="torch dtype of the weights")
    unnorm_key: str = option("", help="pin the un-normalisation key (default: picked by suite)")
    center_crop: bool = option(True, help="centre crop of area 0.9, for image_aug checkpoints")
    attn_implementation: str = option("", help="transformers' attn_implementation (e.g. flash_attention_2)")
    self_check: bool = option(True, help="refuse a model that gives one action for two different images")

    def __post_init__(self):
        if not self.path:
            raise ValueError("needs the checkpoint folder: --policy-option path=CKPT")


WEIGHT_SUFFIXES = (".safetensors", ".bin", ".pt", ".pth")


def weights_sha256(path: Path) -> str:
    """sha256 over a checkpoint's weight files (name and content, in name order), streamed."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(path).iterdir() if p.suffix in WEIGHT_SUFFIXES and p.is_file()):
        h.update(f.name.encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
    return h.hexdigest()[:16]


class OpenVLALocal:
    info = PolicyInfo("openvla-local", "vla", needs_cameras=True, privileged=False, deterministic=True,
                      description="an OpenVLA checkpoint in this process (transformers remote code)")

    Options = OpenVLALocalOptions

    def __init__(self, **options):
        self.options = o = coerce(OpenVLALocalOptions, options, "policy 'openvla-local'")
        self.path, self.trust = Path(o.path), o.trust_remote_code
        self.center_crop, self.pinned_key = o.center_crop, o.unnorm_key or None
        self.device_name, self.dtype_name, self.attn = o.device, o.dtype, o.attn_implementation
        self.self_check = o.self_check
        self._model = self._processor = None
        self._instruction, self._key = "", None
        self._openvla_code = False

    # -- loading ------------------------------------------------------------------------------
    def health(self) -> None:
        self.load()

    def checkpoint_identity(self) -> dict[str, str]:
        """For ``serve-policy``'s answer of what it hosts: the checkpoint's folder name and the
        sha256 of its weight files' contents (the same model on another machine, or served from
        another path, is the same configuration)."""
        return {"path": self.path.name, "weights_sha256": weights_sha256(self.path)}

    def load(self) -> None:
        if self._model is not None:
            return
        if not (self.path / "config.json").exists():
            raise BackendUnavailable(f"{self.path} is not a checkpoint folder (no config.json)")
        if not self.trust:
            raise BackendUnavailable(f"{self.path} loads through its own model code: pass --trust-remote-code "
                                     "(serve-policy) or --policy-option trust_remote_code=true, having read that code")
        config = json.loads((self.path / "config.json").read_text())
        self._openvla_code = runs_openvla_code(config)
        if self._openvla_code:
            check_openvla_pins(self.path)
        if config.get("bridgelang_random_weights"):
            self.info = replace(type(self).info, kind="stand-in",
                                description="OpenVLA's own model code (transformers remote code) with random weights: "
                                            f"{config.get('bridgelang_note') or 'a test checkpoint'}")
        import torch
        from transformers import AutoProcessor

        self.device = torch.device("cuda:0" if self.device_name == "auto" and torch.cuda.is_available()
                                   else ("cpu" if self.device_name == "auto" else self.device_name))
        self.dtype = getattr(torch, self.dtype_name)
        extra = {"attn_implementation": self.attn} if self.attn else {}
        self._processor = AutoProcessor.from_pretrained(self.path, trust_remote_code=True)
        model = model_class(self.path).from_pretrained(self.path, torch_dtype=self.dtype, low_cpu_mem_usage=True,
                                                       trust_remote_code=True, **extra).to(self.device)
        stats = self.path / "dataset_statistics.json"
        if stats.exists():  # OpenVLA's deploy.py does the same for a local fine-tuned checkpoint
            model.norm_stats = json.loads(stats.read_text())
        self._model = model.eval()
        if self.self_check:
            self.check_sees_images()

    def check_sees_images(self) -> None:
        rng = np.random.default_rng(0)
        a, b = (rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(2))
        b[:112] = 255 - b[:112]
        stats = getattr(self._model, "norm_stats", None) or {}
        key = self.pinned_key or (sorted(stats)[0] if stats else None)  # any key: only the difference matters
        first, second = (self.predict(img, "pick up the object", key) for img in (a, b))
        if np.array_equal(first, second):
            import transformers

            raise BackendUnavailable(f"{self.path}: {BLIND_MODEL} "
                                     f"(this venv has transformers {transformers.__version__})")

    # -- inference ------------------------------------------------------------------------------
    def predict(self, image: np.ndarray, instruction: str, unnorm_key: str | None) -> np.ndarray:
        """The model's 7-D action (its space: gripper in [0, 1]) for a preprocessed image."""
        import torch
        from PIL import Image

        self.load()
        inputs = self._processor(openvla_prompt(instruction, self.path),
                                 Image.fromarray(np.asarray(image)).convert("RGB"))
        if self._openvla_code:
            inputs = with_empty_token(inputs)
        inputs = inputs.to(self.device, dtype=self.dtype)
        with torch.inference_mode():
            action = self._model.predict_action(**inputs, unnorm_key=unnorm_key, do_sample=False)
        return check_action(np.asarray(action, dtype=np.float64).reshape(-1), f"{self.path} predict_action")

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self.load()
        self._instruction = instruction
        self._key = self.pinned_key or pick_unnorm_key(getattr(self._model, "norm_stats", {}) or {}, suite)

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode: the prompt of the next step (OpenVLA keeps no history)."""
        self._instruction = instruction

    def act(self, obs) -> np.ndarray:
        image = openvla_image(obs.images[CAMERA], center_crop=self.center_crop)
        return openvla_gripper_to_env(self.predict(image, self._instruction, self._key))

    def act_batch(self, requests: list[dict]) -> list:
        """``/act`` payloads, one forward pass each (OpenVLA's ``predict_action`` takes one image)."""
        out = []
        for r in requests:
            try:
                out.append(self.predict(r["image"], r["instruction"], r.get("unnorm_key")))
            except Exception as exc:  # noqa: BLE001 - answered "error" for that request alone
                out.append(exc)
        return out

    def close(self) -> None:
        self._model = self._processor = None
