"""``bridgelang serve-planner``: any registered planner behind an OpenAI-compatible route.

The paper runs its planner as a service for several VLA clients; this is that service, speaking
the protocol the official ``openai`` client, vLLM's and SGLang's docs use:

- ``POST /v1/chat/completions`` takes the shared prompt with the image as a data URL.
  ``finish_reason`` is ``"length"`` when generation stopped at ``max_tokens``, else ``"stop"``;
  ``usage`` carries prompt, completion and total tokens (a backend without a tokenizer counts
  words and says so in ``bridgelang.token_unit``). ``stream: true`` is served as server-sent
  events in OpenAI's chunk format ending with ``data: [DONE]``; the backends here do not stream
  token by token, so the whole text comes as one content chunk.
- ``temperature``, ``max_tokens``, ``seed`` and ``stop`` are honoured (a backend that cannot
  sample rejects a temperature above 0); other sampling options with non-default values, and
  ``n`` > 1, are rejected, never silently ignored.
- Errors come in OpenAI's shape, ``{"error": {"message", "type", "param", "code"}}``: 400 for a
  malformed request (a planner that needs an image and got none, param ``messages``, is told so
  before its backend runs; so is an image its processor refuses, or more tokens than its
  context), 404 for an unknown model or route, 413 for a body over ``max_body_bytes`` (read in
  chunks, so a huge image never sits in memory), 429 when the queue is full, 503 while the model
  loads, 500 when the backend fails on a request it accepted.
- A planner that cannot plan from a request is refused before it loads: ``scene`` (it reads the
  simulator's privileged scene) and ``none`` (it writes nothing).
- ``/openapi.json`` describes the request body and the error shape (``serve/schemas.py``); the
  handler still reads the raw body, so a malformed one gets OpenAI's 400, never FastAPI's 422.
- The backend is not assumed thread-safe: requests run one at a time, and at most ``max_queue``
  of them are in the server at once (running or waiting), counted before they take a worker
  thread, so the bound holds however many threads the server has. The default, 64, lets 32
  concurrent clients (several bench machines, each with the ``openai`` planner's 4 requests in
  flight; ``benchmarks/server_load.py`` drives 32) wait their turn with room to spare, and still
  answers a flood with an immediate 429 instead of letting it wait for minutes.
- ``GET /health`` (503 until the model is loaded) and ``GET /v1/models`` answer too.
"""

import base64
import contextlib
import io
import json
import re
import threading
import time

import numpy as np

from bridgelang.planners import PlannerInputError
from bridgelang.planners.result import Completion
from bridgelang.serve import schemas

TASK_LINE = re.compile(r"Task:\s*(.*?)\s*(?:\n|$)")
MAX_BODY_BYTES = 32 * 1024 * 1024  # a 224x224 PNG frame is ~150 KB; 32 MB is any sane image
MAX_QUEUE = 64  # requests in the server at once; why 64: the module's docstring
MAX_IMAGE_PIXELS = 4096 * 4096  # checked on the header, before decoding: a tiny PNG may declare a huge image
INT64 = (-2**63, 2**63 - 1)  # seed's range, as vLLM's (torch's generator takes no more)
# options a chat server may be sent that change what it writes: rejected unless at their default
UNSUPPORTED = {"top_p": 1, "n": 1, "presence_penalty": 0, "frequency_penalty": 0, "logprobs": False,
               "top_logprobs": None, "tools": None, "response_format": None, "logit_bias": None}


def check_servable(info) -> None:
    """Refuse a planner that cannot plan from a request, before it loads."""
    if info.privileged:
        raise ValueError(f"planner {info.name!r} cannot be served: it reads the simulator's privileged scene, which "
                         "a request cannot carry; serve a planner that plans from the image and the task (hf, openai)")
    if info.kind == "none":
        raise ValueError(f"planner {info.name!r} writes no plan: there is nothing to serve")


class RequestError(Exception):
    """A request the server answers with an error in OpenAI's shape."""

    def __init__(self, status: int, message: str, param: str | None = None, code: str | None = None,
                 kind: str = "invalid_request_error"):
        super().__init__(message)
        self.status, self.param, self.code, self.kind = status, param, code, kind

    def body(self) -> dict:
        return {"error": {"message": str(self), "type": self.kind, "param": self.param, "code": self.code}}


