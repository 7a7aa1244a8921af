"""The control arms that isolate one factor each: blank, shuffled, other_plan, subgoals_only."""

import json
import random
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bridgelang.core.case import CONTROL_MODES, MODES, PAPER_MODES, Case, donor_task
from bridgelang.planners.result import result_from_text
from bridgelang.runner.instruct import DonorFrame, Instructor
from bridgelang.text.clean import SEPARATOR
from bridgelang.text.fuse import PLAN_MODES, PLANLESS_MODES, check_modes, fuse, shuffled_clauses
from bridgelang.text.lenient import parse_lenient

ROOT = Path(__file__).resolve().parents[1]
TEXT = ("<objects> bowl:black:1 drawer:brown:1 </objects> <relations> </relations> "
        "<subgoals> 1:open top drawer 2:grasp bowl 3:place bowl in top drawer </subgoals>")
TASK = "open the top drawer and put the bowl inside"


def test_each_control_sends_what_it_names():
    plan = parse_lenient(TEXT).plan
    cleaned = "open top drawer; grasp bowl; place bowl in top drawer"
    assert fuse(TASK, "blank") == "" and fuse(TASK, "blank", plan, cleaned) == ""
    assert fuse(TASK, "subgoals_only", plan, cleaned) == cleaned + "."
    assert fuse(TASK, "other_plan", plan, cleaned) == fuse(TASK, "cleaned", plan, cleaned) == f"{TASK}? {cleaned}."
    shuffled = fuse(TASK, "shuffled", plan, cleaned, init_state=3)
    head, tail = shuffled.split("? ")
    clauses = tail.rstrip(".").split(SEPARATOR)
    assert head == TASK and clauses != cleaned.split(SEPARATOR) and sorted(clauses) == sorted(cleaned.split(SEPARATOR))
    assert shuffled == fuse(TASK, "shuffled", plan, cleaned, init_state=3)  # seeded by the case
    with pytest.raises(ValueError, match="only 'none' and 'blank' work without one"):
        fuse(TASK, "shuffled")


@given(st.lists(st.text("abc ", min_size=1, max_size=6).map(str.strip).filter(bool), min_size=1, max_size=6),
       st.integers(0, 2**32))
def test_shuffling_keeps_the_clauses_and_changes_their_order_where_it_can(clauses, seed):
    text = SEPARATOR.join(clauses)
    out = shuffled_clauses(text, random.Random(seed)).split(SEPARATOR)
    assert Counter(out) == Counter(clauses)
    assert out != clauses or len(set(clauses)) == 1


def test_the_mode_sets_and_which_modes_need_a_plan():
    assert MODES == PAPER_MODES + CONTROL_MODES and check_modes("all") == MODES and check_modes("paper") == PAPER_MODES
    assert check_modes("paper,blank") == PAPER_MODES + ("blank",)
    assert PLANLESS_MODES == ("none", "blank") and set(PLAN_MODES) == set(MODES) - {"none", "blank"}


@pytest.mark.parametrize("n", [2, 3, 10, 40])
def test_the_donor_is_another_task_and_every_task_is_one_tasks_donor(n):
    for suite in ("libero_spatial", "libero_object", "libero_goal", "libero_10"):
        donors = [donor_task(suite, t, n) for t in range(n)]
        assert sorted(donors) == list(range(n)) and all(d != t for t, d in enumerate(donors))
    with pytest.raises(ValueError, match="needs another task of the same suite"):
        donor_task("libero_mine", 0, 1)


class _Planner:
    """A stand-in planner: its plan names the task it was asked about."""

    info = type("Info", (), {"needs_image": True, "privileged": False, "name": "standin"})()

    def __init__(self):
        self.asked = []

    def plan(self, image, task, scene=None):
        self.asked.append((task, image))
        return result_from_text(TEXT.replace("bowl", task.split()[-1]), planner_id="standin", config_hash="h",
                                latency_s=0.0)


class _Env:
    scene = None

    def observation(self, instruction, *, privileged):
        return type("Obs", (), {"images": {"agentview": "own frame"}})()


