"""plan_executable: the share of a plan's cleaned clauses the shared grammar grounds in the first
frame, its reasons, the record, and the report's table (recorded scenes, no simulator)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bridgelang.analysis.executability import executability_rows
from bridgelang.analysis.report import executability_table
from bridgelang.envs.snapshot import load_snapshot
from bridgelang.grounding.executable import plan_executability
from bridgelang.planners.scene import ScenePlanner
from bridgelang.runner.instruct import Instructor, executability
from bridgelang.text.clean import clean_plan
from tests.factories import record

SCENES = Path(__file__).resolve().parents[1] / "fixtures" / "scenes"
GOAL = SCENES / "libero_goal-t00.json"


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.json")), ids=lambda p: p.stem)
def test_the_scene_planners_plans_ground_in_their_scenes(path):
    scene, task = load_snapshot(path), json.loads(path.read_text())["language"]
    plan = ScenePlanner().plan(None, task, scene).plan
    got = plan_executability(clean_plan(plan), scene)
    assert got.fraction == 1.0 and got.reasons == ()


def test_each_clause_that_does_not_ground_says_why():
    scene = load_snapshot(GOAL)
    got = plan_executability("grasp black_bowl; place black_bowl on shelf; open drawer; juggle plate; "
                             "open top drawer; place it in basket; 抓取 黑碗", scene)
    assert got.fraction == pytest.approx(2 / 7)
    reasons = dict(r.split(" ", 1) for r in got.reasons)
    assert set(reasons) == {"2", "3", "4", "6", "7"}
    assert "'shelf' names nothing in the scene" in reasons["2"]
    assert "which drawer?" in reasons["3"]
    assert "no known action" in reasons["4"] and "no known action" in reasons["7"]
    assert "'basket' names nothing" in reasons["6"]


def test_it_refers_to_the_clause_before():
    scene = load_snapshot(GOAL)
    assert plan_executability("grasp black_bowl; place it on plate", scene).fraction == 1.0
    alone = plan_executability("place it on plate", scene)
    assert alone.fraction == 0.0 and "'it' refers to no earlier object" in alone.reasons[0]
    assert plan_executability("", scene).fraction is None


class _SceneEnv:
    """A stand-in env holding a recorded scene: what the instructor grounds against."""

    def __init__(self, scene):
        self.scene = scene


def test_the_instructor_records_it_for_a_planned_episode():
    scene = load_snapshot(GOAL)
    task = json.loads(GOAL.read_text())["language"]
    rec = record(task=task, mode="cleaned", planner="scene")
    told = Instructor(ScenePlanner(), "cleaned")(_SceneEnv(scene), rec.case, task)
    assert told.plan_executable == 1.0 and told.plan_unexecutable == [] and told.instruction.startswith(task + "?")
    fraction, reasons = executability("grasp black_bowl", _SceneEnv(None))
    assert fraction is None and "no privileged scene" in reasons[0]
    fraction, reasons = executability("grasp black_bowl", _SceneEnv(object()))  # a scene it cannot read
    assert fraction is None and reasons[0].startswith("not computed: AttributeError")


def test_the_report_sets_fixes_and_breaks_against_it():
    records = [record(task_id=t, mode="none", success=t < 2) for t in range(4)]
    records += [record(task_id=0, mode="cleaned", success=True, plan_executable=1.0),
                record(task_id=1, mode="cleaned", success=False, plan_executable=0.5,
                       plan_unexecutable=["2 'place bowl on shelf': 'shelf' names nothing in the scene"]),
                record(task_id=2, mode="cleaned", success=True, plan_executable=1.0),
                record(task_id=3, mode="cleaned", success=False, plan_executable=None)]
    rows = {r.bin: r for r in executability_rows(records)}
    full, part = rows["all clauses ground"], rows["some clause does not ground"]
    assert (full.paired.n, full.paired.fixes, full.paired.breaks) == (2, 1, 0)
    assert (part.paired.n, part.paired.fixes, part.paired.breaks) == (1, 0, 1)
    assert full.mean == pytest.approx(2.5 / 3)
    table = executability_table(records).markdown()
    assert "X. Plan executability" in table and "'shelf' names nothing in the scene" in table