def parse_request(body: dict) -> tuple[np.ndarray | None, str]:
    """(image, task) from chat messages: the last user message's image and its ``Task:`` line."""
    messages = body.get("messages")
    if not isinstance(messages, list) or not messages:
        raise RequestError(400, "messages must be a non-empty list of chat messages", "messages")
    users = [m for m in messages if isinstance(m, dict) and m.get("role") == "user"]
    if not users:
        raise RequestError(400, "no user message in the request", "messages")
    content = users[-1].get("content")
    parts = [{"type": "text", "text": content}] if isinstance(content, str) else content
    if not isinstance(parts, list):
        raise RequestError(400, "a user message's content must be a string or a list of parts", "messages")
    texts, image = [], None
    for p in parts:
        kind = p.get("type") if isinstance(p, dict) else None
        if kind == "text":
            if not isinstance(p.get("text"), str):
                raise RequestError(400, f"a text part's text must be a string, got {p.get('text')!r:.40}", "messages")
            texts.append(p["text"])
        elif kind == "image_url":
            image = decode_image(p.get("image_url"))
    text = " ".join(texts)
    m = TASK_LINE.search(text)
    task = m.group(1) if m else text.strip()
    if not task:
        raise RequestError(400, "the user message holds no task", "messages")
    return image, task


def decode_image(image_url) -> np.ndarray:
    """An ``image_url`` part's data URL as an RGB array; anything else is a 400 naming what it got."""
    from PIL import Image

    url = image_url.get("url") if isinstance(image_url, dict) else image_url
    if not isinstance(url, str) or not url.startswith("data:image/") or "," not in url:
        raise RequestError(400, f"only data: image URLs are accepted, got {str(url)[:40]!r}", "messages")
    try:
        raw = base64.b64decode(url.split(",", 1)[1])
        with Image.open(io.BytesIO(raw)) as img:
            if img.width * img.height > MAX_IMAGE_PIXELS:
                raise RequestError(400, f"the image is {img.width}x{img.height}, over the limit of {MAX_IMAGE_PIXELS} "
                                   "pixels", "messages")
            return np.asarray(img.convert("RGB"))
    except RequestError:
        raise
    except Exception as exc:  # noqa: BLE001 - PIL's decoders raise many kinds on bad bytes; all are the client's
        raise RequestError(400, f"the image does not decode: {type(exc).__name__}: {exc}", "messages") from None


def generation_options(body: dict, can_sample: bool) -> dict:
    """``max_tokens``, ``temperature``, ``seed`` and ``stop``, checked; anything else that would
    change the text is refused by name."""
    for name, default in UNSUPPORTED.items():
        if body.get(name, default) not in (default, None) and not (name == "n" and body.get(name) == 1):
            raise RequestError(400, f"{name}={body[name]!r} is not supported by this server", name, "unsupported")
    out: dict = {}
    tokens = body.get("max_completion_tokens", body.get("max_tokens"))
    if tokens is not None:
        if not isinstance(tokens, int) or isinstance(tokens, bool) or tokens < 1:
            raise RequestError(400, f"max_tokens must be an integer >= 1, got {tokens!r}", "max_tokens")
        out["max_tokens"] = tokens
    temperature = body.get("temperature", 0.0)
    if not isinstance(temperature, (int, float)) or isinstance(temperature, bool) or not 0 <= temperature <= 2:
        raise RequestError(400, f"temperature must be a number in [0, 2], got {temperature!r}", "temperature")
    if temperature and not can_sample:
        raise RequestError(400, f"temperature={temperature}: this backend only decodes greedily; send 0",
                           "temperature", "unsupported")
    out["temperature"] = float(temperature)
    seed = body.get("seed")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or not INT64[0] <= seed <= INT64[1]):
        raise RequestError(400, f"seed must be an integer in [-2**63, 2**63 - 1], got {seed!r:.40}", "seed")
    out["seed"] = seed
    stop = body.get("stop")
    if isinstance(stop, str):
        stop = [stop]
    if stop is not None and (not isinstance(stop, list) or len(stop) > 4 or not all(isinstance(s, str) and s for s in stop)):
        raise RequestError(400, f"stop must be a string or up to 4 strings, got {body.get('stop')!r}", "stop")
    out["stop"] = stop or []
    out["stream"], out["include_usage"] = stream_options(body)
    return out


