"""vla-eval's own model server (its ``PredictModelServer`` under its ``serve_async``, unmodified)
wrapping a stand-in model, on 127.0.0.1: in a thread (``serve_in_thread``, so a test sees what
the model was sent) or as a process (a dropped connection is the process exiting):

    python tests/vla_eval_own_server.py PORT PARAMS_JSON [FAULT AFTER]

The stand-in is named as one (its class name starts with ``Standin``, which is all vla-eval's
hello says of a server) and answers ``bridgelang.policies.standin.vla_eval_model_chunk``: the
first action of its chunk, or, with ``chunk_size``, the chunk, which vla-eval's server plays one
action per observation. FAULT, after AFTER good answers: ``raise`` once (vla-eval's server sends
an ``error`` message and keeps the connection), ``hang`` once (the answer comes ``HANG_S`` late)
or ``die`` (the process exits).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from contextlib import contextmanager

import anyio
from vla_eval.model_servers.predict import PredictModelServer
from vla_eval.model_servers.serve import serve_async
from vla_eval.specs import GRIPPER_CLOSE_POS, IMAGE_RGB, LANGUAGE, POSITION_DELTA, ROTATION_AA, DimSpec

from bridgelang.policies.standin import vla_eval_model_chunk

HANG_S = 1.5


class StandinVlaEvalServer(PredictModelServer):
    """A stand-in for a vla-eval model server (not a model): it keeps what it was sent."""

    def __init__(self, observation_params: dict | None = None, action_spec: dict | None = None,
                 chunk_size: int | None = None, fault: str = "", after: int = 0):
        super().__init__(chunk_size=chunk_size)
        self.params, self.spec = dict(observation_params or {}), action_spec
        self.fault, self.after, self.answered = fault, after, 0
        self.received, self.starts, self.ends = [], [], []

    def get_observation_params(self) -> dict:
        return dict(self.params)

    def get_action_spec(self) -> dict:
        if self.spec is not None:  # as a hello carries it
            return {name: DimSpec.from_dict(raw) for name, raw in self.spec.items()}
        return {"position": POSITION_DELTA, "rotation": ROTATION_AA, "gripper": GRIPPER_CLOSE_POS}

    def get_observation_spec(self) -> dict:
        return {"agentview": IMAGE_RGB, "language": LANGUAGE}

    async def on_episode_start(self, config, ctx) -> None:
        self.starts.append(config)
        await super().on_episode_start(config, ctx)

    async def on_episode_end(self, result, ctx) -> None:
        self.ends.append(result)
        await super().on_episode_end(result, ctx)

    def predict(self, obs, ctx) -> dict:
        self.received.append(obs)
        if self.fault and self.answered == self.after:
            if self.fault == "die":
                os._exit(3)
            if self.fault == "hang":
                self.fault = ""
                time.sleep(HANG_S)  # then answers: too late for the client that asked
                return {"actions": vla_eval_model_chunk(obs)[0]}
            self.fault = ""  # once: the next request is answered
            raise ValueError("stand-in vla-eval model failed on purpose")
        self.answered += 1
        chunk = vla_eval_model_chunk(obs)
        return {"actions": chunk if self.chunk_size else chunk[0]}


@contextmanager
def serve_in_thread(model: StandinVlaEvalServer):
    """vla-eval's ``serve_async`` in a thread of its own; yields the port it bound."""
    ready, stop, box = threading.Event(), threading.Event(), {}

    async def main():
        async with anyio.create_task_group() as tg:
            box["port"] = await tg.start(serve_async, model, "127.0.0.1", 0)
            ready.set()
            await anyio.to_thread.run_sync(stop.wait)
            tg.cancel_scope.cancel()

    thread = threading.Thread(target=anyio.run, args=(main,), daemon=True)
    thread.start()
    if not ready.wait(30):
        raise RuntimeError("vla-eval's server did not start in 30 s")
    try:
        yield box["port"]
    finally:
        stop.set()
        thread.join(timeout=10)


def main(argv: list[str]) -> None:
    port, params = int(argv[0]), json.loads(argv[1])
    fault, after = (argv[2], int(argv[3])) if len(argv) > 2 else ("", 0)
    anyio.run(serve_async, StandinVlaEvalServer(params, fault=fault, after=after), "127.0.0.1", port)


if __name__ == "__main__":
    main(sys.argv[1:])
