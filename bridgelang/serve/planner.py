"""``bridgelang serve-planner``: any registered planner behind an OpenAI-compatible route.

The paper runs its planner as a service for several VLA clients; this is that service.
``POST /v1/chat/completions`` takes the shared prompt with the image as a data URL and
answers with the plan text; ``GET /health`` and ``GET /v1/models`` answer too.
"""

from __future__ import annotations

import base64
import io
import re
import time

import numpy as np

TASK_LINE = re.compile(r"Task:\s*(.*?)\s*(?:\n|$)")


def parse_request(body: dict) -> tuple[np.ndarray | None, str]:
    """(image, task) from chat messages: the last user message's image and its ``Task:`` line."""
    from PIL import Image

    users = [m for m in body.get("messages", []) if m.get("role") == "user"]
    if not users:
        raise ValueError("no user message in the request")
    content = users[-1]["content"]
    parts = [{"type": "text", "text": content}] if isinstance(content, str) else content
    text = " ".join(p.get("text", "") for p in parts if p.get("type") == "text")
    image = None
    for p in parts:
        if p.get("type") == "image_url":
            url = p["image_url"]["url"] if isinstance(p["image_url"], dict) else p["image_url"]
            if not url.startswith("data:image/"):
                raise ValueError(f"only data: image URLs are accepted, got {url[:40]!r}")
            raw = base64.b64decode(url.split(",", 1)[1])
            image = np.asarray(Image.open(io.BytesIO(raw)).convert("RGB"))
    m = TASK_LINE.search(text)
    task = m.group(1) if m else text.strip()
    if not task:
        raise ValueError("the user message holds no task")
    return image, task


def make_app(planner, model_name: str = "planner"):
    from fastapi import FastAPI, HTTPException

    app = FastAPI(title="bridgelang planner")

    @app.get("/health")
    def health():
        return {"status": "ok", "planner": planner.info.name, "kind": planner.info.kind}

    @app.get("/v1/models")
    def models():
        return {"object": "list", "data": [{"id": model_name, "object": "model", "owned_by": "bridgelang"}]}

    @app.post("/v1/chat/completions")
    def chat(body: dict):
        try:
            image, task = parse_request(body)
        except (ValueError, KeyError) as exc:
            raise HTTPException(status_code=400, detail=str(exc)) from exc
        result = planner.plan(image, task)
        if result.status == "error":
            raise HTTPException(status_code=500, detail=result.error)
        return {"id": f"plan-{time.time_ns()}", "object": "chat.completion", "created": int(time.time()),
                "model": model_name,
                "choices": [{"index": 0, "message": {"role": "assistant", "content": result.raw}, "finish_reason": "stop"}],
                "usage": {}, "bridgelang": {"status": result.status, "latency_s": result.latency_s}}

    return app


def serve(planner, host: str, port: int, model_name: str) -> None:
    import uvicorn

    uvicorn.run(make_app(planner, model_name), host=host, port=port, log_level="warning")