def test_other_plan_plans_on_the_donors_frame_and_records_whose_plan_it_is():
    planner, case = _Planner(), Case("libero_goal", 3, 0, 7, "other_plan")
    donor = DonorFrame(task_id=9, task="put the wine bottle on the rack", image="donor frame", scene=None)
    told = Instructor(planner, "other_plan", lambda c: donor)(_Env(), case, TASK)
    assert planner.asked == [("put the wine bottle on the rack", "donor frame")]
    assert told.plan_task_id == 9 and "rack" in told.plan_cleaned and told.instruction == f"{TASK}? {told.plan_cleaned}."
    own = Instructor(planner, "cleaned")(_Env(), Case("libero_goal", 3, 0, 7, "cleaned"), TASK)
    assert own.plan_task_id == 3 and planner.asked[-1] == (TASK, "own frame")
    blank = Instructor(planner, "blank")(_Env(), Case("libero_goal", 3, 0, 7, "blank"), TASK)
    assert blank.instruction == "" and blank.plan_status is None and len(planner.asked) == 2  # nothing planned


@pytest.mark.sim
def test_the_controls_on_one_bench_episode(tmp_path):
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-k", "libero_goal-t03-i00", "--suites", "libero_goal",
           "--modes", "cleaned,blank,shuffled,other_plan,subgoals_only", "--reports-dir", str(tmp_path), "--run-id",
           "arms", "-p", "no:cacheprovider", "--plan-cache", str(tmp_path / "plans.sqlite")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    rows = {r["mode"]: r for r in map(json.loads, (tmp_path / "arms" / "episodes.jsonl").read_text().splitlines())}
    task, cleaned = rows["cleaned"]["task"], rows["cleaned"]["plan_cleaned"]
    assert cleaned == "open top_drawer; place bowl in top_drawer"
    assert rows["blank"]["instruction"] == "" and rows["blank"]["status"] == "refused"  # the reference policy: no verb
    assert rows["shuffled"]["instruction"] == f"{task}? place bowl in top_drawer; open top_drawer."
    assert rows["subgoals_only"]["instruction"] == f"{cleaned}."
    donor = rows["other_plan"]
    assert donor["plan_task_id"] == donor_task("libero_goal", 3, 10) == 9 and rows["cleaned"]["plan_task_id"] == 3
    assert donor["plan_cleaned"] == "place wine_bottle on rack" and donor["instruction"] == f"{task}? place wine_bottle on rack."


def test_the_probe_suites_name_their_shortcut_and_play_another_tasks_goal_on_the_same_scene():
    from bridgelang.envs.suites import goal_conjuncts, init_states, tasks

    other, goal = tasks("libero_goal_other_task"), tasks("libero_goal")
    for t in other:
        told = goal[donor_task("libero_goal", t.task_id, 10)]
        assert (t.language, t.bddl_path) == (told.language, told.bddl_path)  # another task's instruction and goal
        assert t.shortcut_key == f"libero_goal-t{t.task_id:02d}" and t.shortcut_bddl == goal[t.task_id].bddl_path
        assert (init_states("libero_goal_other_task", t.task_id) == init_states("libero_goal", t.task_id)).all()
    for suite in ("libero_spatial_task", "libero_object_task", "libero_goal_task", "libero_10_task"):
        base = tasks(suite.removesuffix("_task"))
        for t in tasks(suite):
            assert t.shortcut_bddl == base[t.task_id].bddl_path and goal_conjuncts(t.bddl_path) != goal_conjuncts(t.shortcut_bddl)
    assert all(not t.shortcut_key for t in goal)


@pytest.mark.sim
def test_the_shortcut_goal_is_checked_at_every_step():
    """The scene's own goal as the shortcut of its own episode: it first holds when the episode succeeds."""
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    from bridgelang.runner.rollout import run_episode

    task = get_task("libero_goal", 8)
    with LiberoEnv(task, cameras=False) as env:
        _, own = run_episode(env, ScriptedPolicy(), Case("libero_goal", 8, 0, 7, "none"), task.language, 300,
                             get_protocol("openvla"), shortcut=task.bddl_path)
        other = get_task("libero_goal", 2).bddl_path  # the wine bottle on the cabinet: not done by this episode
        _, elsewhere = run_episode(env, ScriptedPolicy(), Case("libero_goal", 8, 0, 7, "none"), task.language, 300,
                                   get_protocol("openvla"), shortcut=other)
    assert own.success and own.shortcut_step == own.first_success_step
    assert elsewhere.success and elsewhere.shortcut_step is None and elsewhere.trajectory_hash == own.trajectory_hash
