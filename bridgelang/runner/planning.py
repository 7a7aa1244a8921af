"""Pre-generating a suite's plans (``bridgelang plan``): first frames rendered, then planned together.

Every (task, init state) of a suite is reset and settled as its bench case would be, and the
planner gets the first frame (or, an oracle, the scene) a case gets; a planner with
``plan_many`` (openai) keeps its ``concurrency`` requests in flight. Plans land in the plan
cache, so a rerun only fills gaps and the bench reuses them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bridgelang.core.case import scene_seed
from bridgelang.core.store import RECORDS, read_records
from bridgelang.envs.libero_env import LiberoEnv
from bridgelang.envs.protocol import Protocol
from bridgelang.envs.suites import tasks
from bridgelang.planners.frames import FrameCache, frame_key
from bridgelang.runner.instruct import first_frame
from bridgelang.runner.rollout import reset_and_settle
from bridgelang.text.clean import clean_plan
from bridgelang.text.plan import parses_strictly


@dataclass(frozen=True)
class PlanItem:
    """What a planner is given for one case: the first frame (image planners), the task, the
    scene (oracle planners)."""

    image: object
    task: str
    scene: object
    task_id: int
    init_state: int


def first_frames(suite: str, init_states: range, seed: int, protocol: Protocol, sim: str, info,
                 frames: FrameCache | None = None, progress=None) -> list[PlanItem]:
    """Each case's planner input, in task then init-state order. With ``frames`` (image planners
    only), a frame rendered by an earlier run is read back instead of rendered."""
    keep = frames if frames is not None and info.needs_image and not info.privileged else None
    items = []
    for task in tasks(suite):
        keys = [frame_key(suite, task.task_id, init, seed, protocol.name, sim, protocol.camera_size) for init in init_states]
        kept = [keep.get(k) for k in keys] if keep else [None]
        if all(x is not None for x in kept):  # rendered by an earlier run: the same pixels
            items += [PlanItem(image, task.language, None, task.task_id, init) for image, init in zip(kept, init_states)]
            _advance(progress, len(kept))
            continue
        with LiberoEnv(task, cameras=info.needs_image, camera_size=protocol.camera_size, sim=sim) as env:
            for init, key in zip(init_states, keys):
                reset_and_settle(env, init, scene_seed(suite, task.task_id, init, seed), protocol)
                image, scene = first_frame(env, info, task.language)
                if keep:
                    keep.put(key, image)
                items.append(PlanItem(image, task.language, scene, task.task_id, init))
                _advance(progress, 1)
    return items


def _advance(progress, n: int) -> None:
    if progress is not None:
        progress.update(n)


def plan_agreement(results, items: list[PlanItem], suite: str, seed: int, run_dir: Path) -> tuple[int, int]:
    """How many plans, strict-parseable, clean to the subgoals a reference run's ``cleaned``
    episodes of the same (task, init state, seed) were given; over the cases the run holds."""
    reference = {(r.task_id, r.init_state): r.plan_cleaned for r in read_records(Path(run_dir) / RECORDS)
                 if r.suite == suite and r.mode == "cleaned" and r.seed == seed and r.plan_cleaned is not None}
    if not reference:
        raise ValueError(f"--agree-with {run_dir}: no cleaned episodes of {suite} with seed {seed} and a plan")
    pairs = [(r, reference[(i.task_id, i.init_state)]) for r, i in zip(results, items)
             if (i.task_id, i.init_state) in reference]
    same = sum(parses_strictly(r.raw) and r.plan is not None and clean_plan(r.plan) == ref for r, ref in pairs)
    return same, len(pairs)
