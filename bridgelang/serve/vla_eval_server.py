"""``serve-policy NAME --protocol vla-eval``: a bridgelang policy as a model server of allenai's
vla-eval harness (PyPI ``vla-eval`` 0.8.0), so vla-eval's own benchmarks (its ``LIBEROBenchmark``
under its orchestrator) and bridgelang's ``--policy vla-eval`` client can play it.

The server is vla-eval's: a ``PredictModelServer`` subclass under vla-eval's own ``serve_async``
(its msgpack framing, its ``hello``, ``GET /health``, and its ``error`` messages:
``episode_start_failed: ...`` / ``observation_failed: ...``, the connection kept). Only the
policy's side is bridgelang's:

- ``episode_start`` -> ``policy.reset(task["name"], seed, suite=task["suite"])``: the instruction
  is the task's name, which vla-eval's LIBERO adapter sets to the task's language (and bridgelang's
  client to the instruction it plays, plan fused in); vla-eval sends no seed, so the seed is the
  task's ``seed`` where a benchmark sends one, else bridgelang's default (``core.case.DEFAULT_SEED``).
- each ``observation`` -> a bridgelang ``Observation`` (``bridgelang_observation``), the mapping
  ``policies/vla_eval/wire.libero_observation`` makes the other way: ``images.agentview`` and
  ``images.wrist`` (upright, as vla-eval's ``preprocess_libero_image`` turns them) as the
  ``agentview`` and ``robot0_eye_in_hand`` cameras, ``task_description`` as the instruction, the
  8-D ``states`` as end-effector position, orientation and finger joints. The hello asks for
  ``send_wrist_image``, ``send_state`` and ``quat_no_antipodal`` (vla-eval's orchestrator merges
  them into its ``LIBEROBenchmark``): with robosuite's axis-angle the quaternion is recovered
  exactly (``axis_angle_to_quat``); a benchmark that sends vla-eval's antipodal form gives the same
  rotation with w >= 0.
- ``policy.act(observation)`` -> ``{"actions": the 7-D action}`` (OSC_POSE deltas and the gripper,
  -1 open, which vla-eval's LIBERO ``step`` binarises the same way; float32 on the wire, as
  ``PredictModelServer`` casts it). The action spec is LIBERO's (``hello.LIBERO_ACTION_SPEC``).

A policy keeps per-episode state, so each connection plays its episodes on a policy of its own:
the one built at start, reused episode after episode, and, for a second connection at the same
time, another built by ``factory`` (policies are called one at a time, as ``PredictModelServer``
runs ``predict``). Privileged policies (``scripted``, ``learned-state``) are refused: they read the
simulator's scene, which no vla-eval benchmark sends.

vla-eval's hello names only the server's class (``model_server``); a stand-in policy is served by
``StandinBridgelangPolicyServer``, whose name starts with ``Standin``, so that bridgelang's client
labels what it plays a stand-in's (``policies/vla_eval/hello.is_standin``), as ``serve-policy``'s
``hosted`` does for the other protocols.
"""

from __future__ import annotations

import functools
import logging
import threading

import anyio
import numpy as np
from vla_eval.model_servers.predict import PredictModelServer
from vla_eval.model_servers.serve import serve as vla_eval_serve
from vla_eval.specs import IMAGE_RGB, LANGUAGE, STATE_EEF_POS_AA_GRIP

from bridgelang.core.case import DEFAULT_SEED
from bridgelang.core.observation import Observation
from bridgelang.policies.actions import check_action
from bridgelang.policies.vla_eval.hello import LIBERO_ACTION_SPEC, STANDIN_PREFIX
from bridgelang.policies.vla_eval.wire import CAMERAS

log = logging.getLogger("bridgelang.serve_policy")

# what the hello asks vla-eval's LIBEROBenchmark for: everything a bridgelang observation holds
OBSERVATION_PARAMS = {"send_wrist_image": True, "send_state": True, "quat_no_antipodal": True}


def check_servable(info) -> None:
    """Refuse a policy that reads the simulator's privileged state, naming it and why."""
    if info.privileged:
        raise ValueError(f"policy {info.name!r} cannot be served over vla-eval: it reads the simulator's privileged "
                         "scene (object poses), which vla-eval's benchmarks never send (they send camera frames, the "
                         "task and the 8-D robot state); expected a policy that is not privileged, e.g. standin-image, "
                         "openvla-local, idle, or a client (openvla, openpi, vla-eval)")


def axis_angle_to_quat(axis_angle) -> np.ndarray:
    """(x, y, z, w) from a rotation vector: the inverse of robosuite's ``quat2axisangle`` (angle
    in [0, 2 pi), so both signs of w come back) and of vla-eval's ``quat_to_axisangle`` (angle in
    [0, pi]: w >= 0, the same rotation)."""
    aa = np.asarray(axis_angle, dtype=np.float64)
    angle = float(np.linalg.norm(aa))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.append(aa / angle * np.sin(angle / 2.0), np.cos(angle / 2.0))


def _frame(value, name: str) -> np.ndarray:
    frame = np.asarray(value)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"images.{name} is {frame.shape} {frame.dtype}; expected an HxWx3 uint8 frame (vla-eval's "
                         "IMAGE_RGB, rgb_hwc_uint8)")
    return np.ascontiguousarray(frame)


