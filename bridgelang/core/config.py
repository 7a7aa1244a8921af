"""What a run is: the backends and protocol that play it (``RunConfig``, hashed) and the cases
it plays (``BenchConfig``).

Both check themselves on construction, so an unknown suite, mode, policy or planner fails at
collection with the list of valid names, before any simulator starts. The config hash names
exactly what makes two runs' episodes comparable: policy and its options, planner and its
options, the protocol (seeding rule included), the simulator path and the simulator packages'
versions. Resuming,
merging and baselines are keyed by it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from bridgelang.core.case import MAIN_SUITES, Case
from bridgelang.core.record import SIMULATOR_PACKAGES, versions
from bridgelang.envs.protocol import DEFAULT_SIM, check_sim, get_protocol
from bridgelang.envs.suites import N_INIT_STATES, check_suite
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES
from bridgelang.text.fuse import PLAN_MODES, check_modes

DEFAULT_SEED = 7  # the OpenVLA protocol's seed
DEFAULT_EPISODES = 5


def simulator_versions() -> dict[str, str]:
    v = versions()
    return {k: v[k] for k in SIMULATOR_PACKAGES}


@dataclass(frozen=True)
class RunConfig:
    """Who plays the episodes and under which rules; ``hash`` identifies it."""

    policy: str = "scripted"
    planner: str = "scene"
    protocol: str = "openvla"
    policy_options: dict = field(default_factory=dict)  # e.g. {"disabled_skills": "push"} (scripted)
    planner_options: dict = field(default_factory=dict)  # e.g. {"model_path": ...} (hf)
    simulator: dict = field(default_factory=simulator_versions)
    sim: str = DEFAULT_SIM  # the simulator path (envs.protocol.SIM_PATHS)

    def __post_init__(self):
        check_sim(self.sim)
        POLICIES.check(self.policy)
        PLANNERS.check(self.planner)
        get_protocol(self.protocol)

    def as_record(self) -> dict:
        return {**asdict(self), "protocol_rules": get_protocol(self.protocol).as_record()}

    @property
    def hash(self) -> str:
        record = self.as_record()
        if record["sim"] == "stock":  # the path every run before the others existed used: their hashes stay
            del record["sim"]
        text = json.dumps(record, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def differences(self, other: dict) -> list[str]:
        """What differs from another run's recorded ``as_record()``, one line per field."""
        return record_differences(other, self.as_record())

    @classmethod
    def from_record(cls, record: dict) -> "RunConfig":
        """The configuration a run.json's ``run_config`` names, on this machine's simulator."""
        return cls(**{k: record[k] for k in ("policy", "planner", "protocol")},
                   policy_options=record.get("policy_options", {}), planner_options=record.get("planner_options", {}),
                   sim=record.get("sim", "stock"))


def record_differences(old: dict, new: dict) -> list[str]:
    """``field: old -> new`` for every field of two recorded RunConfigs that differs."""
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


@dataclass(frozen=True)
class BenchConfig:
    """The cases a run plays, and the RunConfig that plays them."""

    suites: tuple[str, ...] = MAIN_SUITES
    modes: tuple[str, ...] = ("none", "cleaned")
    init_states: tuple[int, ...] = tuple(range(DEFAULT_EPISODES))
    seeds: tuple[int, ...] = (DEFAULT_SEED,)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self):
        for suite in self.suites:
            check_suite(suite)
        planless = [m for m in self.modes if m in PLAN_MODES]
        if self.run.planner == "none" and planless:
            raise ValueError(
                f"fusion modes {', '.join(planless)} need a plan, and --planner none makes none; "
                f"use --modes none or a planner (available: {', '.join(PLANNERS.names())})"
            )
        bad = [i for i in self.init_states if not 0 <= i < N_INIT_STATES]
        if bad or not self.init_states:
            raise ValueError(f"init states must be in 0..{N_INIT_STATES - 1}, got {list(self.init_states)}")
        if not self.seeds:
            raise ValueError("at least one seed is needed")

    # the run's backends, read through the config for brevity
    @property
    def policy(self) -> str:
        return self.run.policy

    @property
    def planner(self) -> str:
        return self.run.planner

    @property
    def protocol(self) -> str:
        return self.run.protocol

    @classmethod
    def from_options(cls, *, suites, modes, episodes, init_states, seeds, policy, planner, protocol,
                     planner_options=None, policy_options=None, sim=DEFAULT_SIM):
        if init_states:
            states = tuple(_ints(init_states, "--init-states"))
        else:
            if episodes < 1 or episodes > N_INIT_STATES:
                raise ValueError(f"--episodes must be 1..{N_INIT_STATES}, got {episodes}")
            states = tuple(range(episodes))
        run = RunConfig(policy=policy, planner=planner, protocol=protocol, sim=sim,
                        policy_options=dict(policy_options or {}), planner_options=dict(planner_options or {}))
        return cls(suites=tuple(s.strip() for s in suites.split(",") if s.strip()), modes=check_modes(modes),
                   init_states=states, seeds=tuple(_ints(seeds, "--seeds")), run=run)

    def cases(self, n_tasks) -> list[Case]:
        """Every case, grouped by task so a worker's env is reused across a task's episodes."""
        return [
            Case(suite, task_id, init, seed, mode)
            for suite in self.suites
            for task_id in range(n_tasks(suite))
            for init in self.init_states
            for seed in self.seeds
            for mode in self.modes
        ]

    def as_record(self) -> dict:
        """run.json's ``config``: the case selection with the run's fields beside it (flat, as
        baselines and reports read it)."""
        run = self.run.as_record()
        return {"suites": list(self.suites), "modes": list(self.modes), "init_states": list(self.init_states),
                "seeds": list(self.seeds), **{k: run[k] for k in ("policy", "planner", "protocol", "policy_options",
                                                                  "planner_options", "sim")}}


def _ints(text: str, option: str) -> list[int]:
    try:
        return [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{option} takes comma-separated integers, got {text!r}") from None


def key_values(pairs: list[str], option: str = "--planner-option") -> dict:
    """``["model_path=/m", "dtype=bfloat16"]`` -> {"model_path": "/m", "dtype": "bfloat16"}."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{option} expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value
    return out
