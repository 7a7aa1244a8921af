"""``serve-policy --protocol websocket``: openpi's websocket policy protocol, so the ``openpi``
client is tested against a real server (openpi's ``src/openpi/serving/websocket_policy_server.py``).

On connect the server sends its metadata; then per message: an observation dict packed with
``openpi_client.msgpack_numpy`` in, the policy's answer (``{"actions": (T, 7)}`` plus
``server_timing``) packed out; on an error, the traceback as a text frame and the connection
closed with INTERNAL_ERROR, as openpi does; a frame that is not msgpack, a text frame, an
observation with the wrong keys and an array of object dtype (``policies/openpi/codec.py``: openpi's
own decoder would make wild pointers of it and crash the server) are such errors, and end only
their connection. ``GET /healthz`` answers ``OK``. Requests of all connections go through one
``Batcher``.
"""

from __future__ import annotations

import asyncio
import contextlib
import http
import logging
import time
import traceback

from bridgelang.serve.batching import Batcher
from bridgelang.serve.hosted import hosted, servable

log = logging.getLogger("bridgelang.serve_policy")


def serve_websocket(policy, host: str, port: int, max_batch: int = 8, max_wait_ms: float = 2.0) -> None:
    asyncio.run(run_websocket(policy, host, port, max_batch, max_wait_ms))


async def run_websocket(policy, host: str, port: int, max_batch: int = 8, max_wait_ms: float = 2.0, ready=None):
    import websockets.asyncio.server as ws_server
    import websockets.frames
    from openpi_client import msgpack_numpy

    from bridgelang.policies.openpi import codec

    batcher = Batcher(servable(policy, "websocket"), max_batch, max_wait_ms)
    metadata = {**hosted(policy), "max_batch": max_batch}

    def health(connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        return None

    async def handler(websocket):
        packer = msgpack_numpy.Packer()
        await websocket.send(packer.pack(metadata))
        while True:
            try:
                frame = await websocket.recv()
                if not isinstance(frame, bytes):
                    raise TypeError(f"expected a binary msgpack frame, got a text frame: {frame[:40]!r}")
                obs = codec.unpackb(frame)
                start = time.monotonic()
                answer = dict(await asyncio.wrap_future(batcher.submit(obs)))
                answer["server_timing"] = {"infer_ms": (time.monotonic() - start) * 1000}
                await websocket.send(packer.pack(answer))
            except websockets.ConnectionClosed:
                break
            except Exception:  # noqa: BLE001 - openpi's convention: the traceback as text, then close
                log.error("request failed:\n%s", traceback.format_exc())
                with contextlib.suppress(websockets.ConnectionClosed):  # the client may be gone already
                    await websocket.send(traceback.format_exc())
                    await websocket.close(code=websockets.frames.CloseCode.INTERNAL_ERROR,
                                          reason="Internal server error. Traceback included in previous frame.")
                break

    try:
        async with ws_server.serve(handler, host, port, compression=None, max_size=None, process_request=health) as server:
            if ready is not None:
                ready(server)
            await server.serve_forever()
    finally:
        batcher.close()
