"""What a run is: the backends and protocol that play it (``RunConfig``, hashed) and the cases
it plays (``BenchConfig``).

Both check themselves on construction, so an unknown suite, mode, policy, planner or option
fails with the valid names before any simulator starts (the bench checks each of its options
before building them: ``runner.usage``). Options are coerced into the backend's options
dataclass (``bridgelang.options``) and kept with their defaults filled in. The config hash
names exactly what makes two runs' episodes comparable: policy and the options that change what
it does, planner likewise, what a policy's server said it hosts, the protocol (seeding rule
included), the simulator path (not the reset path while it plays LIBERO's trajectories: ``envs.kept_reset``),
the simulator packages' versions and the sequenced arms' options
(``runner.sequencing``). Options at their default and transport-only options (an address, a
timeout) are not in it, so spelling out a default, or serving the same model on another port, is
the same configuration. Resuming, merging and baselines are keyed by it. The CPU class in the
run's versions (``core.cpu``) is not in it: it decides whether trajectory hashes can match, not
whether two runs' outcomes compare.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import asdict, dataclass, field

from bridgelang import options as opts
from bridgelang.core.case import DEFAULT_SEED, DELIVERIES, DETECTORS, MAIN_SUITES, Arm, Case, arms
from bridgelang.core.record import SIMULATOR_PACKAGES, versions
from bridgelang.core.run import CaseSelection, Resumed, RunMeta, record_differences
from bridgelang.core.store import git_commit
from bridgelang.envs.kept_reset import DEFAULT_RESET, SAME_TRAJECTORIES, check_reset
from bridgelang.envs.shading import DEFAULT_SHADING, check_shading
from bridgelang.envs.protocol import DEFAULT_SIM, check_sim, get_protocol
from bridgelang.envs.suites import N_INIT_STATES, check_suite
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES
from bridgelang.registry import check_name
from bridgelang.runner.sequencing import SequencingOptions, sequencing_options
from bridgelang.text.fuse import PLAN_MODES, check_modes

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
    policy_options: dict = field(default_factory=dict)  # e.g. {"disabled_skills": "push"}; stored filled in
    planner_options: dict = field(default_factory=dict)  # e.g. {"model_path": ...} (hf); stored filled in
    simulator: dict = field(default_factory=simulator_versions)
    sim: str = DEFAULT_SIM  # the simulator path (envs.protocol.SIM_PATHS)
    reset: str = DEFAULT_RESET  # the reset path (envs.kept_reset.RESETS): LIBERO's full rebuild, or the kept model
    shading: str = DEFAULT_SHADING  # how camera frames are shaded (envs.shading.SHADINGS): the protocol's, or flat
    served: dict = field(default_factory=dict)  # what the policy's server said it hosts (``with_served``)
    sequencing: dict = field(default_factory=dict)  # the sequenced arms' detectors and replanning; stored filled in

    def __post_init__(self):
        check_sim(self.sim)
        check_reset(self.reset)
        check_shading(self.shading)
        POLICIES.check(self.policy)
        PLANNERS.check(self.planner)
        get_protocol(self.protocol)
        object.__setattr__(self, "policy_options", opts.filled(self.policy_opts))
        object.__setattr__(self, "planner_options", opts.filled(self.planner_opts))
        object.__setattr__(self, "sequencing", opts.filled(self.sequencing_opts))

    @property
    def policy_opts(self):
        """The policy's options object (its ``Options`` dataclass)."""
        return POLICIES.options(self.policy, self.policy_options)

    @property
    def planner_opts(self):
        return PLANNERS.options(self.planner, self.planner_options)

    @property
    def sequencing_opts(self) -> SequencingOptions:
        return sequencing_options(self.sequencing)

    def with_served(self, served: dict) -> "RunConfig":
        """This configuration once the policy's server has said what it hosts (``Policy.served``)."""
        return dataclasses.replace(self, served=dict(served or {}))

    def as_record(self) -> dict:
        return {**asdict(self), "protocol_rules": get_protocol(self.protocol).as_record()}

    def identity(self) -> dict:
        """What the hash covers: the record, with options reduced to ``options.identity`` and
        the served model where a server named one."""
        record = self.as_record()
        record["policy_options"] = opts.identity(self.policy_opts, served=bool(self.served))
        record["planner_options"] = opts.identity(self.planner_opts)
        if not self.served:
            del record["served"]
        record["sequencing"] = opts.identity(self.sequencing_opts)
        if not record["sequencing"]:  # at its defaults: every configuration from before sequenced arms keeps its hash
            del record["sequencing"]
        if record["sim"] == "stock":  # the path every run before the others existed used: their hashes stay
            del record["sim"]
        if record["reset"] in SAME_TRAJECTORIES:  # LIBERO's own reset, or one that plays its trajectories
            del record["reset"]
        if record["shading"] == DEFAULT_SHADING:  # and the protocol's frames
            del record["shading"]
        return record

    @property
    def hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def differences(self, other: dict) -> list[str]:
        """What differs from another run's recorded ``as_record()``, one line per field (per
        option for the options), after reading that record as this code would."""
        return config_differences(other, self.as_record())

    @classmethod
    def from_record(cls, record: dict) -> "RunConfig":
        """The configuration a run.json's ``run_config`` names, on this machine's simulator."""
        return cls(**{k: record[k] for k in ("policy", "planner", "protocol")},
                   policy_options=record.get("policy_options", {}), planner_options=record.get("planner_options", {}),
                   sim=record.get("sim", "stock"), reset=record.get("reset", "full"),
                   shading=record.get("shading", DEFAULT_SHADING), served=record.get("served", {}),
                   sequencing=record.get("sequencing", {}))


