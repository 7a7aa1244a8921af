"""Real loopback servers for the VLA client tests, each a stand-in named as such.

- ``serve_app_in_thread``: a FastAPI app (``serve-policy``'s own) under uvicorn in a thread,
  so a test can look at what the model was sent;
- ``FaultyActServer``: an ``/act`` server that misbehaves in one named way (answers
  ``"error"``, NaN, the wrong shape, dies after N answers, or never answers);
- ``FaultyWebsocketServer``: the same for openpi's websocket protocol;
- ``answering_process``: a server started as a process, handed over once its health route answers.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.request
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

GOOD_ACTION = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def answering_process(argv: list[str], health_url: str, *, what: str, seconds: float = 30, stop: str = "kill",
                      log=None, **popen):
    """``argv`` as a process (one BLAS thread), yielded once ``health_url`` answers (any HTTP status:
    OpenVLA's deploy.py has no health route); a process that exits first, or never answers, fails
    the test with what it printed. ``stop``: kill, or terminate (then kill after 20 s). ``log``: a
    file for what it prints, for a server that logs more than a pipe holds (nothing reads the pipe)."""
    import pytest

    env = {**os.environ, "OMP_NUM_THREADS": "1", **popen.pop("env", {})}
    out = open(log, "w+") if log else subprocess.PIPE  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT, text=True, **popen)
    if log:
        proc.stdout = out  # what it printed, read back on failure as from a pipe
    try:
        deadline = time.monotonic() + seconds
        while True:
            try:
                with urllib.request.urlopen(health_url, timeout=1):
                    break
            except urllib.error.HTTPError:  # a server answered
                break
            except OSError:
                if proc.poll() is not None:
                    if log:
                        out.seek(0)
                    pytest.fail(f"{what} exited: {proc.stdout.read()}")
                if time.monotonic() > deadline:
                    pytest.fail(f"{what} did not answer {health_url} in {seconds:g} s")
                time.sleep(0.1)
        yield proc
    finally:
        getattr(proc, stop)()
        try:
            proc.wait(timeout=20 if stop == "terminate" else 10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if log:
            out.close()


@contextmanager
def serve_app_in_thread(app):
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    for _ in range(200):
        if server.started:
            break
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)


class FaultyActServer:
    """``mode``: "error" | "nan" | "shape" | "die" (after ``after`` good answers) | "hang"."""

    def __init__(self, mode: str, after: int = 3, hang_s: float = 5.0):
        self.mode, self.after, self.hang_s, self.answered = mode, after, hang_s, 0
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                self._send(b'{"status": "ok"}')

            def do_POST(self):
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                self._send(outer.answer())

            def _send(self, body: bytes):
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self.port = free_port()
        self.httpd = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        self.httpd.daemon_threads = True
        self.httpd.handle_error = lambda *args: None  # the "die" mode's dropped connection is the point
        self.url = f"http://127.0.0.1:{self.port}"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def answer(self) -> bytes:
        import json_numpy

        self.answered += 1
        if self.mode == "error":
            return b'"error"'
        if self.mode == "nan":
            return json_numpy.dumps(np.array([0.0, np.nan, 0, 0, 0, 0, 1.0])).encode()
        if self.mode == "shape":
            return json_numpy.dumps(np.zeros((2, 7))).encode()
        if self.mode == "hang":
            time.sleep(self.hang_s)
        if self.mode == "die" and self.answered > self.after:
            threading.Thread(target=self.stop, daemon=True).start()  # gone before this answer
            raise ConnectionAbortedError("stand-in server dies")
        return json_numpy.dumps(GOOD_ACTION).encode()

    def __enter__(self):
        self._thread.start()
        return self

    def stop(self):
        self.httpd.shutdown()
        self.httpd.server_close()

    def __exit__(self, *exc):
        try:
            self.stop()
        except OSError:
            pass


class FaultyWebsocketServer:
    """openpi's protocol. ``mode``: "traceback" (a text frame, as openpi's server sends on an
    exception) | "shape" | "die" (after ``after`` good chunks) | "hang"."""

    def __init__(self, mode: str, after: int = 1, hang_s: float = 5.0):
        self.mode, self.after, self.hang_s, self.answered = mode, after, hang_s, 0
        self.port = free_port()
        self._loop = asyncio.new_event_loop()
        self._stop: asyncio.Future | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._ready = threading.Event()

    def _run(self):
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._serve())

    async def _serve(self):
        import websockets.asyncio.server as ws_server
        from openpi_client import msgpack_numpy

        async def handler(ws):
            await ws.send(msgpack_numpy.packb({"stand_in": self.mode}))
            async for _message in ws:
                self.answered += 1
                if self.mode == "traceback":
                    await ws.send("Traceback (most recent call last):\n  stand-in model failed")
                    await ws.close()
                    return
                if self.mode == "hang":
                    await asyncio.sleep(self.hang_s)
                if self.mode == "die" and self.answered > self.after:
                    self._stop.set_result(None)
                    return
                chunk = np.zeros((2, 7)) if self.mode == "shape" else np.tile(GOOD_ACTION, (10, 1))
                await ws.send(msgpack_numpy.packb({"actions": chunk}))

        self._stop = self._loop.create_future()
        async with ws_server.serve(handler, "127.0.0.1", self.port, compression=None, max_size=None) as server:
            self._ready.set()
            await self._stop
            server.close()
            await server.wait_closed()

    def __enter__(self):
        self._thread.start()
        self._ready.wait(10)
        return self

    def __exit__(self, *exc):
        if self._stop is not None and not self._stop.done():
            self._loop.call_soon_threadsafe(self._stop.set_result, None)
        self._thread.join(timeout=10)


def read_json(url: str):
    import urllib.request

    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())
