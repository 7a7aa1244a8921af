"""A benchmark session inside one process: one env at a time, one policy, one planner.

Cases arrive grouped by task, so the env of the current task is reused until the next task
starts; after an episode error the env is rebuilt, since its simulator may be broken.
"""

from __future__ import annotations

from pathlib import Path

from bridgelang.core.config import BenchConfig, Case
from bridgelang.envs.protocol import get_protocol
from bridgelang.envs.suites import get_task
from bridgelang.runner.instruct import Instructor
from bridgelang.planners import PLANNERS
from bridgelang.planners.cache import PlanCache
from bridgelang.policies import POLICIES
from bridgelang.core.record import EpisodeRecord, append_jsonl
from bridgelang.runner.rollout import run_episode


class EnvPool:
    """Holds at most one env: the current task's."""

    def __init__(self, cameras: bool, camera_size: int, env_seed: int):
        self.cameras, self.camera_size, self.env_seed = cameras, camera_size, env_seed
        self._key, self._env = None, None
        self.built = 0

    def get(self, task):
        if self._key != task.key:
            self.close()
            from bridgelang.envs.libero_env import LiberoEnv

            self._env = LiberoEnv(task, cameras=self.cameras, camera_size=self.camera_size, env_seed=self.env_seed)
            self._key = task.key
            self.built += 1
        return self._env

    def discard(self) -> None:
        self.close()

    def close(self) -> None:
        env, self._env, self._key = self._env, None, None
        if env is not None:
            env.close()


class BenchSession:
    def __init__(self, config: BenchConfig, run_id: str, reports_dir: Path, plan_cache: Path | None = None):
        self.config, self.run_id = config, run_id
        self.records_path = Path(reports_dir) / run_id / "episodes.jsonl"
        self.protocol = get_protocol(config.protocol)
        self.policy = POLICIES.build(config.policy, **config.policy_options)
        planner = PLANNERS.build(config.planner, **config.planner_options)
        # plans are made once per (planner config, task, first frame) and reused across modes and runs
        self.planner = PlanCache(planner, plan_cache) if plan_cache and config.planner != "none" else planner
        cameras = self.policy.info.needs_cameras or self.planner.info.needs_image
        self.envs = EnvPool(cameras, self.protocol.camera_size, self.protocol.env_seed)

    def run(self, case: Case) -> EpisodeRecord:
        task = get_task(case.suite, case.task_id)
        env = self.envs.get(task)
        record = self.new_record(case, task)
        run_episode(env, self.policy, record, self.protocol, Instructor(self.planner, case.mode))
        if record.status != "ok":
            self.envs.discard()
        append_jsonl(self.records_path, record.to_json())
        return record

    def new_record(self, case: Case, task) -> EpisodeRecord:
        info, pinfo = self.policy.info, self.planner.info
        return EpisodeRecord(
            run_id=self.run_id,
            suite=case.suite,
            task_id=case.task_id,
            task=task.language,
            init_state=case.init_state,
            seed=case.seed,
            mode=case.mode,
            policy=info.name,
            policy_kind=info.kind,
            planner=pinfo.name,
            planner_kind=pinfo.kind,
            instruction=task.language,  # the Instructor fuses the plan in on the first frame
            protocol=self.protocol.name,
            max_steps=self.protocol.max_steps_for(case.suite),
        )

    def close(self) -> None:
        self.envs.close()
        if isinstance(self.planner, PlanCache):
            self.planner.close()