def stream_options(body: dict) -> tuple[bool, bool]:
    """(stream, include usage) from ``stream`` and ``stream_options``, checked."""
    stream, extra = body.get("stream", False), body.get("stream_options")
    if stream is not None and not isinstance(stream, bool):
        raise RequestError(400, f"stream must be a boolean, got {stream!r:.40}", "stream")
    if extra is not None and not (isinstance(extra, dict) and isinstance(extra.get("include_usage", False), bool)):
        raise RequestError(400, f"stream_options must be an object with a boolean include_usage, got {extra!r:.40}",
                           "stream_options")
    return bool(stream), bool((extra or {}).get("include_usage"))


def complete(planner, image, task: str, options: dict) -> tuple[Completion, str]:
    """(completion, token unit). A backend with ``chat`` (hf) counts tokens and stops at
    max_tokens itself; any other writes its plan, counted and cut in words."""
    try:
        done, unit = _generate(planner, image, task, options)
    except PlannerInputError as exc:
        raise RequestError(400, str(exc), exc.param, "invalid_value") from None
    except RequestError:
        raise
    except Exception as exc:  # noqa: BLE001 - a backend bug is the server's 500, in OpenAI's shape, not a traceback
        raise RequestError(500, f"the planner failed: {type(exc).__name__}: {exc}", kind="server_error",
                           code="backend_error") from None
    for s in options["stop"]:  # the stop sequence is not part of the answer, as in OpenAI's API
        if s in done.text:
            done = Completion(done.text[:done.text.index(s)], "stop", done.prompt_tokens, done.completion_tokens)
    return done, unit


def _generate(planner, image, task: str, options: dict) -> tuple[Completion, str]:
    if hasattr(planner, "chat"):
        done = planner.chat(image, task, max_tokens=options.get("max_tokens"), temperature=options["temperature"],
                            seed=options["seed"])
        unit = "token"
    else:
        result = planner.plan(image, task)
        if result.status == "error":
            raise RequestError(500, f"the planner failed: {result.error}", kind="server_error", code="backend_error")
        words = result.raw.split()
        limit = options.get("max_tokens")
        cut = limit is not None and len(words) > limit
        text = " ".join(words[:limit]) if cut else result.raw
        done = Completion(text, "length" if cut else "stop", len(task.split()), min(len(words), limit or len(words)))
        unit = "word"
    return done, unit


class Backend:
    """The planner, loaded in the background (503 until then), called one request at a time with
    at most ``max_queue`` requests in the server."""

    def __init__(self, factory, max_queue: int = MAX_QUEUE):
        if int(max_queue) < 1:
            raise ValueError(f"max_queue must be >= 1, got {max_queue}")
        self.planner, self.error, self.max_queue = None, None, int(max_queue)
        self._lock, self._slots = threading.Lock(), threading.BoundedSemaphore(self.max_queue)
        self._loaded = threading.Event()
        threading.Thread(target=self._load, args=(factory,), daemon=True).start()

    def _load(self, factory) -> None:
        try:
            planner = factory()
            check_servable(planner.info)
            self.planner = planner
        except Exception as exc:  # noqa: BLE001 - reported on every request and on /health
            self.error = f"{type(exc).__name__}: {exc}"
        self._loaded.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._loaded.wait(timeout)

    def ready(self):
        if not self._loaded.is_set():
            raise RequestError(503, "the model is loading; retry shortly", kind="service_unavailable", code="model_loading")
        if self.planner is None:
            raise RequestError(503, f"the model failed to load: {self.error}", kind="service_unavailable",
                               code="model_load_failed")
        return self.planner

    @contextlib.contextmanager
    def admitted(self):
        """A place in the queue for one request, held until it is answered; 429 when none is free.
        Taken in the event loop, before the request waits for a worker thread."""
        if not self._slots.acquire(blocking=False):
            raise RequestError(429, f"{self.max_queue} requests are already in the server; retry later",
                               kind="rate_limit_error", code="queue_full")
        try:
            yield
        finally:
            self._slots.release()

    def run(self, fn):
        """``fn(planner)``, one request at a time (called in a worker thread, once admitted)."""
        with self._lock:
            return fn(self.ready())


