"""A benchmark session inside one process: one env at a time, one policy, one planner.

Cases arrive grouped by task, so the env of the current task is reused until the next task
starts; after an episode error the env is rebuilt, since its simulator may be broken. Reuse
does not change what a case plays: every reset is seeded from the case.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from bridgelang.core.case import Case, donor_task
from bridgelang.core.record import EpisodeRecord, versions
from bridgelang.core.store import RECORDS, append_record
from bridgelang.envs.kept_reset import DEFAULT_RESET
from bridgelang.envs.shading import DEFAULT_SHADING
from bridgelang.envs.libero_env import CAMERAS, LiberoEnv
from bridgelang.envs.protocol import DEFAULT_SIM, get_protocol
from bridgelang.envs.suites import get_task, tasks
from bridgelang.planners import PLANNERS
from bridgelang.planners.cache import PlanCache
from bridgelang.policies import POLICIES
from bridgelang.runner.config import BenchConfig, RunConfig
from bridgelang.runner.instruct import DonorFrame, Instruction, Instructor, first_frame
from bridgelang.runner.rollout import Outcome, reset_and_settle, run_episode
from bridgelang.runner.video import VideoRecorder, write_live_video


class EnvPool:
    """Holds at most one env: the current task's."""

    def __init__(self, cameras: bool, camera_size: int, env_seed: int, camera_names=None, sim: str = DEFAULT_SIM,
                 reset: str = DEFAULT_RESET, shading: str = DEFAULT_SHADING):
        self.cameras, self.camera_size, self.env_seed, self.sim, self.reset = cameras, camera_size, env_seed, sim, reset
        self.shading = shading
        self.camera_names = camera_names
        self._key, self._env = None, None
        self.built = 0

    def get(self, task):
        if self._key != task.key:
            self.close()
            self._env = LiberoEnv(task, cameras=self.cameras, camera_size=self.camera_size, env_seed=self.env_seed,
                                  camera_names=self.camera_names or CAMERAS, sim=self.sim, reset=self.reset,
                                  shading=self.shading)
            self._key = task.key
            self.built += 1
        return self._env

    def discard(self) -> None:
        self.close()

    def close(self) -> None:
        env, self._env, self._key = self._env, None, None
        if env is not None:
            env.close()


class DonorFrames:
    """Mode ``other_plan``'s donor: the case of ``core.case.donor_task`` (same suite, init state
    and seed), reset and settled in an env of its own as its own episode would be, and the first
    frame its planner gets there, so the appended plan is the one that case's ``cleaned`` episode
    is given (the plan cache serves both). The episode's own env is not touched."""

    def __init__(self, envs: EnvPool, protocol, planner_info):
        self.envs, self.protocol, self.info = envs, protocol, planner_info

    def __call__(self, case: Case) -> DonorFrame:
        donor = Case(case.suite, donor_task(case.suite, case.task_id, len(tasks(case.suite))), case.init_state,
                     case.seed, case.mode)
        task = get_task(donor.suite, donor.task_id)
        env = self.envs.get(task)
        reset_and_settle(env, donor.init_state, donor.scene_seed, self.protocol)
        image, scene = first_frame(env, self.info, task.language)
        return DonorFrame(donor.task_id, task.language, image, scene)


def build_policy(run: RunConfig):
    return POLICIES.build(run.policy, **run.policy_options)


def build_planner(run: RunConfig, plan_cache: Path | None):
    planner = PLANNERS.build(run.planner, **run.planner_options)
    # plans are made once per (planner config, task, first frame) and reused across modes and runs
    return PlanCache(planner, plan_cache) if plan_cache and run.planner != "none" else planner


class BenchSession:
    def __init__(self, config: BenchConfig | RunConfig, run_id: str, reports_dir: Path, plan_cache: Path | None = None,
                 *, planner=None, cameras: bool | None = None, camera_names=None, video: str = "none"):
        run_config = config.run if isinstance(config, BenchConfig) else config
        self.run_id = run_id
        self.records_path = Path(reports_dir) / run_id / RECORDS
        self.protocol = get_protocol(run_config.protocol)
        self.policy = build_policy(run_config)
        self.policy.health()  # a client learns here what its server hosts (records name a stand-in as one)
        self.run_config = run_config.with_served(getattr(self.policy, "served", {}))
        self.planner = planner if planner is not None else build_planner(self.run_config, plan_cache)
        if cameras is None:
            cameras = self.policy.info.needs_cameras or self.planner.info.needs_image
        self.envs = EnvPool(cameras, self.protocol.camera_size, self.protocol.env_seed, camera_names,
                            sim=self.run_config.sim, reset=self.run_config.reset, shading=self.run_config.shading)
        self.config_hash = self.run_config.hash
        self.donors = DonorFrames(EnvPool(self.planner.info.needs_image, self.protocol.camera_size, self.protocol.env_seed,
                                          sim=self.run_config.sim, reset=self.run_config.reset,
                                          shading=self.run_config.shading), self.protocol,
                                  self.planner.info)
        # A camera-on policy's episode is filmed as it is played: its frames are rendered anyway, and
        # replaying a model behind a server is not guaranteed to retrace the episode.
        self.live_video = video if video != "none" and self.policy.info.needs_cameras else "none"

    def play(self, case: Case, on_step=None) -> EpisodeRecord:
        """Play one case and return its record, without storing it."""
        task = get_task(case.suite, case.task_id)
        env = self.envs.get(task)
        max_steps = self.protocol.max_steps_for(case.suite)
        instruction, outcome = run_episode(env, self.policy, case, task.language, max_steps, self.protocol,
                                           Instructor(self.planner, case.mode, self.donors), on_step=on_step,
                                           shortcut=task.shortcut_bddl, planner=self.planner,
                                           sequencing=self.run_config.sequencing_opts)
        if outcome.status == "error":
            self.envs.discard()
        return self.record(case, task, max_steps, instruction, outcome)

    def run(self, case: Case) -> EpisodeRecord:
        """Play one case and append its record to the run's store (and its video, when filmed live)."""
        recorder = VideoRecorder() if self.live_video != "none" else None
        record = self.play(case, on_step=recorder)
        append_record(self.records_path, record)
        if recorder is not None and (self.live_video == "all" or not record.succeeded):
            write_live_video(self.records_path.parent, record, recorder)
        return record

    def record(self, case: Case, task, max_steps: int, instruction: Instruction, outcome: Outcome) -> EpisodeRecord:
        """The episode's record, assembled once: the case, who played it, what it was told, how it ended."""
        info, pinfo = self.policy.info, self.planner.info
        return EpisodeRecord(
            suite=case.suite, task_id=case.task_id, init_state=case.init_state, seed=case.seed, mode=case.mode,
            run_id=self.run_id, config_hash=self.config_hash, task=task.language,
            policy=info.name, policy_kind=info.kind, planner=pinfo.name, planner_kind=pinfo.kind,
            protocol=self.protocol.name, sim=self.run_config.sim, reset=self.run_config.reset,
            shading=self.run_config.shading, max_steps=max_steps,
            versions=versions(),
            shortcut_task=task.shortcut_key or None, **fields_of(instruction), **fields_of(outcome))

    def close(self) -> None:
        self.envs.close()
        self.donors.envs.close()
        self.policy.close()
        if isinstance(self.planner, PlanCache):
            self.planner.close()


def fields_of(part) -> dict:
    """A dataclass's fields as keyword arguments, nested dataclasses kept as they are."""
    return {f.name: getattr(part, f.name) for f in dataclasses.fields(part)}
