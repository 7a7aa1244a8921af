"""The simulator paths (``envs/fast_step.py``) against robosuite's own step.

Without a simulator: the compiled controller gives robosuite's torques bit for bit on random
states, and the observable timers sample at the substeps robosuite's do. With one (marker
``sim``), on a sample of tasks, the scripted policy's closed-loop actions are replayed open
loop on every path: ``exact`` must give the identical states at every step and the same
outcome; ``fast`` must stay within the stated drift bounds and keep the outcome. The sweep over
every task of the four suites is ``benchmarks/sim_speed.py`` (README, "Simulator paths").
"""

from __future__ import annotations

import numpy as np
import pytest

from bridgelang.registry import UnknownNameError
from bridgelang.runner.config import RunConfig

# The fast path's drift from stock, replaying the same actions (max |qpos| difference, m or rad).
# The four-suite sweep (80 cases, 15,982 steps; README, "Simulator paths") measured at most
# 7.8e-5 by the end of the settle, where objects land from their init poses, and 0.142 over a
# whole episode; the stock path moved by the 1e-9 noise floor drifts as far (0.145). A bug in
# the step shows at once: a controller reading stale kinematics differed by 1e-2 after one step.
SETTLE_QPOS_BOUND = 1e-3
EPISODE_QPOS_BOUND = 0.3
SAMPLE = [("libero_goal", 3), ("libero_spatial", 0), ("libero_10", 9)]


# --- without a simulator -----------------------------------------------------------------------

def _stock_chain(mass, j_pos, j_ori, j_full, ee_pos, ee_ori, vel, goal_pos, goal_ori, kp, kd, bias, init_joint, q, qd):
    """robosuite 1.4's OSC.run_controller, written out with its own functions, in its order."""
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    ori_error = orientation_error(np.array(goal_ori), ee_ori)
    desired_force = np.multiply(np.array(goal_pos - ee_pos), np.array(kp[0:3])) + np.multiply(-vel[:3], kd[0:3])
    desired_torque = np.multiply(np.array(ori_error), np.array(kp[3:6])) + np.multiply(-vel[3:], kd[3:6])
    _, lambda_pos, lambda_ori, nullspace = opspace_matrices(mass, j_full, j_pos, j_ori)
    wrench = np.concatenate([np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)])
    torques = np.dot(j_full.T, wrench) + bias
    torques += nullspace_torques(mass, nullspace, init_joint, q, qd)
    return torques


def test_the_compiled_controller_gives_robosuites_torques_bit_for_bit():
    from bridgelang.envs import osc_kernel

    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.normal(size=(7, 7))
        mass = np.asfortranarray(a @ a.T + 7 * np.eye(7))  # robosuite's column indexing leaves it Fortran-ordered
        j_pos, j_ori = (np.asfortranarray(rng.normal(size=(3, 7))) for _ in range(2))
        j_full = np.asfortranarray(np.vstack([j_pos, j_ori]))
        ee_pos, goal_pos, vel = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
        ee_ori = np.linalg.qr(rng.normal(size=(3, 3)))[0].copy()
        goal_ori = np.linalg.qr(rng.normal(size=(3, 3)))[0].copy()
        kp, kd = np.full(6, 150.0), np.full(6, 2 * np.sqrt(150.0))
        q, qd, init_joint = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
        bias_full = rng.normal(size=9)
        qvel_index = np.arange(7, dtype=np.int64)
        expected = _stock_chain(mass, j_pos, j_ori, j_full, ee_pos, ee_ori, vel, goal_pos, goal_ori, kp, kd,
                                bias_full[:7], init_joint, q, qd)
        ctrl, grip = np.zeros(9), np.zeros(2)
        got = osc_kernel.torques(ee_pos, ee_ori, vel, q, qd, j_pos, j_ori, j_full, mass, bias_full, qvel_index,
                                 goal_pos, goal_ori, kp, kd, init_joint, np.full(7, -np.inf), np.full(7, np.inf),
                                 ctrl, np.arange(7, dtype=np.int64), grip, np.array([-0.2, 0.2]),
                                 np.zeros(2), np.full(2, 0.04), np.array([7, 8], dtype=np.int64))
        assert np.array_equal(got, expected), np.abs(got - expected).max()
        assert np.array_equal(ctrl[:7], expected)
        assert np.array_equal(ctrl[7:], 0.04 * np.array([-0.2, 0.2]))


