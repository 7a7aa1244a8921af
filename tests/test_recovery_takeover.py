"""When control passes from the learner to the expert in a recovery episode, and the expert
carrying on with an object another controller grasped (the simulator test is marked ``sim``)."""

from __future__ import annotations

import numpy as np
import pytest

from bridgelang.demos.recovery import SwitchRule
from bridgelang.policies.scripted.skills import MIN_HELD_GAP

CLOSED, OPEN = np.array([0, 0, 0, 0, 0, 0, 1.0]), np.array([0, 0, 0, 0, 0, 0, -1.0])


class HandScene:
    """A stand-in scene with only what the switch rule reads: the finger gap and what they touch."""

    objects = ("book_1",)

    def __init__(self, gap: float, touching: bool):
        self.gap, self.touching = gap, touching

    def gripper_gap(self) -> float:
        return self.gap

    def gripper_touches(self, name: str) -> bool:
        return self.touching


def test_the_random_switch_waits_for_an_empty_hand_unless_told_to_take_over_holding():
    holding = HandScene(gap=MIN_HELD_GAP + 0.01, touching=True)
    waits = SwitchRule(random_step=5)
    assert [waits.update(holding, step, CLOSED) for step in (4, 5, 30)] == [None, None, None]
    takes = SwitchRule(random_step=5, while_holding=True)
    assert [takes.update(holding, step, CLOSED) for step in (4, 5)] == [None, "holding"]
    empty = HandScene(gap=0.05, touching=False)
    assert SwitchRule(random_step=5, while_holding=True).update(empty, 5, OPEN) == "random"


def test_a_grasp_closed_on_nothing_is_a_missed_grasp_before_the_random_step():
    shut = HandScene(gap=MIN_HELD_GAP / 2, touching=False)
    rule = SwitchRule(random_step=1000, while_holding=True)
    reasons = [rule.update(shut, step, CLOSED) for step in range(1, rule.missed_after + 1)]
    assert reasons[:-1] == [None] * (rule.missed_after - 1) and reasons[-1] == "missed_grasp"


@pytest.mark.sim
def test_the_expert_taking_over_a_held_object_carries_it_on_instead_of_letting_go():
    """The expert grasps the alphabet soup and is stopped once it holds it lifted; a new expert
    told it takes over holding keeps the fingers closed and puts the can in the basket. Without
    being told, the new expert opens the hand at once to grasp the can again."""
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    from bridgelang.runner.rollout import play_steps

    task = get_task("libero_object", 0)
    can = "alphabet_soup_1"
    first_actions = {}
    with LiberoEnv(task, cameras=False) as env:
        for told in (True, False):
            env.reset(0, 0)
            start_z = env.scene.pos(can)[2]

            def lifted(env, step, action):
                s = env.scene
                return s.gripper_gap() > MIN_HELD_GAP and s.gripper_touches(can) and s.pos(can)[2] > start_z + 0.05

            grasper = ScriptedPolicy()
            grasper.reset(task.language, 0, suite="libero_object")
            grasped = play_steps(env, grasper, task.language, 300, privileged=True, after_step=lifted)
            assert grasped.stopped and not grasped.success
            taker = ScriptedPolicy(resume=True)
            taker.reset(task.language, 0, suite="libero_object")
            if told:
                taker.take_over_holding()
            rest = play_steps(env, taker, task.language, 280 - grasped.steps, privileged=True)
            first_actions[told] = np.array(rest.actions[:10])
            if told:
                assert rest.success, f"not in the basket after {rest.steps} more steps"
    assert np.all(first_actions[True][:, 6] > 0), "the told expert opened the hand"
    assert np.any(first_actions[False][:, 6] < 0), "the untold expert should let go to grasp again"