def bridgelang_observation(obs: dict) -> Observation:
    """What vla-eval's LIBERO adapter sends, as the ``Observation`` bridgelang's env gives a policy."""
    if not isinstance(obs, dict):
        raise ValueError(f"an observation must be a dict, got {type(obs).__name__}")
    images = obs.get("images") or {}
    if "agentview" not in images:
        raise ValueError(f"the observation has no images.agentview (it has {sorted(images)}); expected what vla-eval's "
                         "LIBERO adapter sends")
    frames = {camera: _frame(images[name], name) for name, camera in CAMERAS.items() if name in images}
    if "states" not in obs:
        raise ValueError(f"the observation has no 'states' (it has {sorted(obs)}); this server's hello asks for "
                         "send_state=True, the 8-D [eef pos3, axis-angle3, gripper qpos2] of vla-eval's LIBERO")
    state = np.asarray(obs["states"], dtype=np.float64).reshape(-1)
    if state.shape != (8,):
        raise ValueError(f"states has shape {state.shape}; expected (8,): eef pos3, axis-angle3, gripper qpos2")
    return Observation(str(obs.get("task_description", "")), eef_pos=state[:3].copy(),
                       eef_quat=axis_angle_to_quat(state[3:6]), gripper_qpos=state[6:8].copy(), images=frames)


def episode_terms(config: dict) -> tuple[str, int, str]:
    """(instruction, seed, suite) from an ``episode_start`` payload."""
    task = (config or {}).get("task") or {}
    if not isinstance(task, dict) or not isinstance(task.get("name"), str):
        raise ValueError(f"episode_start carries no task name (got {str(config)[:200]!r}); expected "
                         "{'task': {'name': INSTRUCTION, 'suite': SUITE, ...}} as vla-eval's runner sends")
    seed = task.get("seed", DEFAULT_SEED)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"task seed {seed!r}: expected an integer")
    return task["name"], seed, str(task.get("suite", ""))


class BridgelangPolicyServer(PredictModelServer):
    """A bridgelang policy behind vla-eval's ``PredictModelServer`` (see the module's docstring)."""

    def __init__(self, policy, factory=None):
        super().__init__()  # no chunk: a bridgelang policy answers one action per observation
        check_servable(policy.info)
        self.info = policy.info
        self.source = f"policy {policy.info.name!r}"
        self._factory = factory
        self._idle, self._sessions, self._lock = [policy], {}, threading.Lock()
        self.built = 1  # policies built so far (one per concurrent connection)
        self.episodes: list[dict] = []  # what each episode_start reset the policy with

    # -- the hello ------------------------------------------------------------------------------
    def get_observation_params(self) -> dict:
        return dict(OBSERVATION_PARAMS)

    def get_action_spec(self) -> dict:
        return dict(LIBERO_ACTION_SPEC)

    def get_observation_spec(self) -> dict:
        return {"agentview": IMAGE_RGB, "wrist": IMAGE_RGB, "state": STATE_EEF_POS_AA_GRIP, "language": LANGUAGE}

    # -- a policy per connection ----------------------------------------------------------------
    def _take(self, session: str):
        with self._lock:
            if session in self._sessions:
                return self._sessions[session]
            if self._idle:
                policy = self._idle.pop()
            elif self._factory is None:
                raise RuntimeError(f"{self.source} is playing another connection's episode and this server builds no "
                                   "second one")
            else:
                policy = None
        if policy is None:
            policy = self._factory()
            policy.health()
            self.built += 1
            log.info("built a second policy for a concurrent connection (%d in all)", self.built)
        with self._lock:
            self._sessions[session] = policy
        return policy

    def _release(self, session: str) -> None:
        with self._lock:
            policy = self._sessions.pop(session, None)
            if policy is not None:
                self._idle.append(policy)

    async def on_episode_start(self, config, ctx) -> None:
        await super().on_episode_start(config, ctx)
        instruction, seed, suite = episode_terms(config)
        policy = await anyio.to_thread.run_sync(self._take, ctx.session_id)
        try:
            await anyio.to_thread.run_sync(functools.partial(policy.reset, instruction, seed, suite=suite),
                                           limiter=self._thread_limiter)
        except BaseException:
            self._release(ctx.session_id)
            raise
        self.episodes.append({"instruction": instruction, "seed": seed, "suite": suite})

    async def on_episode_end(self, result, ctx) -> None:
        await super().on_episode_end(result, ctx)
        self._release(ctx.session_id)

    def predict(self, obs, ctx) -> dict:
        policy = self._sessions.get(ctx.session_id)
        if policy is None:
            raise RuntimeError("an observation outside an episode: episode_start comes first (or it failed)")
        action = check_action(policy.act(bridgelang_observation(obs)), self.source)
        return {"actions": action.astype(np.float32)}

    def close(self) -> None:
        with self._lock:
            policies = self._idle + list(self._sessions.values())
        for policy in policies:
            policy.close()


class StandinBridgelangPolicyServer(BridgelangPolicyServer):
    """The same, serving a stand-in policy: vla-eval's hello names the class, and this name says stand-in."""


def policy_server(policy, factory=None) -> BridgelangPolicyServer:
    standin = policy.info.kind == "stand-in"
    cls = StandinBridgelangPolicyServer if standin else BridgelangPolicyServer
    assert cls.__name__.startswith(STANDIN_PREFIX) == standin
    return cls(policy, factory)


def serve(server: BridgelangPolicyServer, host: str, port: int) -> None:
    """vla-eval's own blocking entry point (``model_servers.serve.serve``: ``serve_async`` under anyio)."""
    try:
        vla_eval_serve(server, host=host, port=port)
    finally:
        server.close()