def test_the_compiled_loop_gives_way_to_the_python_loop_past_half_the_arena():
    """A MuJoCo error ends the process in the compiled loop and raises in the bindings: the
    stepper runs the Python loop once the arena's peak use passes half of it."""
    from types import SimpleNamespace

    from bridgelang.envs.fast_step import FastStepper

    stepper = object.__new__(FastStepper)  # the rule alone: no env to bind
    stepper.compiled, stepper._kernel_linked = True, True
    stepper.m = SimpleNamespace(narena=1000)
    for arena, stack, allowed in ((10, 5, True), (300, 199, True), (300, 200, False), (600, 0, False)):
        stepper.d = SimpleNamespace(maxuse_arena=arena, maxuse_stack=stack)
        assert stepper.compiled_loop_allowed() is allowed, (arena, stack)
    stepper.d = SimpleNamespace(maxuse_arena=0, maxuse_stack=0)
    stepper._kernel_linked = False  # no MuJoCo library found to link: the Python loop
    assert not stepper.compiled_loop_allowed()
    stepper._kernel_linked, stepper.compiled = True, False  # asked for the Python loop
    assert not stepper.compiled_loop_allowed()


def test_the_observable_timers_sample_where_robosuites_do():
    from robosuite.utils.observables import Observable, sensor

    from bridgelang.envs.fast_step import advance_timers

    calls: list = []  # (observable, substep) of every sensor read robosuite makes
    substep = [None]

    def make(name, rate):
        @sensor(modality="test")
        def value(obs_cache):
            if substep[0] is not None:
                calls.append((name, substep[0]))
            return np.zeros(1)

        return Observable(name=name, sensor=value, sampling_rate=rate)

    dt, n = 0.002, 25
    for rates in ([20, 20], [20, 40], [50, 20], [20, 7]):
        stock = {f"o{i}": make(f"o{i}", r) for i, r in enumerate(rates)}
        ours = {f"o{i}": make(f"o{i}", r) for i, r in enumerate(rates)}
        for _step in range(40):
            calls.clear()
            for i in range(n):  # robosuite: every observable's update at every substep
                substep[0] = i
                for ob in stock.values():
                    ob.update(dt, {})
            substep[0] = None
            last_read = {name: i for name, i in calls}
            planned = {name: i for i, names in advance_timers(ours, n, dt, tuple(ours)) for name in names}
            assert planned == last_read, rates
            for name in stock:
                assert ours[name]._time_since_last_sample == stock[name]._time_since_last_sample
                assert ours[name]._sampled == stock[name]._sampled


def test_the_simulator_path_is_part_of_the_config_and_stock_keeps_the_old_hashes():
    stock, fast, exact = RunConfig(sim="stock"), RunConfig(sim="fast"), RunConfig(sim="exact")
    assert len({stock.hash, fast.hash, exact.hash}) == 3
    assert RunConfig().sim == "fast"
    assert "sim: 'stock' -> 'fast'" in fast.differences(stock.as_record())
    record = stock.as_record()
    del record["sim"]  # what every run.json before the paths existed holds
    assert RunConfig.from_record(record).sim == "stock" and RunConfig.from_record(record).hash == stock.hash
    with pytest.raises(UnknownNameError, match="fastest"):
        RunConfig(sim="fastest")


def test_the_reset_path_is_recorded_and_the_paths_that_play_libero_s_trajectories_share_a_hash():
    from bridgelang.envs.kept_reset import DEFAULT_RESET, SAME_TRAJECTORIES, check_reset

    full, kept = RunConfig(reset="full"), RunConfig(reset="kept")
    assert DEFAULT_RESET == "kept" and RunConfig().reset == "kept" and set(SAME_TRAJECTORIES) == {"full", "kept"}
    # the committed baselines were recorded with the full reset: they gate kept runs as they are
    assert full.hash == kept.hash and "reset" not in kept.identity()
    assert kept.as_record()["reset"] == "kept" and "reset: 'full' -> 'kept'" in kept.differences(full.as_record())
    record = full.as_record()
    del record["reset"]  # what every run.json before the reset paths existed holds
    assert RunConfig.from_record(record).reset == "full"
    with pytest.raises(ValueError, match="unknown reset path 'fresh'; expected one of full, kept"):
        check_reset("fresh")


# --- with the simulator --------------------------------------------------------------------

def _closed_loop_actions(suite: str, task_id: int, min_steps: int = 150):
    from bridgelang.core.case import Case
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    from bridgelang.runner.rollout import reset_and_settle

    task, protocol, case = get_task(suite, task_id), get_protocol("openvla"), Case(suite, task_id, 0, 7, "none")
    policy, actions = ScriptedPolicy(), []
    with LiberoEnv(task, cameras=False, sim="stock") as env:
        reset_and_settle(env, 0, case.scene_seed, protocol)
        policy.reset(task.language, case.scene_seed)
        for t in range(protocol.max_steps_for(suite)):
            actions.append(np.asarray(policy.act(env.observation(task.language, privileged=True)), dtype=np.float64))
            env.step(actions[-1])
            if t + 1 >= min_steps and env.success():
                break
    return task, case, actions


