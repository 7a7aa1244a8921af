"""Replaying a recorded case with the camera on, and checking that it is the same episode.

Cases are deterministic (every reset is seeded from the case), so a case played again under
the run's configuration retraces its record: the same outcome and the same trajectory hash.
The policy gets exactly the recorded instruction: the planner's recorded text is replayed
(``RecordedPlanner``) instead of asking the planner again, which may be a server that is gone.
Rendering reads the simulator without changing it, so turning the camera on changes nothing.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from bridgelang.core.case import Case
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.store import VIDEOS, append_line, read_run
from bridgelang.envs.libero_env import CAMERAS
from bridgelang.planners import PLANNERS, NoPlanner, PlannerInfo
from bridgelang.planners.result import error_result, result_from_text
from bridgelang.policies import POLICIES
from bridgelang.runner.config import RunConfig
from bridgelang.runner.session import BenchSession
from bridgelang.runner.video import VIDEO_CAMERA, VideoRecorder


class RecordedPlanner:
    """Gives back the plan text an episode's record holds, as the planner gave it then: a
    sequenced arm's calls in the order they were made (its replans come at the same steps)."""

    def __init__(self, record: EpisodeRecord, info):
        self.record = record
        self.info = dataclasses.replace(info, needs_image=False, privileged=False)
        self.config_hash = "recorded"
        self.calls = 0

    def plan(self, image, task: str, scene=None):
        r, ids = self.record, dict(planner_id=self.info.name, config_hash="recorded", latency_s=0.0)
        status, raw, error, cached = r.plan_status, r.plan_raw, r.plan_error, r.plan_cached
        if r.sequenced is not None and r.sequenced.plans:
            made = r.sequenced.plans[min(self.calls, len(r.sequenced.plans) - 1)]
            status, raw, error, cached = made["status"], made["raw"], made["error"], made["cached"]
        self.calls += 1
        if status == "error":
            return error_result(error or "recorded as an error", **ids)
        return dataclasses.replace(result_from_text(raw or "", **ids), cached=bool(cached))


@dataclass
class Replayed:
    record: EpisodeRecord  # as recorded
    replayed: EpisodeRecord  # as played again
    video: Path | None

    @property
    def same_outcome(self) -> bool:
        return self.record.outcome == self.replayed.outcome

    @property
    def same_trajectory(self) -> bool:
        return self.record.trajectory_hash is not None and self.record.trajectory_hash == self.replayed.trajectory_hash

    @property
    def same(self) -> bool:
        return self.same_outcome and self.same_trajectory and self.record.instruction == self.replayed.instruction

    def line(self) -> str:
        verdict = "the same episode" if self.same else "DIFFERS from its record"
        where = f" -> {self.video}" if self.video else ""
        return (f"replay {self.record.case_id}: {verdict} (recorded {_outcome(self.record)}, hash "
                f"{self.record.trajectory_hash}; replayed {_outcome(self.replayed)}, hash {self.replayed.trajectory_hash}){where}")


def _outcome(r: EpisodeRecord) -> str:
    return r.status if r.status != "ok" else ("success" if r.success else "failure")


class Replayer:
    """Plays cases of one recorded run again, one env per task (reused like the bench's)."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.meta, records = read_run(self.run_dir)
        if not self.meta.run_config:
            raise ValueError(f"run {self.meta.run_id!r} records no run_config in its run.json: it cannot be replayed")
        self.records = {r.case_id: r for r in records}  # a case recorded twice: its last record
        self.run_config = RunConfig.from_record(self.meta.run_config)
        needs_cameras = POLICIES.factory(self.run_config.policy).info.needs_cameras
        cameras = CAMERAS if needs_cameras else (VIDEO_CAMERA,)
        self.session = BenchSession(self.run_config, f"replay-{self.meta.run_id}", self.run_dir / "replays",
                                    planner=NoPlanner(), cameras=True, camera_names=cameras)
        self.notes = []
        if self.session.config_hash != self.meta.config_hash:
            self.notes.append(f"note: replaying under config {self.session.config_hash}, the run recorded "
                              f"{self.meta.config_hash}: " + "; ".join(self.session.run_config.differences(self.meta.run_config)))

    def record_of(self, case_id: str) -> EpisodeRecord:
        Case.parse(case_id)
        if case_id not in self.records:
            raise ValueError(f"case {case_id!r} is not in run {self.meta.run_id} ({len(self.records)} cases recorded)")
        return self.records[case_id]

    def replay(self, case_id: str, video: Path | None = None) -> Replayed:
        record = self.record_of(case_id)
        self.session.planner = RecordedPlanner(record, _planner_info(self.run_config))
        recorder = VideoRecorder()
        replayed = self.session.play(record.case, on_step=recorder)
        written = recorder.write(Path(video)) if video is not None else None
        return Replayed(record, replayed, written)

    def close(self) -> None:
        self.session.close()


def _planner_info(run: RunConfig):
    """The run's planner's labels, without building it (it may be a model or a server)."""
    factory = PLANNERS.factory(run.planner)
    info = getattr(factory, "info", None)
    return info if isinstance(info, PlannerInfo) else PlannerInfo(run.planner, "unknown", needs_image=False)


def replay_case(run_dir: Path, case_id: str, video: Path | None = None) -> Replayed:
    replayer = Replayer(run_dir)
    try:
        return replayer.replay(case_id, video)
    finally:
        replayer.close()


def replay_run(run_dir: Path, which: str = "failures") -> list[str]:
    """Replay a run's failed (``failures``) or all (``all``) cases into ``videos/<case id>.mp4``
    and index them in ``videos.jsonl``, which links them from the records and the report."""
    replayer = Replayer(run_dir)
    chosen = [r for r in replayer.records.values() if which == "all" or not r.succeeded]
    lines = list(replayer.notes)
    try:
        for r in sorted(chosen, key=lambda r: r.case):
            rel = Path("videos") / f"{r.case_id}.mp4"
            done = replayer.replay(r.case_id, Path(run_dir) / rel)
            append_line(Path(run_dir) / VIDEOS, _index_line(r.case_id, rel, done))
            lines.append(done.line())
    finally:
        replayer.close()
    return lines or [f"videos: no {'cases' if which == 'all' else 'failed cases'} to replay"]


def _index_line(case_id: str, rel: Path, done: Replayed) -> str:
    return json.dumps({"case_id": case_id, "video": str(rel), "same_outcome": done.same_outcome,
                       "same_trajectory": done.same_trajectory, "replayed_hash": done.replayed.trajectory_hash})
