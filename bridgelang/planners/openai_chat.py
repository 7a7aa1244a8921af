"""``openai``: any OpenAI-compatible Chat Completions server (vLLM, SGLang, Ollama, LM Studio,
``bridgelang serve-planner``), the first frame sent as a PNG data URL.

Timeouts and retries with exponential backoff: a dead or slow server ends as a plan with
status ``error`` and its reason, never as an exception that stops the run. ``plan_many``
bounds how many requests are in flight when plans are pre-generated in a batch.
"""

from __future__ import annotations

import base64
import io
import json
import os
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import numpy as np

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
        self.api_key = os.environ.get(api_key_env, "")  # the key itself is never recorded
        self.timeout_s, self.retries, self.backoff_s = float(timeout_s), int(retries), float(backoff_s)
        self.max_tokens, self.concurrency, self.prompt = int(max_tokens), int(concurrency), prompt
        if self.retries < 0 or self.concurrency < 1 or self.timeout_s <= 0:
            raise ValueError(f"need retries >= 0, concurrency >= 1, timeout_s > 0; got {retries}, {concurrency}, {timeout_s}")
        self.config_hash = config_hash({"planner": "openai", "base_url": self.base_url, "model": model,
                                        "max_tokens": self.max_tokens, "prompt": prompt.digest})
        self.attempts = 0  # requests sent, retries included

    def _post(self, body: dict) -> dict:
        req = urllib.request.Request(f"{self.base_url}/chat/completions", data=json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json",
                                              **({"Authorization": f"Bearer {self.api_key}"} if self.api_key else {})})
        with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
            return json.loads(resp.read())

    def complete(self, image: np.ndarray, task: str) -> str:
        body = {"model": self.model, "messages": chat_messages(self.prompt, task, image),
                "max_tokens": self.max_tokens, "temperature": 0.0}
        last = None
        for attempt in range(self.retries + 1):
            self.attempts += 1
            try:
                reply = self._post(body)
                return reply["choices"][0]["message"]["content"] or ""
            except urllib.error.HTTPError as exc:
                if exc.code < 500 and exc.code != 429:  # a bad request does not get better by retrying
                    raise RuntimeError(f"HTTP {exc.code} from {self.base_url}: {exc.read()[:300]!r}") from exc
                last = exc
            except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as exc:
                last = exc
            if attempt < self.retries:
                time.sleep(self.backoff_s * 2 ** attempt)
        raise RuntimeError(f"{self.base_url} failed after {self.retries + 1} attempts: {last}")

    def plan(self, image, task: str, scene=None) -> PlanResult:
        ids = dict(planner_id=self.info.name, config_hash=self.config_hash)
        if image is None:
            return error_result("the openai planner needs the first camera frame", latency_s=0.0, **ids)
        return timed_plan(lambda: self.complete(image, task), **ids)

    def plan_many(self, items: list[tuple[np.ndarray, str]]) -> list[PlanResult]:
        """Plans for (image, task) pairs, at most ``concurrency`` requests at a time, in order."""
        with ThreadPoolExecutor(max_workers=self.concurrency) as pool:
            return list(pool.map(lambda it: self.plan(*it), items))
