"""Sequenced delivery in real LIBERO episodes (marker ``sim``): the reference policy told one
subgoal at a time, the oracle's predicates on a real final scene, a real stall that replans."""

from __future__ import annotations

import pytest

from bridgelang.core.case import Case
from bridgelang.envs.suites import get_task
from bridgelang.grounding.predicates import clause_predicates, holds
from bridgelang.runner.config import RunConfig
from bridgelang.runner.session import BenchSession

pytestmark = pytest.mark.sim
CASE = "libero_10-t03-i00-s7"  # place the bowl in the open bottom drawer, then close it: a place and a push


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    s = BenchSession(RunConfig(), "seq", tmp_path_factory.mktemp("reports"), None)
    yield s
    s.close()


def test_the_reference_policy_executes_each_subgoal_when_told_them_one_at_a_time(session):
    appended = session.play(Case.parse(f"{CASE}-cleaned"))
    # the oracle reads a real scene as the evaluator does: after the appended plan succeeded, every
    # subgoal it was made of holds in the final scene
    scene = session.envs.get(get_task("libero_10", 3)).scene  # the same env, as the episode left it
    clauses = appended.plan_cleaned.split("; ")
    assert appended.succeeded and all(holds(scene, p) for p in clause_predicates(scene, clauses))

    rec = session.play(Case.parse(f"{CASE}-cleaned-sequenced_oracle"))
    log = rec.sequenced
    assert rec.succeeded, rec.error
    # every subgoal but the last counted done by the oracle (the episode ends the step the last one
    # holds, before hold_steps have passed)
    assert [d["text"] for d in log.done] == clauses[:-1] and all(d["by"] == "oracle" for d in log.done)
    steps = [i["step"] for i in log.instructions]
    assert steps[0] == 0 and steps == sorted(steps) and len(steps) == len(clauses)
    assert [i["via"] for i in log.instructions[1:]] == ["set_instruction"] * (len(clauses) - 1)
    assert rec.instruction == f"{clauses[0]}." and log.planner_calls == 1
    # each subgoal ran the skill the appended plan ran, switched at its end: the same episode
    assert rec.trajectory_hash == appended.trajectory_hash and rec.steps == appended.steps


def test_a_stall_in_a_real_episode_triggers_a_second_plan(tmp_path):
    config = RunConfig(policy="idle", sequencing={"on_stall": "replan", "max_plans": "2", "stall_window": "20"})
    s = BenchSession(config, "stall", tmp_path, None)
    try:
        rec = s.play(Case.parse("libero_goal-t08-i00-s7-cleaned-sequenced_stall"))
    finally:
        s.close()
    plans = rec.sequenced.plans
    assert rec.status == "ok" and len(plans) == 2
    assert plans[1]["step"] == 20 and plans[1]["trigger"].startswith("stall") and plans[1]["cleaned"]
    assert plans[0]["cleaned"] and plans[0]["step"] == 0
    assert rec.sequenced.instructions[1]["step"] == 20 and rec.sequenced.instructions[1]["reason"] == "replan"
