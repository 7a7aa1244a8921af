"""``bridgelang serve-planner-proxy``: the BridgeLang question asked of any vla-eval model server.

A vla-eval model server (vla-eval's ``ModelServer`` under its own ``serve_async``: its framing,
hello, ``GET /health`` and ``error`` messages) that stands in front of another one, the
*upstream* (any model of vla-eval's zoo, or ``serve-policy NAME --protocol vla-eval``), and plays
each episode of whatever benchmark connects (vla-eval's orchestrator, or bridgelang's
``--policy vla-eval`` client) on it with a planner's plan fused into the instruction:

- ``episode_start`` is held: the plan needs the first frame.
- At the episode's first ``observation`` the planner plans from its ``images.agentview`` (upright,
  vla-eval's LIBERO frame, the frame bridgelang's own planners get) and the task's name, and the
  plan is fused into the instruction by the fusion mode exactly as the bench does it
  (``runner.instruct.Instructor``: cleaned once, ``text.fuse``; a planner error or a degenerate
  plan falls back to the task alone, and the record says so). The controls that draw are seeded
  from the task, its ``episode_idx`` (vla-eval's init state) and its ``seed`` (else bridgelang's
  default).
- Upstream then gets ``episode_start`` with the task's ``name`` replaced by the fused instruction,
  and every observation with its ``task_description`` replaced by it; the upstream's action
  payloads come back unchanged, and ``episode_end`` is forwarded.
- What is sent upstream is recorded, one JSON line per episode (``record``): the original and the
  fused instruction, the mode, the planner, the plan (raw, cleaned, status, findings, fallback),
  the upstream's address and hello.

The proxy's hello is the upstream's (its ``observation_params``, action and observation specs),
read at start, so the benchmark sends what the upstream model asked for; vla-eval's hello names
only the server's class, so in front of a stand-in the proxy is ``StandinBridgelangPlannerProxy``.
An upstream that changes its hello is refused. Each episode has an upstream connection of its
own (vla-eval's ``Connection``, connecting retried with its backoff; closed at ``episode_end``). Within an
episode nothing is reconnected (the upstream's episode state goes with its connection): a dropped
upstream, an upstream ``error`` or a timeout is that observation's ``error`` message to the
benchmark, with the reason, and the next episode connects again.

Planners that read the simulator's privileged scene (``scene``) are refused: a vla-eval benchmark
sends frames, not object poses. Mode ``other_plan`` is refused (it plans on another task's first
frame, which a proxy never sees).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import anyio
from vla_eval.connection import Connection
from vla_eval.model_servers.base import ModelServer
from vla_eval.specs import DimSpec

from bridgelang.core.case import DEFAULT_SEED, MODES
from bridgelang.core.store import append_line
from bridgelang.core.transport import describe
from bridgelang.policies.vla_eval.hello import STANDIN_PREFIX, is_standin
from bridgelang.registry import check_name
from bridgelang.runner.instruct import FIRST_FRAME_CAMERA, InstructionFailed, Instructor
from bridgelang.text.fuse import PLANLESS_MODES

log = logging.getLogger("bridgelang.planner_proxy")
HELLO_KEYS = ("observation_params", "action_spec", "observation_spec")  # what the benchmark is built from


def check_proxy(planner, mode: str) -> None:
    """Refuse a planner or mode the proxy cannot honour, naming it and why."""
    check_name("fusion mode", mode, list(MODES))
    info = planner.info
    if info.privileged:
        raise ValueError(f"planner {info.name!r} cannot plan behind a vla-eval benchmark: it reads the simulator's "
                         "privileged scene (object poses), which a benchmark never sends; expected a planner that "
                         "plans from the first frame: hf, openai (or none, with mode none or blank)")
    if mode == "other_plan":
        raise ValueError("mode 'other_plan' plans on another task's first frame, which the proxy never sees; expected "
                         f"one of {', '.join(m for m in MODES if m != 'other_plan')}")
    if mode not in PLANLESS_MODES and info.name == "none":
        raise ValueError(f"mode {mode!r} fuses a plan, and planner 'none' makes none; expected a planner that plans "
                         f"from the first frame (hf, openai), or mode {' or '.join(PLANLESS_MODES)}")


def check_upstream(url: str) -> str:
    if not isinstance(url, str) or not url.startswith(("ws://", "wss://")) or not url.split("://", 1)[1]:
        raise ValueError(f"--upstream {url!r}: expected ws://HOST:PORT, a vla-eval model server")
    return url


def read_upstream_hello(url: str, timeout_s: float) -> dict:
    """The upstream's hello, read once at start (bridgelang's synchronous vla-eval connection)."""
    from bridgelang.policies.vla_eval.wire import Connection as SyncConnection

    check_upstream(url)
    try:
        conn = SyncConnection(url, timeout_s)
    except Exception as exc:  # noqa: BLE001 - refused, unresolvable, not a websocket, no hello: one message
        raise ValueError(f"--upstream {url!r}: no vla-eval model server answers there ({describe(exc, timeout_s)}); "
                         "expected a running one (`vla-eval serve --config MODEL.yaml`, or `bridgelang serve-policy "
                         "NAME --protocol vla-eval`)") from None
    try:
        return dict(conn.hello)
    finally:
        conn.close()


@dataclasses.dataclass
class _Session:
    config: dict | None = None  # the held episode_start
    conn: Connection | None = None
    forwarded: bool = False  # this episode's episode_start went upstream
    fused: str = ""
    failed: str = ""  # why this episode failed: nothing more of it is forwarded
    steps: int = 0


class _FirstFrame:
    """What ``Instructor`` reads of an env: the first frame, and no scene (never privileged here)."""

    scene = None

    def __init__(self, image):
        self._image = image

    def observation(self, task, *, privileged):
        return SimpleNamespace(images={} if self._image is None else {FIRST_FRAME_CAMERA: self._image})


class BridgelangPlannerProxy(ModelServer):
    def __init__(self, planner, mode: str, upstream: str, *, hello: dict, record: str | Path | None = None,
                 timeout_s: float = 30.0, retries: int = 3, backoff_s: float = 2.0):
        check_proxy(planner, mode)
        if timeout_s <= 0 or retries < 1 or backoff_s < 0:
            raise ValueError(f"need timeout_s > 0, retries >= 1, backoff_s >= 0; got {timeout_s}, {retries}, "
                             f"{backoff_s}")
        self.planner, self.mode, self.upstream = planner, mode, check_upstream(upstream)
        self.upstream_hello = dict(hello)
        self.timeout_s, self.retries, self.backoff_s = timeout_s, retries, backoff_s
        self.instructor = Instructor(planner, mode)
        self.record_path = Path(record) if record else None
        if self.record_path is not None:
            self.record_path.parent.mkdir(parents=True, exist_ok=True)
        self.records: list[dict] = []  # what went upstream, per episode (also the JSONL lines)
        self._sessions: dict[str, _Session] = {}
        self._write_lock = threading.Lock()
        self._planner_limiter = anyio.CapacityLimiter(1)  # a planner is not assumed thread-safe

    async def on_serve_start(self, tg) -> None:
        self._planner_limiter = anyio.CapacityLimiter(1)

    # -- the hello: the upstream's ----------------------------------------------------------------
    def get_observation_params(self) -> dict:
        return dict(self.upstream_hello.get("observation_params") or {})

    def get_action_spec(self) -> dict:
        return {k: DimSpec.from_dict(v) for k, v in (self.upstream_hello.get("action_spec") or {}).items()}

    def get_observation_spec(self) -> dict:
        return {k: DimSpec.from_dict(v) for k, v in (self.upstream_hello.get("observation_spec") or {}).items()}

    # -- episodes ---------------------------------------------------------------------------------
    async def on_episode_start(self, config, ctx) -> None:
        task = (config or {}).get("task")
        if not isinstance(task, dict) or not isinstance(task.get("name"), str):
            raise ValueError(f"episode_start carries no task name (got {str(config)[:200]!r}); expected "
                             "{'task': {'name': INSTRUCTION, ...}} as vla-eval's runner sends")
        session = self._sessions.setdefault(ctx.session_id, _Session())
        session.config, session.forwarded, session.fused, session.failed, session.steps = dict(config), False, "", "", 0

    async def on_observation(self, obs, ctx) -> None:
        session = self._sessions.get(ctx.session_id)
        if session is None or session.config is None:
            raise RuntimeError("an observation outside an episode: episode_start comes first (or it failed)")
        if session.failed:
            raise RuntimeError(f"this episode failed at an earlier observation ({session.failed}); nothing more is "
                               "forwarded until the next episode_start")
        if not session.forwarded:
            await self._begin(session, obs, ctx)
        elif session.conn is None or not session.conn.is_connected:
            await self._fail(session, f"the upstream {self.upstream} closed the connection mid-episode; not "
                                      "reconnected (its episode state went with it)")
        forwarded = {**obs, "task_description": session.fused} if isinstance(obs, dict) else obs
        try:
            action = await session.conn.act(forwarded)
        except Exception as exc:  # noqa: BLE001 - closed, timed out, the upstream's error: this episode's error
            await self._fail(session, f"the upstream {self.upstream} failed mid-episode: {self._reason(exc)}")
        session.steps += 1
        await ctx.send_action(action)

    async def on_episode_end(self, result, ctx) -> None:
        """``episode_end`` forwarded, then the upstream connection closed: vla-eval's model servers keep
        nothing across episodes that the next ``episode_start`` would not clear, and a proxy has no
        hook for the benchmark's disconnect, so a connection per episode is what leaves none open."""
        session = self._sessions.pop(ctx.session_id, None)
        if session is None:
            return
        if session.forwarded and not session.failed and session.conn is not None and session.conn.is_connected:
            try:
                await session.conn.end_episode(result)
            except Exception:  # noqa: BLE001 - gone: the upstream ends the episode when the connection closes
                pass
        await self._drop(session)

    # -- the first observation: plan, fuse, open the episode upstream ---------------------------------
    async def _begin(self, session: _Session, obs, ctx) -> None:
        config = session.config
        task = dict(config["task"])
        image = (obs.get("images") or {}).get("agentview") if isinstance(obs, dict) else None
        try:
            made = await anyio.to_thread.run_sync(self._instruct, image, task, limiter=self._planner_limiter)
        except Exception as exc:  # noqa: BLE001 - the episode's error, with why
            await self._fail(session, f"planning failed: {type(exc).__name__}: {exc}", drop=False)
        session.fused = made["instruction"]
        payload = {**config, "task": {**task, "name": session.fused}}
        try:
            if session.conn is None or not session.conn.is_connected:
                session.conn = await self._connect()
            await session.conn.start_episode(payload)
        except Exception as exc:  # noqa: BLE001 - unreachable, refused, a changed hello
            await self._fail(session, f"the upstream {self.upstream} could not start the episode: {self._reason(exc)}")
        session.forwarded = True
        self._write({"time": time.time(), "session": ctx.session_id, "episode": ctx.episode_id,
                     "original_instruction": task["name"], "fused_instruction": session.fused, "mode": self.mode,
                     "planner": self.planner.info.name, "planner_kind": self.planner.info.kind,
                     "task": {k: v for k, v in task.items() if k != "name"},
                     **{k: v for k, v in made.items() if k != "instruction"},
                     "upstream": self.upstream, "upstream_server": self.upstream_hello.get("model_server"),
                     "upstream_episode_start": payload})

    def _instruct(self, image, task: dict) -> dict:
        seed = task.get("seed", DEFAULT_SEED)
        init_state = task.get("episode_idx", 0)
        case = SimpleNamespace(task_id=task.get("task_id"), init_state=init_state if isinstance(init_state, int) else 0,
                               seed=seed if isinstance(seed, int) and not isinstance(seed, bool) else DEFAULT_SEED)
        if image is None and self.planner.info.needs_image and self.mode not in PLANLESS_MODES:
            raise ValueError(f"the first observation has no images.agentview for planner {self.planner.info.name!r}")
        try:
            made = self.instructor(_FirstFrame(image), case, task["name"])
        except InstructionFailed as exc:
            raise RuntimeError(f"fusing the plan for mode {self.mode!r} failed: {exc.__cause__}") from None
        out = dataclasses.asdict(made)
        for key in ("plan_executable", "plan_unexecutable"):  # a diagnostic of the privileged scene: not here
            out.pop(key, None)
        return out

    async def _connect(self) -> Connection:
        conn = Connection(self.upstream, timeout=self.timeout_s, max_retries=self.retries, backoff_base=self.backoff_s)
        await conn.connect()
        changed = [k for k in HELLO_KEYS if conn.server_info.get(k) != self.upstream_hello.get(k)]
        if changed:
            await conn.close()
            raise ConnectionError(f"the upstream {self.upstream} changed its hello since the proxy started "
                                  f"({', '.join(changed)}); the benchmark was built from the first one")
        return conn

    def _reason(self, exc: BaseException) -> str:
        if isinstance(exc, TimeoutError):
            return f"no answer within {self.timeout_s:g} s (timeout)"
        cause = exc.__cause__ if isinstance(exc, ConnectionError) and exc.__cause__ is not None else None
        text = f"{type(exc).__name__}: {exc}"
        return f"{text} ({type(cause).__name__}: {cause})" if cause is not None else text

    async def _fail(self, session: _Session, reason: str, drop: bool = True):
        """End this episode upstream-side: every later observation of it is refused with ``reason``."""
        session.failed = reason
        if drop:
            await self._drop(session)
        raise RuntimeError(reason)

    async def _drop(self, session: _Session) -> None:
        conn, session.conn = session.conn, None
        if conn is not None:
            await conn.close()  # vla-eval's Connection would reconnect at its next send; the next episode connects

    def _write(self, entry: dict) -> None:
        with self._write_lock:
            self.records.append(entry)
            if self.record_path is not None:
                append_line(self.record_path, json.dumps(entry, default=str))


class StandinBridgelangPlannerProxy(BridgelangPlannerProxy):
    """The same, in front of a stand-in upstream: vla-eval's hello names the class, this name says stand-in."""


def planner_proxy(planner, mode: str, upstream: str, *, timeout_s: float = 30.0, **kw) -> BridgelangPlannerProxy:
    """The proxy for ``upstream``, its hello read first (a bad upstream is a ``ValueError`` naming it)."""
    hello = read_upstream_hello(check_upstream(upstream), timeout_s)
    cls = StandinBridgelangPlannerProxy if is_standin(hello) else BridgelangPlannerProxy
    assert cls.__name__.startswith(STANDIN_PREFIX) == is_standin(hello)
    return cls(planner, mode, upstream, hello=hello, timeout_s=timeout_s, **kw)


def serve(proxy: BridgelangPlannerProxy, host: str, port: int) -> None:
    from vla_eval.model_servers.serve import serve as vla_eval_serve

    vla_eval_serve(proxy, host=host, port=port)