def _replay(task, case, actions, sim: str, compiled: bool = True) -> dict:
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import SETTLE_ACTION, get_protocol

    qpos, qvel, eef = [], [], []
    with LiberoEnv(task, cameras=False, sim=sim) as env:
        env.reset(case.init_state, case.scene_seed)
        stepper = env._stepper  # None on stock: robosuite's own step
        if stepper is not None:
            stepper.compiled = compiled
        for action in [np.array(SETTLE_ACTION)] * get_protocol("openvla").settle_steps + list(actions):
            assert stepper is None or stepper.compiled_loop_allowed() == compiled
            env.step(action)
            d = env._env.env.sim.data
            qpos.append(d.qpos.copy())
            qvel.append(d.qvel.copy())
            eef.append(env.observation("", privileged=False).eef_pos)
        return {"qpos": np.array(qpos), "qvel": np.array(qvel), "eef": np.array(eef), "success": env.success()}


@pytest.fixture(scope="module", params=SAMPLE, ids=[f"{s}-t{t:02d}" for s, t in SAMPLE])
def replays(request):
    task, case, actions = _closed_loop_actions(*request.param)
    out = {sim: _replay(task, case, actions, sim) for sim in ("stock", "exact", "fast")}
    return out | {f"{sim}-python": _replay(task, case, actions, sim, compiled=False) for sim in ("exact", "fast")}


@pytest.mark.sim
def test_the_exact_path_is_bit_identical_to_stock(replays):
    stock, exact = replays["stock"], replays["exact"]
    assert len(stock["qpos"]) >= 160
    for key in ("qpos", "qvel", "eef"):
        differs = np.any(stock[key] != exact[key], axis=1)
        assert not differs.any(), f"{key} first differs at step {np.argmax(differs)}"
    assert stock["success"] == exact["success"]


@pytest.mark.sim
@pytest.mark.parametrize("sim", ["fast", "exact"])
def test_the_compiled_substep_loop_gives_the_python_loop_s_bits(replays, sim):
    compiled, python = replays[sim], replays[f"{sim}-python"]
    for key in ("qpos", "qvel", "eef"):
        differs = np.any(compiled[key] != python[key], axis=1)
        assert not differs.any(), f"{sim} {key} first differs at step {np.argmax(differs)}"


@pytest.mark.sim
def test_the_fast_path_drifts_from_stock_within_the_stated_bounds(replays):
    stock, fast = replays["stock"], replays["fast"]
    drift = np.abs(stock["qpos"] - fast["qpos"]).max(axis=1)
    assert drift[:10].max() <= SETTLE_QPOS_BOUND, f"settle drift {drift[:10].max():.3g} > {SETTLE_QPOS_BOUND}"
    assert drift.max() > 0, "fast gave stock's exact states: is it stepping through robosuite?"
    assert drift.max() <= EPISODE_QPOS_BOUND, f"drift {drift.max():.3g} at step {np.argmax(drift)}"
    assert fast["success"] == stock["success"]


@pytest.mark.sim
@pytest.mark.parametrize("suite, task_id", [("libero_spatial", 0), ("libero_object", 0)])
def test_the_vectorised_contact_check_answers_as_robosuite_s(suite, task_id):
    """``envs.contacts`` against robosuite's own ``check_contact`` on the states of a scripted
    episode: every pair of the scene's models (objects, fixtures, the gripper), a model against
    any geom, a geom name and a list of names."""
    from bridgelang.core.case import Case
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    from bridgelang.runner.rollout import reset_and_settle

    task, protocol, case = get_task(suite, task_id), get_protocol("openvla"), Case(suite, task_id, 0, 7, "none")
    policy, answers = ScriptedPolicy(), []
    with LiberoEnv(task, cameras=False, sim="fast") as env:
        reset_and_settle(env, 0, case.scene_seed, protocol)
        policy.reset(task.language, case.scene_seed)
        inner = env._env.env
        assert inner.__dict__.get("check_contact") is not None  # the fast stepper bound its own
        robosuite_s = type(inner).check_contact
        models = [*inner.objects_dict.values(), *inner.fixtures_dict.values(), inner.robots[0].gripper]
        for t in range(protocol.max_steps_for(suite)):
            env.step(policy.act(env.observation(task.language, privileged=True)))
            if t % 4:
                continue
            geoms = models[0].contact_geoms
            queries = [(a, b) for a in models for b in models if a is not b] + [(a, None) for a in models]
            queries += [(geoms[0], models[1]), (geoms, None), (list(geoms) + ["no_such_geom"], models[-1])]
            for a, b in queries:
                ours, theirs = inner.check_contact(a, b), robosuite_s(inner, a, b)
                assert ours is theirs, (t, a, b)
                answers.append(theirs)
            if env.success():
                break
    assert env.success()
    assert any(answers) and not all(answers)  # the episode asked questions with both answers
