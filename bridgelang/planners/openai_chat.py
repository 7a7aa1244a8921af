"""``openai``: any OpenAI-compatible Chat Completions server (vLLM, SGLang, Ollama, LM Studio,
``bridgelang serve-planner``) through the official ``openai`` client, the first frame sent as a
PNG data URL.

The client owns the protocol, timeouts and retries; a dead or slow server ends as a plan with
status ``error`` and its reason, never as an exception that stops the run. Decoding is greedy
(``temperature=0``) with ``max_tokens`` and an optional ``seed`` passed through. The server's
``finish_reason`` and token usage go into the plan result, and a reply cut at ``max_tokens``
(``finish_reason == "length"``) is a truncated plan whatever its text looks like. ``plan_many``
bounds how many requests are in flight when plans are pre-generated in a batch.
"""

from __future__ import annotations

import base64
import io
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from bridgelang.extras import require
from bridgelang.options import coerce, option
from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import Completion, PlanResult, config_hash, error_result, timed_plan
from bridgelang.text.prompt import DEFAULT_PROMPT, PlannerPrompt

NO_KEY = "EMPTY"  # what vLLM's docs pass when the server wants no key: the client insists on one


def data_url(image: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def chat_messages(prompt: PlannerPrompt, task: str, image: np.ndarray) -> list[dict]:
    """The shared prompt in OpenAI's content-list form, the image part as a data URL."""
    messages = prompt.messages(task, with_image=True)
    for m in messages:
        m["content"] = [{"type": "image_url", "image_url": {"url": data_url(image)}} if c["type"] == "image" else c
                        for c in m["content"]]
    return messages


@dataclass(frozen=True)
class OpenAIOptions:
    base_url: str = option("http://127.0.0.1:8000/v1", transport=True, help="the server's /v1 address")
    model: str = option("planner", help="the served model's name (what the run's config hash names)")
    api_key_env: str = option("OPENAI_API_KEY", transport=True, help="the environment variable holding the key")
    timeout_s: float = option(60.0, transport=True)
    retries: int = option(3, transport=True)
    max_tokens: int = option(256, help="generation length; a reply cut there is a truncated plan")
    seed: int | None = option(None, help="passed to the server (changes what a sampling server writes)")
    concurrency: int = option(4, transport=True, help="requests in flight when plans are pre-generated")

    def __post_init__(self):
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must start with http:// or https://, got {self.base_url!r}")
        if self.concurrency < 1:
            raise ValueError(f"need concurrency >= 1, got {self.concurrency}")
        if self.max_tokens < 1:
            raise ValueError(f"need max_tokens >= 1, got {self.max_tokens}")


class OpenAIPlanner:
    info = PlannerInfo("openai", "vlm", needs_image=True, description="OpenAI-compatible chat completions server")

    Options = OpenAIOptions

    def __init__(self, **options):
        self.options = o = coerce(OpenAIOptions, options, "planner 'openai'")
        self.base_url, self.model, self.prompt = o.base_url.rstrip("/"), o.model, DEFAULT_PROMPT
        self.max_tokens, self.concurrency, self.seed = o.max_tokens, o.concurrency, o.seed
        self.attempts = 0  # requests sent, retries included
        self.client = _client(self.base_url, os.environ.get(o.api_key_env) or NO_KEY, o.timeout_s, o.retries, self._count)
        # the key itself is never recorded; the seed changes what a sampling server writes
        self.config_hash = config_hash({"planner": "openai", "base_url": self.base_url, "model": o.model,
                                        "max_tokens": self.max_tokens, "seed": self.seed, "prompt": self.prompt.digest})

    def _count(self, request) -> None:
        self.attempts += 1

    def complete(self, image: np.ndarray, task: str) -> Completion:
        extra = {} if self.seed is None else {"seed": self.seed}
        reply = self.client.chat.completions.create(model=self.model, messages=chat_messages(self.prompt, task, image),
                                                    max_tokens=self.max_tokens, temperature=0.0, **extra)
        choice, usage = reply.choices[0], reply.usage
        return Completion(choice.message.content or "", choice.finish_reason,
                          usage.prompt_tokens if usage else None, usage.completion_tokens if usage else None)

    def plan(self, image, task: str, scene=None) -> PlanResult:
        ids = dict(planner_id=self.info.name, config_hash=self.config_hash)
        if image is None:
            return error_result("the openai planner needs the first camera frame", latency_s=0.0, **ids)
        return timed_plan(lambda: self.complete(image, task), **ids)

    def plan_many(self, items: list[tuple[np.ndarray, str]]) -> list[PlanResult]:
        """Plans for (image, task) pairs, at most ``concurrency`` requests at a time, in order."""
        with ThreadPoolExecutor(max_workers=self.concurrency) as pool:
            return list(pool.map(lambda it: self.plan(*it), items))


def _client(base_url: str, api_key: str, timeout_s: float, retries: int, on_request):
    httpx2 = require("httpx2", extra="openai")
    OpenAI = require("openai", extra="openai").OpenAI

    # a connection pool as large as any plan_many may need; every attempt is counted
    http = httpx2.Client(timeout=timeout_s, event_hooks={"request": [on_request]},
                         limits=httpx2.Limits(max_connections=64, max_keepalive_connections=16))
    return OpenAI(base_url=base_url, api_key=api_key, timeout=timeout_s, max_retries=retries, http_client=http)
