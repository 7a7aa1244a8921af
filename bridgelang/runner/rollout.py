"""Play one episode under a protocol and return its record.

An exception inside the episode (policy, planner or simulator) ends that episode with
status ``error`` and its reason; it never ends the run.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass

import numpy as np

from bridgelang.envs.protocol import SETTLE_ACTION, Protocol
from bridgelang.analysis.failure_modes import trajectory_features
from bridgelang.core.record import EpisodeRecord


@dataclass
class Timer:
    """Accumulates seconds spent in one part of the loop."""

    total: float = 0.0

    def __enter__(self):
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.total += time.perf_counter() - self._t


def run_episode(env, policy, record: EpisodeRecord, protocol: Protocol, instruct=None) -> EpisodeRecord:
    """Play ``record``'s (task, init state) with ``policy`` and fill in the outcome fields.

    ``instruct(env, record)``, when given, runs once on the settled first frame, before the
    first action: it plans, fills the record's plan fields and sets ``record.instruction``.
    """
    record.started_at = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    start = time.perf_counter()
    sim, pol, plan = Timer(), Timer(), Timer()
    eef, actions = [], []  # kept for the failure-mode features
    try:
        _play(env, policy, record, protocol, sim, pol, plan, instruct, eef, actions)
    except Exception as exc:  # noqa: BLE001 - any failure is recorded, the run goes on
        record.status = "error"
        record.error = f"{type(exc).__name__}: {exc}\n{_short_traceback()}"
    if eef:
        record.trajectory = trajectory_features(eef, actions)
    record.sim_s, record.policy_s, record.plan_s = sim.total, pol.total, plan.total
    record.wall_s = time.perf_counter() - start
    return record


def _play(env, policy, record, protocol, sim: Timer, pol: Timer, plan: Timer, instruct, eef: list, actions: list) -> None:
    with sim:
        reset_and_settle(env, record.init_state, protocol)
    if instruct is not None:
        with plan:
            instruct(env, record)
    if not policy.info.needs_cameras:
        env.set_cameras(False)  # the planner has had its first frame; rendering costs ~170 ms a step
    privileged = policy.info.privileged
    with pol:
        policy.reset(record.instruction, record.seed)
    for t in range(record.max_steps):
        obs = env.observation(record.instruction, privileged=privileged)
        eef.append(np.array(obs.eef_pos, dtype=np.float64))
        with pol:
            action = np.asarray(policy.act(obs), dtype=np.float64)
        actions.append(action)
        with sim:
            env.step(action)
            done = env.success()
        record.steps = t + 1
        if done:
            record.success, record.first_success_step = True, t + 1
            return


def reset_and_settle(env, init_state: int, protocol: Protocol) -> None:
    """The protocol's start of an episode: reset to the init state, then let objects land
    (they start ~7 cm up) with the settle action."""
    env.reset(init_state)
    for _ in range(protocol.settle_steps):
        env.step(SETTLE_ACTION)


def _short_traceback(limit: int = 4) -> str:
    return "".join(traceback.format_exc(limit=-limit)).strip()[-1500:]
