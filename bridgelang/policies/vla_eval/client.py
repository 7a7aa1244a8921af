"""``vla-eval``: any model server of allenai's vla-eval harness (PyPI ``vla-eval`` 0.8.0: OpenVLA,
OpenVLA-OFT, pi0 through openpi, GR00T, X-VLA, ...), with bridgelang as the benchmark side.

What is sent is what vla-eval's own LIBERO adapter (``benchmarks/libero/benchmark.py``) sends,
and what is played is what it plays (``wire``): one observation per step, one 7-D action back
(chunking and batching are the server's), its gripper made -1 when negative, else 1, as
``LIBEROBenchmark.step`` does. What the server's hello asks for is honoured or refused with why
(``hello``); what it asked for and its action spec are part of the served model's identity.

Episodes are vla-eval's: ``episode_start`` with the task (its name, the instruction as the bench
gives it, plan fused in; the suite; ``seed``, the seed the policy is reset with, a scalar as
vla-eval's runner forwards its task's; a bridgelang policy is not told the task's id or init
state), an ``observation`` per step, ``episode_end``. A policy has no end-of-episode call, so
``episode_end`` is sent at the next ``reset`` or at ``close``: vla-eval's model servers only
clear their per-episode state there (the chunk buffer), which the next ``episode_start`` clears
too, and none reads the result it carries, which a policy never sees.

Connecting (the handshake, ``episode_start``) is retried with backoff, as vla-eval's
``Connection`` does. Within an episode nothing is retried: the server keeps the episode's state
(a chunk, a history) per connection, so an episode resumed on a new one would not be vla-eval's.
A server's ``error``, a dropped connection or an answer that never comes (timeout) ends that
episode as an error with the reason, the connection is dropped and the next episode reconnects,
as vla-eval's orchestrator does.
"""

from __future__ import annotations

import time
import urllib.error
import urllib.request
from dataclasses import dataclass

import numpy as np

from bridgelang.core.errors import BackendUnavailable
from bridgelang.core.transport import TransportError, describe
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo, served_info
from bridgelang.policies.actions import BadAction, check_action


@dataclass(frozen=True)
class VlaEvalOptions:
    host: str = option("127.0.0.1", transport=True, help="the model server's host, or a ws:// URI")
    port: int = option(8000, transport=True)
    model: str = option("", help="what the server hosts (its hello names only the server's class): the config hash "
                                 "then names it instead of host and port")
    case_seeds: bool = option(False, help="play a server that asks for seed or env_seed with the case's seeds "
                                          "(bridgelang seeds every reset from the case; the request is recorded)")
    timeout_s: float = option(30.0, transport=True)
    retries: int = option(2, transport=True)
    backoff_s: float = option(0.5, transport=True)
    ADDRESS = ("host", "port")  # names the model in the config hash when the `model` option does not

    def __post_init__(self):
        if self.timeout_s <= 0 or self.retries < 0 or self.backoff_s < 0:
            raise ValueError(f"need timeout_s > 0, retries >= 0, backoff_s >= 0; got {self.timeout_s}, "
                             f"{self.retries}, {self.backoff_s}")


