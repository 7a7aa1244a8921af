"""Real LIBERO episodes in MuJoCo (marker ``sim``): a few run in CI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.factories import play

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def goal_env():
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task

    env = LiberoEnv(get_task("libero_goal", 7), cameras=False)
    yield env
    env.close()


def test_catalog_has_the_four_suites_with_50_init_states():
    from bridgelang.envs.suites import MAIN_SUITES, init_states, tasks

    for suite in MAIN_SUITES:
        assert len(tasks(suite)) == 10
        assert init_states(suite, 0).shape[0] == 50
    assert tasks("libero_spatial")[0].language.startswith("pick up the black bowl between the plate and the ramekin")


def _reachable(root, depth=3):
    """Every object reachable from ``root`` through instance attributes, dict values and
    sequences, ``depth`` levels down (what code holding ``root`` can get at without imports)."""
    seen, frontier = {id(root): root}, [root]
    for _ in range(depth):
        nxt = []
        for obj in frontier:
            children = list(vars(obj).values()) if hasattr(obj, "__dict__") else []
            if isinstance(obj, dict):
                children += list(obj.values())
            elif isinstance(obj, (list, tuple)):
                children += list(obj)
            for child in children:
                if id(child) not in seen and not isinstance(child, (str, bytes, int, float, np.ndarray)):
                    seen[id(child)] = child
                    nxt.append(child)
        frontier = nxt
    return list(seen.values())


def test_scene_view_reads_state_but_cannot_reach_the_goal(goal_env):
    goal_env.reset(0, 1)
    scene = goal_env.scene
    assert "flat_stove_1" in scene.fixtures and scene.category("akita_black_bowl_1") == "akita_black_bowl"
    assert scene.box("plate_1").size[0] > 0.1 and 0.0 < scene.gripper_gap() < 0.1
    # the real path to the goal is the env's parsed BDDL: nothing the scene holds leads to it
    problem = goal_env._env.env.parsed_problem
    assert problem["goal_state"]  # it is there, in the env
    reachable = _reachable(scene)
    assert not any(obj is problem or obj is goal_env._env.env or obj is problem["goal_state"] for obj in reachable)
    assert not any(isinstance(obj, dict) and "goal_state" in obj for obj in reachable)


def test_scripted_policy_turns_on_the_stove_in_a_real_episode(goal_env):
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    rec = play(goal_env, ScriptedPolicy(), task_id=7, instruction="turn on the stove", max_steps=300)
    assert rec.status == "ok", rec.error
    assert rec.success and 0 < rec.first_success_step <= 300
    assert rec.sim_s > 0 and rec.policy_s > 0


@pytest.mark.parametrize("task_id, instruction", [
    (9, "put the yellow and white mug in the microwave and close it"),  # by the handle, under a roof; the door
    (3, "put the black bowl in the bottom drawer of the cabinet and close it"),  # the tilted-hand push
])
def test_scripted_policy_does_the_libero_10_enclosure_tasks(task_id, instruction):
    """The skills that took libero_10 t03 and t09 from 0/5 to 10/10 (init states 0-9), on init 0."""
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    policy = ScriptedPolicy()
    with LiberoEnv(get_task("libero_10", task_id), cameras=False) as env:
        rec = play(env, policy, suite="libero_10", task_id=task_id, instruction=instruction, max_steps=520)
    assert rec.status == "ok", rec.error
    assert policy.unsupported == []
    assert rec.success, f"libero_10 t{task_id:02d} i00 failed after {rec.steps} steps"
    # partial credit on a real two-conjunct goal: one conjunct held before the other, so the episode
    # was at progress 0.5 in between; both hold at the success step
    first = rec.goal_first_steps
    assert len(first) == 2 and all(isinstance(s, int) for s in first), first
    assert min(first) < max(first) <= rec.first_success_step and rec.progress == rec.progress_max == 1.0


def test_a_reused_env_replays_the_same_actions_exactly(goal_env):
    """Env reuse across a task's episodes must not leak state: same actions, same trajectory."""
    import numpy as np

    def trajectory():
        goal_env.reset(3, 11)
        out = []
        for k in range(25):
            goal_env.step([0.4, -0.2, 0.1, 0, 0, 0.2, 1] if k >= 10 else [0, 0, 0, 0, 0, 0, -1])
            out.append(goal_env.scene.eef_pos())
        return np.array(out)

    first, second = trajectory(), trajectory()
    assert np.array_equal(first, second)
    assert np.abs(first[-1] - first[9]).max() > 0.05  # it really moved


