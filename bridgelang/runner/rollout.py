"""Play one episode under a protocol and return its record.

An exception inside the episode (policy, planner or simulator) ends that episode with status
``error`` and its reason; a ``Refusal`` from the policy ends it as a failure with status
``refused``. Neither ends the run.
"""

from __future__ import annotations

import hashlib
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np

from bridgelang.analysis.failure_modes import trajectory_features
from bridgelang.core.errors import Refusal
from bridgelang.core.record import EpisodeRecord
from bridgelang.envs.protocol import SETTLE_ACTION, Protocol


@dataclass
class Timer:
    """Accumulates seconds spent in one part of the loop."""

    total: float = 0.0

    def __enter__(self):
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.total += time.perf_counter() - self._t


def run_episode(env, policy, record: EpisodeRecord, protocol: Protocol, instruct=None, on_step=None) -> EpisodeRecord:
    """Play ``record``'s case with ``policy`` and fill in the outcome fields.

    ``instruct(env, record)``, when given, runs once on the settled first frame, before the
    first action: it plans, fills the record's plan fields and sets ``record.instruction``.
    ``on_step(env)``, when given, runs after the settle and after every step (a video recorder).
    """
    record.started_at = datetime.now(timezone.utc).isoformat(timespec="milliseconds")
    record.scene_seed = record.case.scene_seed
    start = time.perf_counter()
    timers = {"sim": Timer(), "policy": Timer(), "plan": Timer()}
    eef, actions = [], []  # kept for the failure-mode features and the trajectory hash
    try:
        _play(env, policy, record, protocol, timers, instruct, eef, actions, on_step)
    except Refusal as exc:
        record.status, record.error = "refused", str(exc)
    except Exception as exc:  # noqa: BLE001 - any failure is recorded, the run goes on
        record.status = "error"
        record.error = f"{type(exc).__name__}: {exc}\n{_short_traceback()}"
    if eef:
        record.trajectory = trajectory_features(eef, actions)
    if record.status != "error":
        record.trajectory_hash = trajectory_hash(actions, env.state_digest())
    record.sim_s, record.policy_s, record.plan_s = (timers[k].total for k in ("sim", "policy", "plan"))
    record.wall_s = time.perf_counter() - start
    return record


def _play(env, policy, record, protocol, timers, instruct, eef: list, actions: list, on_step) -> None:
    sim, pol = timers["sim"], timers["policy"]
    with sim:
        reset_and_settle(env, record.init_state, record.scene_seed, protocol)
    if instruct is not None:
        with timers["plan"]:
            instruct(env, record)
    if on_step is not None:
        on_step(env)
    elif not policy.info.needs_cameras:
        env.set_cameras(False)  # the planner has had its first frame; rendering costs ~170 ms a step
    privileged = policy.info.privileged
    with pol:
        policy.reset(record.instruction, record.scene_seed, suite=record.suite)
    for t in range(record.max_steps):
        obs = env.observation(record.instruction, privileged=privileged)
        eef.append(np.array(obs.eef_pos, dtype=np.float64))
        with pol:
            action = np.asarray(policy.act(obs), dtype=np.float64)
        actions.append(action)
        with sim:
            env.step(action)
            done = env.success()
        if on_step is not None:
            on_step(env)
        record.steps = t + 1
        if done:
            record.success, record.first_success_step = True, t + 1
            return


def reset_and_settle(env, init_state: int, scene_seed: int, protocol: Protocol) -> None:
    """The protocol's start of an episode: the seeded reset to the init state, then let objects
    land (they start ~7 cm up) with the settle action."""
    env.reset(init_state, scene_seed)
    for _ in range(protocol.settle_steps):
        env.step(SETTLE_ACTION)


def trajectory_hash(actions: list, final_state_digest: bytes) -> str:
    """Identifies what happened: every action sent and the simulator state it ended in."""
    h = hashlib.sha256()
    for a in actions:
        h.update(np.asarray(a, dtype=np.float64).tobytes())
    h.update(final_state_digest)
    return h.hexdigest()[:20]


def _short_traceback(limit: int = 4) -> str:
    return "".join(traceback.format_exc(limit=-limit)).strip()[-1500:]