def config_differences(old: dict, new: dict) -> list[str]:
    """What differs between two recorded run configurations (``RunConfig.as_record()``), one line
    per field and per option, each record read as this code reads it (options filled in) where
    it can be; a record it cannot read is compared as written."""
    old, new = _normalised(old), _normalised(new)
    out = []
    for key in ("policy_options", "planner_options", "sequencing"):
        a, b = old.get(key) or {}, new.get(key) or {}
        label = key.split("_")[0]
        out += [f"{label} option {k}: {a.get(k, '(not recorded)')!r} -> {b.get(k, '(not recorded)')!r}"
                for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    rest = record_differences({k: v for k, v in old.items() if not k.endswith("_options") and k != "sequencing"},
                              {k: v for k, v in new.items() if not k.endswith("_options") and k != "sequencing"})
    return out + rest


def _normalised(record: dict) -> dict:
    """The record with its options as this code fills them in (everything else as recorded)."""
    if not record:
        return {}
    # recorded before the simulator paths, the reset paths, or before servers said what they host
    record = {**record, "sim": record.get("sim", "stock"), "reset": record.get("reset", "full"),
              "shading": record.get("shading", DEFAULT_SHADING), "served": record.get("served", {})}
    try:
        read = RunConfig.from_record(record)
    except (ValueError, KeyError, TypeError):
        return record
    return {**record, "policy_options": read.policy_options, "planner_options": read.planner_options,
            "sequencing": read.sequencing}


@dataclass(frozen=True)
class BenchConfig:
    """The cases a run plays, and the RunConfig that plays them. ``modes`` are arms
    (``core.case.Arm``): a fusion mode, or one with a sequenced delivery after a dash."""

    suites: tuple[str, ...] = MAIN_SUITES
    modes: tuple[str, ...] = ("none", "cleaned")
    init_states: tuple[int, ...] = tuple(range(DEFAULT_EPISODES))
    seeds: tuple[int, ...] = (DEFAULT_SEED,)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self):
        for suite in self.suites:
            check_suite(suite)
        planless = [m for m in self.modes if Arm.parse(m).mode in PLAN_MODES]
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
                     planner_options=None, policy_options=None, sim=DEFAULT_SIM, delivery="append", detector="oracle",
                     sequencing=None, reset=DEFAULT_RESET, shading=DEFAULT_SHADING):
        if init_states:
            states = tuple(_ints(init_states, "--init-states"))
        else:
            if episodes < 1 or episodes > N_INIT_STATES:
                raise ValueError(f"--episodes must be 1..{N_INIT_STATES}, got {episodes}")
            states = tuple(range(episodes))
        run = RunConfig(policy=policy, planner=planner, protocol=protocol, sim=sim, reset=reset, shading=shading,
                        policy_options=dict(policy_options or {}), planner_options=dict(planner_options or {}),
                        sequencing=dict(sequencing or {}))
        deliveries = _names(delivery, "--delivery", DELIVERIES)
        detectors = _names(detector, "--detector", DETECTORS)
        return cls(suites=tuple(s.strip() for s in suites.split(",") if s.strip()),
                   modes=arms(check_modes(modes), deliveries, detectors),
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

    def with_served(self, served: dict) -> "BenchConfig":
        return dataclasses.replace(self, run=self.run.with_served(served))

    def selection(self) -> CaseSelection:
        """run.json's ``config``: the case selection with the run's backends beside it."""
        r = self.run
        return CaseSelection(self.suites, self.modes, self.init_states, self.seeds, r.policy, r.planner, r.protocol,
                             r.policy_options, r.planner_options, r.sim)

    def run_meta(self, run_id: str, *, shard: str | None = None, plan_cache: str | None = None,
                 args: tuple[str, ...] = (), failure_mode_thresholds: dict | None = None) -> RunMeta:
        """A new run's run.json (the thresholds: those its failure modes are labelled with)."""
        return RunMeta(run_id=run_id, config_hash=self.run.hash, config=self.selection(), run_config=self.run.as_record(),
                       commit=git_commit(), seeding=get_protocol(self.protocol).seeding, sim=self.run.sim, shard=shard,
                       plan_cache=plan_cache, versions=versions(), failure_mode_thresholds=dict(failure_mode_thresholds or {}),
                       args=tuple(args))


def resumed(meta: RunMeta, args: tuple[str, ...]) -> RunMeta:
    """``meta`` with one more ``--resume`` entry."""
    entry = Resumed(at=time.strftime("%Y-%m-%dT%H:%M:%S%z"), commit=git_commit(), args=tuple(args))
    return dataclasses.replace(meta, resumed=(*meta.resumed, entry))


def _names(text: str, option: str, valid) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(x.strip() for x in str(text).split(",") if x.strip()))
    if not names:
        raise ValueError(f"{option}: no name given in {text!r}; expected some of {', '.join(valid)}")
    return tuple(check_name(option.lstrip("-"), n, list(valid)) for n in names)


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
