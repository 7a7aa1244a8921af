"""The benchmark's configuration: which cases to play, with what, under which protocol.

It checks itself on construction so that an unknown suite, mode, policy or planner fails at
collection with the list of valid names, before any simulator starts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from bridgelang.envs.protocol import get_protocol
from bridgelang.envs.suites import MAIN_SUITES, N_INIT_STATES, check_suite
from bridgelang.text.fuse import PLAN_MODES, check_modes
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES

DEFAULT_SEED = 7  # the OpenVLA protocol's seed
DEFAULT_EPISODES = 5


@dataclass(frozen=True)
class Case:
    suite: str
    task_id: int
    init_state: int
    seed: int
    mode: str

    @property
    def id(self) -> str:
        return f"{self.suite}-t{self.task_id:02d}-i{self.init_state:02d}-s{self.seed}-{self.mode}"

    @property
    def task_key(self) -> str:
        return f"{self.suite}-t{self.task_id:02d}"


@dataclass(frozen=True)
class BenchConfig:
    suites: tuple[str, ...] = MAIN_SUITES
    modes: tuple[str, ...] = ("none", "cleaned")
    init_states: tuple[int, ...] = tuple(range(DEFAULT_EPISODES))
    seeds: tuple[int, ...] = (DEFAULT_SEED,)
    policy: str = "scripted"
    planner: str = "scene"
    protocol: str = "openvla"
    planner_options: dict = field(default_factory=dict)  # e.g. {"model_path": ...} for hf
    policy_options: dict = field(default_factory=dict)  # e.g. {"disabled_skills": "push"} (scripted)

    def __post_init__(self):
        for suite in self.suites:
            check_suite(suite)
        POLICIES.check(self.policy)
        PLANNERS.check(self.planner)
        get_protocol(self.protocol)
        planless = [m for m in self.modes if m in PLAN_MODES]
        if self.planner == "none" and planless:
            raise ValueError(
                f"fusion modes {', '.join(planless)} need a plan, and --planner none makes none; "
                f"use --modes none or a planner (available: {', '.join(PLANNERS.names())})"
            )
        bad = [i for i in self.init_states if not 0 <= i < N_INIT_STATES]
        if bad or not self.init_states:
            raise ValueError(f"init states must be in 0..{N_INIT_STATES - 1}, got {list(self.init_states)}")
        if not self.seeds:
            raise ValueError("at least one seed is needed")

    @classmethod
    def from_options(cls, *, suites, modes, episodes, init_states, seeds, policy, planner, protocol,
                     planner_options=None, policy_options=None):
        if init_states:
            states = tuple(_ints(init_states, "--init-states"))
        else:
            if episodes < 1 or episodes > N_INIT_STATES:
                raise ValueError(f"--episodes must be 1..{N_INIT_STATES}, got {episodes}")
            states = tuple(range(episodes))
        return cls(
            suites=tuple(s.strip() for s in suites.split(",") if s.strip()),
            modes=check_modes(modes),
            init_states=states,
            seeds=tuple(_ints(seeds, "--seeds")),
            policy=policy,
            planner=planner,
            protocol=protocol,
            planner_options=dict(planner_options or {}),
            policy_options=dict(policy_options or {}),
        )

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
        return asdict(self)


def _ints(text: str, option: str) -> list[int]:
    try:
        return [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{option} takes comma-separated integers, got {text!r}") from None


def planner_options(pairs: list[str], option: str = "--planner-option") -> dict:
    """``["model_path=/m", "dtype=bfloat16"]`` -> {"model_path": "/m", "dtype": "bfloat16"}."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{option} expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value
    return out
