"""``hf``: Qwen2.5-VL, or any image-text-to-text model in transformers, from a local path.

The shared prompt goes in through the model's chat template; decoding is greedy with
``max_new_tokens`` (a reply cut there is a truncated plan); a repetition guard stops a loop
early and the result is marked degenerate. ``chat`` is what ``serve-planner`` calls: it also says
why generation stopped and counts the tokens, and samples when asked for a temperature. Without torchvision the stock Qwen2.5-VL processor refuses to load (it demands a
video processor), so an image-only variant is used.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelang.extras import require
from bridgelang.options import coerce, option
from bridgelang.planners import PlannerInfo, PlannerInputError
from bridgelang.planners.result import Completion, PlanResult, config_hash, error_result, timed_plan
from bridgelang.text.lenient import find_repetition
from bridgelang.text.prompt import DEFAULT_PROMPT

DTYPES = ("float32", "bfloat16", "float16", "auto")
GUARD_EVERY = 8  # tokens between repetition checks


@functools.cache  # one class, however often it is asked for
def image_only_processor_class():
    from transformers import Qwen2_5_VLProcessor

    class ImageOnlyQwenProcessor(Qwen2_5_VLProcessor):
        """Qwen2.5-VL's processor without a video processor: images and text only.

        transformers reads a processor's parts off its ``__init__`` signature, so leaving
        ``video_processor`` out of it is what makes loading and saving skip the video half.
        """

        def __init__(self, image_processor=None, tokenizer=None, chat_template=None, **kwargs):
            super().__init__(image_processor, tokenizer, None, chat_template=chat_template, **kwargs)

    return ImageOnlyQwenProcessor


def load_processor(path: Path):
    from transformers import AutoProcessor

    try:
        import torchvision  # noqa: F401  - the stock processor needs it for its video half
    except ImportError:
        cls = image_only_processor_class()
        return cls.from_pretrained(path)
    return AutoProcessor.from_pretrained(path)


def weights_digest(path: Path) -> str:
    """Names, sizes and mtimes of the model's files: a retrained model gets a new cache key."""
    h = hashlib.sha256()
    for f in sorted(path.glob("*")):
        if f.is_file():
            st = f.stat()
            h.update(f"{f.name}:{st.st_size}:{int(st.st_mtime)}".encode())
    return h.hexdigest()[:16]


class RepetitionGuard:
    """Stops generation once the decoded tail is a loop (plan_lenient.find_repetition)."""

    def __init__(self, tokenizer, prompt_len: int, every: int = GUARD_EVERY):
        self.tokenizer, self.prompt_len, self.every = tokenizer, prompt_len, every
        self.tripped = False

    def __call__(self, input_ids, scores, **kwargs):
        import torch

        n = input_ids.shape[1] - self.prompt_len
        if n == 0 or n % self.every:
            return torch.zeros(input_ids.shape[0], dtype=torch.bool, device=input_ids.device)
        text = self.tokenizer.decode(input_ids[0, self.prompt_len:], skip_special_tokens=True)
        self.tripped = find_repetition(text) is not None
        return torch.full((input_ids.shape[0],), self.tripped, dtype=torch.bool, device=input_ids.device)


@dataclass(frozen=True)
class HFOptions:
    model_path: str = option(help="a transformers model directory (config.json, weights, processor)")
    max_new_tokens: int = option(256, help="generation length; a reply cut there is a truncated plan")
    dtype: str = option("float32", help=f"one of {', '.join(DTYPES)}")
    device: str = option("cpu", help="torch device")

    def __post_init__(self):
        if self.max_new_tokens < 1:
            raise ValueError(f"max_new_tokens must be >= 1, got {self.max_new_tokens!r}")
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype must be one of {', '.join(DTYPES)}, got {self.dtype!r}")


