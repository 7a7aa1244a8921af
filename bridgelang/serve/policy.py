"""``bridgelang serve-policy NAME``: a servable policy behind OpenVLA's ``/act`` route, or behind
openpi's websocket protocol (``serve/websocket.py``), with batching across clients.

``POST /act`` takes what OpenVLA's ``vla-scripts/deploy.py`` takes: ``{"image", "instruction",
"unnorm_key"}`` with json-numpy arrays, or ``{"encoded": "<that JSON>"}``; it answers the
model's action the same way, or the JSON string ``"error"`` when the model raised (the
traceback goes to the server's log), as ``deploy.py`` does. Like ``deploy.py`` it does no image
preprocessing: the client sends the image the model takes. ``GET /health`` answers the policy's
name and kind, what identifies its model (``model``: the client's config hash names it), and
the batch sizes served so far. ``/openapi.json`` describes the body (``serve/schemas.py``).

A servable policy has ``act_batch(list of payloads) -> list of actions`` (and, for
websocket, ``infer_batch(list of observations) -> list of dicts``): ``standin-image`` and
``openvla-local``. The policies that act on the simulator's own state (``scripted``) are not.
"""


# no `from __future__ import annotations`: FastAPI reads the route's `Request` annotation at runtime
import asyncio
import contextlib
import json
import logging
import traceback

from bridgelang.serve import schemas
from bridgelang.serve.batching import Batcher
from bridgelang.serve.hosted import hosted, servable
from bridgelang.serve.websocket import serve_websocket

log = logging.getLogger("bridgelang.serve_policy")


def decode_request(body: bytes) -> tuple[dict, bool]:
    """(payload, encoded) from an ``/act`` body in either of deploy.py's two forms."""
    import json_numpy

    payload = json_numpy.loads(body)
    if not isinstance(payload, dict):
        raise ValueError(f"expected a JSON object, got {type(payload).__name__}")
    encoded = "encoded" in payload
    if encoded:
        if len(payload) != 1:
            raise ValueError("an encoded payload holds only 'encoded'")
        payload = json_numpy.loads(payload["encoded"])
    missing = [k for k in ("image", "instruction") if k not in payload]
    if missing:
        raise ValueError(f"the payload lacks {missing}; expected image, instruction and optionally unnorm_key")
    return payload, encoded


def encode_answer(action, encoded: bool) -> bytes:
    import json_numpy

    text = json_numpy.dumps(action)
    return json.dumps(text).encode() if encoded else text.encode()


def make_app(policy, max_batch: int = 8, max_wait_ms: float = 2.0):
    from fastapi import FastAPI, Request
    from fastapi.responses import Response

    batcher = Batcher(servable(policy, "http"), max_batch, max_wait_ms)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        batcher.close()

    app = FastAPI(title=f"bridgelang policy {policy.info.name}", lifespan=lifespan)
    about = hosted(policy)
    app.state.batcher = batcher

    @app.get("/health")
    def health():
        return {"status": "ok", **about, "max_batch": batcher.max_batch, "max_wait_ms": batcher.max_wait_s * 1000,
                "batch_sizes": dict(batcher.sizes)}

    @app.post("/act", openapi_extra=schemas.act_request(), responses={200: schemas.ACT_ANSWER})
    async def act(request: Request):
        body = await request.body()
        try:
            payload, encoded = decode_request(body)
            action = await asyncio.wrap_future(batcher.submit(payload))
            return Response(encode_answer(action, encoded), media_type="application/json")
        except Exception:  # noqa: BLE001 - deploy.py's convention: the answer "error", the traceback in the log
            log.error("request failed:\n%s", traceback.format_exc())
            return Response(b'"error"', media_type="application/json")

    return app


def serve(policy, host: str, port: int, protocol: str = "http", max_batch: int = 8, max_wait_ms: float = 2.0) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if protocol == "websocket":
        serve_websocket(policy, host, port, max_batch, max_wait_ms)
        return
    import uvicorn

    uvicorn.run(make_app(policy, max_batch, max_wait_ms), host=host, port=port, log_level="warning")