def make_app(factory, model_name: str = "planner", max_body_bytes: int = MAX_BODY_BYTES, max_queue: int = MAX_QUEUE):
    from fastapi import FastAPI, Request
    from fastapi.responses import JSONResponse, StreamingResponse
    from starlette.concurrency import run_in_threadpool
    from starlette.exceptions import HTTPException

    backend = Backend(factory, max_queue)
    app = FastAPI(title="bridgelang planner")
    app.state.backend = backend

    def error(exc: RequestError) -> JSONResponse:
        return JSONResponse(exc.body(), status_code=exc.status)

    @app.exception_handler(HTTPException)
    async def http_error(request, exc):  # an unknown route or method: OpenAI's shape too, as its API answers
        return error(RequestError(exc.status_code, f"{exc.detail} ({request.method} {request.url.path})",
                                  code="unknown_url" if exc.status_code == 404 else None))

    @app.get("/health", responses=schemas.responses(schemas.HEALTH_ERRORS))
    def health():
        try:
            planner = backend.ready()
        except RequestError as exc:
            return JSONResponse({"status": exc.code, "error": str(exc)}, status_code=503)
        return {"status": "ok", "planner": planner.info.name, "kind": planner.info.kind}

    @app.get("/v1/models")
    def models():
        return {"object": "list", "data": [{"id": model_name, "object": "model", "created": 0, "owned_by": "bridgelang"}]}

    @app.post("/v1/chat/completions", openapi_extra=schemas.chat_request(model_name),
              responses=schemas.responses(schemas.CHAT_ERRORS, error=schemas.OPENAI_ERROR))
    async def chat(request: Request):
        try:
            body = await _read_json(request, max_body_bytes)
            if body.get("model") != model_name:
                raise RequestError(404, f"the model {body.get('model')!r:.60} does not exist; this server serves "
                                   f"{model_name!r}", "model", "model_not_found")
            planner = backend.ready()
            image, task = parse_request(body)
            if image is None and planner.info.needs_image:
                raise RequestError(400, f"the planner {planner.info.name!r} plans from an image and the request has "
                                   "none: send the first frame as an image_url part (a data: URL) of the last user "
                                   "message", "messages", "image_required")
            options = generation_options(body, can_sample=hasattr(planner, "chat"))
            with backend.admitted():
                done, unit = await run_in_threadpool(backend.run, lambda p: complete(p, image, task, options))
        except RequestError as exc:
            return error(exc)
        reply = _reply(done, unit, model_name)
        if options["stream"]:
            return StreamingResponse(_events(reply, options["include_usage"]), media_type="text/event-stream")
        return reply

    return app


async def _read_json(request, limit: int) -> dict:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise RequestError(413, f"the request body is {int(declared)} bytes, over the limit of {limit}",
                           code="request_too_large")
    chunks, size = [], 0
    async for chunk in request.stream():  # also bounds a body sent without a Content-Length
        size += len(chunk)
        if size > limit:
            raise RequestError(413, f"the request body is over the limit of {limit} bytes", code="request_too_large")
        chunks.append(chunk)
    try:
        body = json.loads(b"".join(chunks) or b"null")
    except ValueError as exc:
        raise RequestError(400, f"the body is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise RequestError(400, "the body must be a JSON object")
    return body


def _reply(done: Completion, unit: str, model_name: str) -> dict:
    return {"id": f"chatcmpl-{time.time_ns()}", "object": "chat.completion", "created": int(time.time()),
            "model": model_name,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": done.text},
                         "finish_reason": done.finish_reason or "stop", "logprobs": None}],
            "usage": done.usage, "bridgelang": {"token_unit": unit}}


def _events(reply: dict, include_usage: bool):
    base = {"id": reply["id"], "object": "chat.completion.chunk", "created": reply["created"], "model": reply["model"]}
    choice = reply["choices"][0]
    chunks = [{**base, "choices": [{"index": 0, "delta": {"role": "assistant", "content": ""}, "finish_reason": None}]},
              {**base, "choices": [{"index": 0, "delta": {"content": choice["message"]["content"]}, "finish_reason": None}]},
              {**base, "choices": [{"index": 0, "delta": {}, "finish_reason": choice["finish_reason"]}]}]
    if include_usage:
        chunks.append({**base, "choices": [], "usage": reply["usage"]})
    for chunk in chunks:
        yield f"data: {json.dumps(chunk)}\n\n"
    yield "data: [DONE]\n\n"


def serve(factory, host: str, port: int, model_name: str, max_body_bytes: int = MAX_BODY_BYTES,
          max_queue: int = MAX_QUEUE) -> None:
    import uvicorn

    uvicorn.run(make_app(factory, model_name, max_body_bytes, max_queue), host=host, port=port, log_level="warning")
