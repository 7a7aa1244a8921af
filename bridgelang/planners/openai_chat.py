"""``openai``: any OpenAI-compatible Chat Completions server (vLLM, SGLang, Ollama, LM Studio,
``bridgelang serve-planner``), the first frame sent as a PNG data URL.

Timeouts and retries with exponential backoff (``core.transport``, shared with the policy
clients): a dead or slow server ends as a plan with status ``error`` and its reason, never as
an exception that stops the run. ``plan_many``
bounds how many requests are in flight when plans are pre-generated in a batch.
"""

from __future__ import annotations

import base64
import io
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bridgelang.core.transport import HttpTransport
from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import PlanResult, config_hash, error_result, timed_plan
from bridgelang.text.prompt import DEFAULT_PROMPT, PlannerPrompt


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


class OpenAIPlanner:
    info = PlannerInfo("openai", "vlm", needs_image=True, description="OpenAI-compatible chat completions server")

    def __init__(self, base_url: str = "http://127.0.0.1:8000/v1", model: str = "planner",
                 api_key_env: str = "OPENAI_API_KEY", timeout_s: float | str = 60.0, retries: int | str = 3,
                 backoff_s: float | str = 1.0, max_tokens: int | str = 256, concurrency: int | str = 4,
                 prompt: PlannerPrompt = DEFAULT_PROMPT):
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must start with http:// or https://, got {base_url!r}")
        self.base_url, self.model = base_url.rstrip("/"), model
        api_key = os.environ.get(api_key_env, "")  # the key itself is never recorded
        self.transport = HttpTransport(self.base_url, timeout_s=timeout_s, retries=retries, backoff_s=backoff_s,
                                       headers={"Authorization": f"Bearer {api_key}"} if api_key else {})
        self.max_tokens, self.concurrency, self.prompt = int(max_tokens), int(concurrency), prompt
        if self.concurrency < 1:
            raise ValueError(f"need concurrency >= 1, got {concurrency}")
        self.config_hash = config_hash({"planner": "openai", "base_url": self.base_url, "model": model,
                                        "max_tokens": self.max_tokens, "prompt": prompt.digest})

    @property
    def attempts(self) -> int:
        """Requests sent, retries included."""
        return self.transport.attempts

    def complete(self, image: np.ndarray, task: str) -> str:
        body = {"model": self.model, "messages": chat_messages(self.prompt, task, image),
                "max_tokens": self.max_tokens, "temperature": 0.0}
        reply = self.transport.post_json("chat/completions", body)
        return reply["choices"][0]["message"]["content"] or ""

    def plan(self, image, task: str, scene=None) -> PlanResult:
        ids = dict(planner_id=self.info.name, config_hash=self.config_hash)
        if image is None:
            return error_result("the openai planner needs the first camera frame", latency_s=0.0, **ids)
        return timed_plan(lambda: self.complete(image, task), **ids)

    def plan_many(self, items: list[tuple[np.ndarray, str]]) -> list[PlanResult]:
        """Plans for (image, task) pairs, at most ``concurrency`` requests at a time, in order."""
        with ThreadPoolExecutor(max_workers=self.concurrency) as pool:
            return list(pool.map(lambda it: self.plan(*it), items))