def test_bench_selects_exactly_one_episode_by_id(tmp_path):
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-k", "libero_spatial-t00-i00-s7-none",
           "--reports-dir", str(tmp_path), "--run-id", "one", "-p", "no:cacheprovider",
           "--plan-cache", str(tmp_path / "plans.sqlite")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    rows = [json.loads(line) for line in (tmp_path / "one" / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["suite"] == "libero_spatial" and rows[0]["task_id"] == 0
    assert rows[0]["instruction"] == rows[0]["task"] and rows[0]["policy_kind"] == "reference"
    assert rows[0]["versions"]["mujoco"] == "3.3.2"
    assert "bridgelang results" in out.stdout and ("1/1" in out.stdout or "0/1" in out.stdout)
    meta = json.loads((tmp_path / "one" / "run.json").read_text())
    assert meta["config"]["policy"] == "scripted" and "commit" in meta


def test_unknown_option_values_fail_at_collection():
    cmd = [sys.executable, "-m", "pytest", "bench", "--collect-only", "-q", "--suites", "libero_1O"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "unknown suite 'libero_1O'; did you mean 'libero_10'?" in out.stderr


def test_all_six_modes_on_one_episode_share_one_plan(tmp_path):
    """--modes paper on one (task, init state): six records, one planner call, the rest cached."""
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-k", "libero_goal-t08-i00", "--suites", "libero_goal",
           "--modes", "paper", "--reports-dir", str(tmp_path), "--run-id", "six", "-p", "no:cacheprovider",
           "--plan-cache", str(tmp_path / "plans.sqlite")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    rows = {r["mode"]: r for r in map(json.loads, (tmp_path / "six" / "episodes.jsonl").read_text().splitlines())}
    assert sorted(rows) == sorted(["none", "cleaned", "raw", "full", "random", "common_action"])
    task = rows["none"]["task"]
    assert rows["none"]["instruction"] == task and rows["none"]["plan_status"] is None
    assert rows["cleaned"]["instruction"] == f"{task}? {rows['cleaned']['plan_cleaned']}."
    assert rows["cleaned"]["plan_cleaned"] == "place bowl on plate" and rows["cleaned"]["plan_status"] == "ok"
    assert "<objects>" in rows["full"]["instruction"] and "1:place" in rows["raw"]["instruction"]
    assert len(rows["random"]["instruction"]) == len(rows["cleaned"]["instruction"])
    planned = [r for m, r in rows.items() if m != "none"]
    assert sum(not r["plan_cached"] for r in planned) == 1 and all(r["planner_kind"] == "oracle-perception" for r in planned)
    assert "planner: 1 calls made, 4 plans from the cache" in out.stdout


def _gated_bench(tmp_path, run_id, *extra):
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-k", "libero_goal-t01 or libero_goal-t08", "--suites", "libero_goal",
           "--modes", "none", "--init-states", "0,1,2,3", "--gate", "--strict", "--baselines-dir", str(tmp_path / "baselines"),
           "--reports-dir", str(tmp_path), "--run-id", run_id, "-p", "no:cacheprovider", "--plan-cache", "off", *extra]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_gate_flags_a_planted_regression_and_passes_the_unchanged_rerun(tmp_path):
    """Real episodes: the first gated run writes its baseline and fails; the unchanged rerun
    passes with --strict (deterministic cases retrace their episodes); the same cases with the
    scripted policy's place skill disabled are another configuration, gated against the first."""
    first = _gated_bench(tmp_path, "first")
    assert first.returncode == 1 and "MISSING BASELINE" in first.stdout, first.stdout[-3000:] + first.stderr[-2000:]
    (baseline,) = (tmp_path / "baselines" / "recorded").glob("scripted__scene__none__libero_goal__*.json")
    digest = json.loads((tmp_path / "first" / "run.json").read_text())["config_hash"]
    assert baseline.name.endswith(f"__{digest}.json")
    rerun = _gated_bench(tmp_path, "rerun")
    assert rerun.returncode == 0 and "gate: passed" in rerun.stdout, rerun.stdout[-3000:]
    assert "kept their outcome on another trajectory" not in rerun.stdout  # every hash retraced
    planted = _gated_bench(tmp_path, "planted", "--policy-option", "disabled_skills=place", "--gate-against", digest)
    assert planted.returncode == 1, planted.stdout[-3000:]
    assert "REGRESSION libero_goal [none]: 100.0% -> 0.0% (-100.0 points, n=8/8, 8 breaks vs 0 fixes" in planted.stdout
    assert "policy option disabled_skills: [] -> ['place']" in planted.stdout
    gate = json.loads((tmp_path / "planted" / "gate.json").read_text())
    assert gate["failed"] and any(c["regressed"] and c["task_id"] is None for c in gate["comparisons"])
    frozen = [json.loads(x)["trajectory"] for x in (tmp_path / "planted" / "episodes.jsonl").read_text().splitlines()]
    assert all(t["tail_path_m"] < 0.01 for t in frozen)  # the arm stopped: labelled frozen
    assert "failure modes of 8 failed episodes: frozen 8" in planted.stdout
    regen = _gated_bench(tmp_path, "regen", "--force-regen")
    assert regen.returncode == 1 and "BASELINE REGENERATED" in regen.stdout  # a regeneration is never a green run


def test_cameras_render_the_first_frame_then_stop_until_the_next_reset():
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task

    with LiberoEnv(get_task("libero_goal", 8), cameras=True, camera_size=64) as env:
        env.reset(0, 5)
        env.step([0, 0, 0, 0, 0, 0, -1])
        first = env.observation("t", privileged=False).images
        assert sorted(first) == ["agentview", "robot0_eye_in_hand"] and first["agentview"].shape == (64, 64, 3)
        assert first["agentview"].std() > 1  # a real picture, not a blank buffer
        env.set_cameras(False)
        env.step([0, 0, 0, 0, 0, 0, -1])
        assert env.observation("t", privileged=False).images == {}
        env.reset(0, 5)  # back on for the next episode's first frame
        env.step([0, 0, 0, 0, 0, 0, -1])
        again = env.observation("t", privileged=False).images["agentview"]
        assert np.array_equal(again, first["agentview"])  # the same seeded reset: the same scene, pixel for pixel



def test_settling_with_the_cameras_off_then_rendering_once_leaves_the_same_scene():
    """The Bridge-CoT LIBERO reader settles its sampled scenes with the cameras off and renders
    once: the same simulator state, and the same picture but for the last physics substep a
    step's frame lags behind (a few pixels at the gripper)."""
    from bridgelang.core.case import scene_seed
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import get_task
    from bridgelang.runner.instruct import FIRST_FRAME_CAMERA
    from bridgelang.runner.rollout import SETTLE_ACTION

    protocol = get_protocol("openvla")
    task = get_task("libero_goal", 3)
    seen = []
    with LiberoEnv(task, cameras=True, camera_size=128) as env:
        for once in (False, True):
            env.reset(2, scene_seed("libero_goal", 3, 2, 7))
            env.set_cameras(not once)
            for _ in range(protocol.settle_steps):
                env.step(SETTLE_ACTION)
            if once:
                env.render_now()
            seen.append((env.observation(task.language, privileged=False).images[FIRST_FRAME_CAMERA].astype(int),
                         env.state_digest()))
    (every, every_state), (single, single_state) = seen
    assert every_state == single_state
    assert every.shape == single.shape == (128, 128, 3)
    assert (every != single).any(axis=-1).mean() < 0.01