class HFPlanner:
    info = PlannerInfo("hf", "vlm", needs_image=True, description="image-text-to-text model in transformers")

    Options = HFOptions

    def __init__(self, **options):
        self.options = o = coerce(HFOptions, options, "planner 'hf'")
        self.path = Path(o.model_path).expanduser()
        if not (self.path / "config.json").is_file():
            raise FileNotFoundError(f"hf planner: no model at {str(self.path)!r} (expected a directory with config.json)")
        self.max_new_tokens, self.dtype, self.device, self.prompt = o.max_new_tokens, o.dtype, o.device, DEFAULT_PROMPT
        torch = require("torch")
        transformers = require("transformers")
        self.processor = load_processor(self.path)
        torch_dtype = "auto" if o.dtype == "auto" else getattr(torch, o.dtype)
        self.model = transformers.AutoModelForImageTextToText.from_pretrained(self.path, dtype=torch_dtype).to(o.device).eval()
        self.config_hash = config_hash({"planner": "hf", "model": str(self.path.resolve()), "weights": weights_digest(self.path),
                                        "max_new_tokens": self.max_new_tokens, "dtype": o.dtype, "prompt": self.prompt.digest})

    def generate(self, image: np.ndarray, task: str) -> tuple[str, bool]:
        completion, looped = self._generate(image, task)
        return completion.text, looped

    def chat(self, image: np.ndarray, task: str, *, max_tokens: int | None = None, temperature: float = 0.0,
             seed: int | None = None) -> Completion:
        """What ``serve-planner`` answers with: the text, why generation stopped, and token counts.
        Greedy at temperature 0; sampled (seeded by ``seed``) above it."""
        return self._generate(image, task, max_tokens, temperature, seed)[0]

    def _generate(self, image, task, max_tokens=None, temperature=0.0, seed=None) -> tuple[Completion, bool]:
        import torch
        from PIL import Image

        if image is None:
            raise PlannerInputError("the hf planner needs an image (the first camera frame)")
        messages = self.prompt.messages(task, with_image=True)
        text = self.processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        frame = np.asarray(image, dtype=np.uint8)
        try:  # the prompt is fixed: what the processor refuses is the image (Qwen's: an aspect ratio over 200)
            inputs = self.processor(text=[text], images=[Image.fromarray(frame)], return_tensors="pt",
                                    return_mm_token_type_ids=True)
        except ValueError as exc:
            raise PlannerInputError(f"the model's processor refuses the {frame.shape[1]}x{frame.shape[0]} image: "
                                    f"{exc}") from None
        inputs = inputs.to(self.device)
        prompt_len = inputs["input_ids"].shape[1]
        limit = max_tokens or self.max_new_tokens
        self._check_context(prompt_len, limit, "max_tokens" if max_tokens else "max_new_tokens")
        guard = RepetitionGuard(self.processor.tokenizer, prompt_len)
        sampling = {"do_sample": True, "temperature": float(temperature)} if temperature else {"do_sample": False}
        if seed is not None:
            torch.manual_seed(int(seed))
        with torch.inference_mode():
            out = self.model.generate(**inputs, max_new_tokens=limit, stopping_criteria=[guard], **sampling)
        new = out[0, prompt_len:]
        eos = self.model.generation_config.eos_token_id
        eos = set(eos if isinstance(eos, (list, tuple)) else [eos])
        hit_limit = len(new) >= limit and int(new[-1]) not in eos
        completion = Completion(self.processor.tokenizer.decode(new, skip_special_tokens=True),
                                "length" if hit_limit else "stop", int(prompt_len), int(len(new)))
        return completion, guard.tripped

    def _check_context(self, prompt_len: int, limit: int, name: str) -> None:
        """The prompt and the reply must fit the model's context, as OpenAI's and vLLM's servers require."""
        context = getattr(self.model.config.get_text_config(), "max_position_embeddings", None)
        if context and prompt_len + limit > context:
            raise PlannerInputError(f"{name}={limit} and the prompt's {prompt_len} tokens are over the model's "
                                    f"context of {context} tokens; ask for at most {context - prompt_len}",
                                    "max_tokens")

    def plan(self, image, task: str, scene=None) -> PlanResult:
        ids = dict(planner_id=self.info.name, config_hash=self.config_hash)
        if image is None:
            return error_result("the hf planner needs the first camera frame", latency_s=0.0, **ids)
        looped = False

        def produce() -> Completion:
            nonlocal looped
            completion, looped = self._generate(image, task)
            return completion

        result = timed_plan(produce, **ids)
        if looped and result.status != "degenerate":  # stopped by the guard: never a usable plan
            result = PlanResult(**{**result.__dict__, "status": "degenerate", "plan": None, "degenerate": "repetition"})
        return result