class VlaEvalClient:
    info = PolicyInfo("vla-eval", "vla", needs_cameras=True, privileged=False, deterministic=True,
                      description="a vla-eval model server over websocket, sent what vla-eval's LIBERO adapter sends")

    Options = VlaEvalOptions

    def __init__(self, **options):
        self.options = o = coerce(VlaEvalOptions, options, "policy 'vla-eval'")
        self.uri = o.host if o.host.startswith("ws") else f"ws://{o.host}:{o.port}"
        self.hello: dict = {}  # the server's hello, from the first connection
        self.terms = None  # what is sent (hello.Terms)
        self.served: dict = {}
        self._conn = None
        self._in_episode, self._steps = False, 0

    @property
    def source(self) -> str:
        return f"vla-eval server {self.uri}"

    # -- the start of a run -------------------------------------------------------------------
    def health(self) -> None:
        """vla-eval's servers answer ``GET /health`` once loaded; then the handshake, whose hello
        says what the server asks for."""
        timeout_s = self.options.timeout_s
        try:
            with urllib.request.urlopen(f"http://{self.uri.split('://', 1)[1]}/health", timeout=min(timeout_s, 10)):
                pass
        except urllib.error.HTTPError:
            pass  # something answers HTTP there: try the handshake
        except OSError as exc:
            raise BackendUnavailable(f"no vla-eval server answers at {self.uri} ({describe(exc, timeout_s)}); "
                                     "start one (`vla-eval serve --config MODEL_SERVER.yaml`), "
                                     "or pass --policy-option host=HOST --policy-option port=PORT") from None
        from bridgelang.policies.vla_eval.hello import UnhonourableRequest

        try:
            self._connect()
        except UnhonourableRequest as exc:
            raise BackendUnavailable(f"{self.source}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - whatever the handshake raised, one message
            raise BackendUnavailable(f"{self.source}: the websocket handshake failed: "
                                     f"{type(exc).__name__}: {exc}") from None

    def _connect(self):
        """The connection, opened and its hello read where there is none; a server whose hello
        changed since the first is refused (the run would mix two models)."""
        from bridgelang.policies.vla_eval import hello as hello_terms
        from bridgelang.policies.vla_eval.wire import Connection

        if self._conn is not None:
            return self._conn
        conn = Connection(self.uri, self.options.timeout_s)
        try:
            terms = hello_terms.read_hello(conn.hello, case_seeds=self.options.case_seeds)
            if self.hello and conn.hello != self.hello:
                raise hello_terms.UnhonourableRequest(f"its hello changed since the run started: {self.hello} -> "
                                                      f"{conn.hello}")
        except Exception:
            conn.close()
            raise
        if not self.hello:
            self.hello, self.terms = conn.hello, terms
            address = self.uri.split("://", 1)[1]
            self.served = hello_terms.served_identity(conn.hello, model=self.options.model, address=address)
            standin = hello_terms.is_standin(conn.hello)
            self.info = served_info(type(self).info, {"kind": "stand-in", "policy": conn.hello.get("model_server")}
                                    if standin else {})
        self._conn = conn
        return conn

    # -- episodes -----------------------------------------------------------------------------
    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        from vla_eval.protocol.messages import MessageType

        self._end_episode()
        last = None
        for attempt in range(self.options.retries + 1):
            try:
                task = {"name": instruction, "suite": suite, "seed": int(seed)}
                self._connect().send(MessageType.EPISODE_START, {"task": task})
            except ValueError as exc:  # UnhonourableRequest, or a hello vla-eval's codec cannot read
                self._drop()
                raise TransportError(f"{self.source}: {exc}") from None
            except Exception as exc:  # noqa: BLE001 - refused, closed, timed out: try again
                last = f"{type(exc).__name__}: {exc}"
                self._drop()
                if attempt < self.options.retries:
                    time.sleep(self.options.backoff_s * 2 ** attempt)
                continue
            self._in_episode, self._steps = True, 0
            return
        raise TransportError(f"{self.source}: episode_start failed after {self.options.retries + 1} attempts: {last}")

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode, in the same vla-eval episode: every observation sent
        carries the bench's instruction as its ``task_description``, so the next one carries this."""

    def act(self, obs) -> np.ndarray:
        from bridgelang.policies.vla_eval.wire import ServerError, libero_gripper, libero_observation

        if not self._in_episode or self._conn is None:
            raise RuntimeError(f"{self.source}: act() outside an episode (reset() starts one)")
        observation = libero_observation(obs, self.terms)
        try:
            answer = self._conn.act(observation)
        except ServerError as exc:
            self._drop()
            raise BadAction(f"{self.source} failed: {str(exc)[-800:]}") from None
        except TimeoutError:
            self._drop()
            raise TransportError(f"{self.source}: no answer within {self.options.timeout_s:g} s (timeout)") from None
        except Exception as exc:  # noqa: BLE001 - websockets' ConnectionClosed, a frame vla-eval cannot decode, ...
            self._drop()
            raise TransportError(f"{self.source} failed mid-episode (not retried: the server's episode state went "
                                 f"with the connection): {type(exc).__name__}: {exc}") from None
        if not isinstance(answer, dict) or ("actions" not in answer and "action" not in answer):
            raise BadAction(f"{self.source} answered {str(answer)[:200]!r} without 'actions'")
        self._steps += 1
        # vla-eval's LIBEROBenchmark.step reads "actions", else "action"
        return libero_gripper(check_action(answer.get("actions", answer.get("action")), self.source))

    def _end_episode(self) -> None:
        """``episode_end`` for the episode played last, if its connection is still open."""
        from vla_eval.protocol.messages import MessageType

        if self._in_episode and self._conn is not None:
            try:
                self._conn.send(MessageType.EPISODE_END, {"steps": self._steps})
            except Exception:  # noqa: BLE001 - gone: the server ends the episode when the connection closes
                self._drop()
        self._in_episode = False

    def _drop(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.close()
            except Exception:  # noqa: BLE001 - already closed
                pass

    def close(self) -> None:
        self._end_episode()
        self._drop()
