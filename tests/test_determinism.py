"""Same case, same trajectory (marker ``sim``), in dm_control's manner, over every suite.

A case is played alone in a fresh env, then after another case in the same env, and on another
worker (a separate process): a deterministic policy must give the identical trajectory hash
(every action and the final simulator state) each time. The four main suites and libero_90 run
by default; every LIBERO-PRO perturbation suite the installed LIBERO ships runs with --run-slow.
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from bridgelang.envs.suites import ORIGINAL_SUITES, available_suites, tasks

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[1]
STEPS = 60  # enough for the scripted policy to reach, touch and move things


def suite_params():
    out = []
    for suite in available_suites():
        if suite in ORIGINAL_SUITES:
            last = len(tasks(suite)) - 1  # libero_10 t09: the microwave whose placement drifted with every reset
            out += [pytest.param(suite, 0, id=f"{suite}-t00"), pytest.param(suite, last, id=f"{suite}-t{last:02d}")]
        else:
            out.append(pytest.param(suite, 0, id=f"{suite}-t00", marks=pytest.mark.slow))
    return out


def play(env, suite: str, task_id: int, init_state: int) -> str:
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.policies.scripted.policy import ScriptedPolicy
    from tests.factories import play

    protocol = dataclasses.replace(get_protocol("openvla"), max_steps=dict.fromkeys(get_protocol("openvla").max_steps, STEPS))
    task = tasks(suite)[task_id]
    rec = play(env, ScriptedPolicy(), suite=suite, task_id=task_id, init_state=init_state, instruction=task.language,
               max_steps=STEPS, protocol=protocol)
    assert rec.status != "error", rec.error
    return rec.trajectory_hash


def fresh_env(suite, task_id):
    from bridgelang.envs.libero_env import LiberoEnv

    return LiberoEnv(tasks(suite)[task_id], cameras=False)


@pytest.mark.parametrize("suite, task_id", suite_params())
def test_a_case_gives_the_same_trajectory_alone_and_after_other_cases(suite, task_id):
    with fresh_env(suite, task_id) as env:
        alone = play(env, suite, task_id, 0)
        other = play(env, suite, task_id, 1)
        play(env, suite, task_id, 2)
        after = play(env, suite, task_id, 0)
    assert alone == after, f"{suite} t{task_id:02d} i00 changed after two other cases"
    assert other != alone  # another init state is another episode: the hash can tell them apart


WORKER = """
import json, sys
from tests.test_determinism import fresh_env, play
out = {}
for suite, task_id in json.loads(sys.argv[1]):
    with fresh_env(suite, task_id) as env:
        out[f"{suite}/{task_id}"] = play(env, suite, task_id, 0)
print("HASHES " + json.dumps(out))
"""


def test_a_case_gives_the_same_trajectory_on_another_worker_and_in_another_order():
    cases = [(s, 0) for s in ORIGINAL_SUITES]
    worker = subprocess.run([sys.executable, "-c", WORKER, json.dumps(cases)], cwd=ROOT, capture_output=True, text=True,
                            timeout=900)
    assert worker.returncode == 0, worker.stderr[-3000:]
    theirs = json.loads(worker.stdout.split("HASHES ", 1)[1])
    ours = {}
    for suite, task_id in reversed(cases):  # here: the other order, each after a different case of its task
        with fresh_env(suite, task_id) as env:
            play(env, suite, task_id, 3)
            ours[f"{suite}/{task_id}"] = play(env, suite, task_id, 0)
    assert ours == theirs


# -- the kept reset (envs.kept_reset): the same episodes as after LIBERO's full hard reset ------
def kept_params():
    out = []
    for suite in available_suites():
        if suite in ORIGINAL_SUITES:
            n = len(tasks(suite))
            for task_id in range(n):
                default = suite != "libero_90" and task_id in (0, n - 1)
                marks = () if default else (pytest.mark.slow,)
                out.append(pytest.param(suite, task_id, id=f"{suite}-t{task_id:02d}", marks=marks))
        else:
            out.append(pytest.param(suite, 0, id=f"{suite}-t00", marks=pytest.mark.slow))
    return out


@pytest.mark.parametrize("suite, task_id", kept_params())
def test_the_kept_reset_plays_the_episodes_of_the_full_reset(suite, task_id):
    from bridgelang.envs.libero_env import LiberoEnv

    task = tasks(suite)[task_id]
    hashes = {}
    for path in ("full", "kept"):
        with LiberoEnv(task, cameras=False, reset=path) as env:
            hashes[path] = [play(env, suite, task_id, i) for i in (0, 1, 2, 0)]
    assert hashes["kept"] == hashes["full"], f"{suite} t{task_id:02d}: the kept reset played other episodes"
    assert len(set(hashes["kept"][:3])) == 3  # three init states: three episodes the hash tells apart


@pytest.mark.parametrize("suite, task_id", [("libero_goal", 0), ("libero_10", 9)])
def test_episodes_leave_the_compiled_assets_as_compiled(suite, task_id):
    """Why the kept reset may leave textures, meshes and their BVH trees out of what it restores:
    episodes (the articulated microwave's among them) and resets never write them."""
    import numpy as np

    from bridgelang.envs.kept_reset import ASSET_ARRAYS
    from bridgelang.envs.libero_env import LiberoEnv

    with LiberoEnv(tasks(suite)[task_id], cameras=False, reset="kept") as env:
        play(env, suite, task_id, 0)  # the first reset compiles the model the kept reset keeps
        model = env._env.env.sim.model._model
        compiled = {name: np.array(getattr(model, name)) for name in dir(model) if name.startswith(ASSET_ARRAYS)}
        assert sum(a.nbytes for a in compiled.values()) > 50e6  # the bulk of the model: textures, meshes
        for init_state in (1, 2):
            play(env, suite, task_id, init_state)
        assert env._env.env.sim.model._model is model  # kept, not rebuilt
        # bytes, not values: a few degenerate polygons' normals are NaN, as compiled
        changed = [name for name, array in compiled.items() if getattr(model, name).tobytes() != array.tobytes()]
    assert not changed, f"episodes wrote compiled assets the kept reset does not restore: {changed}"


def test_libero_s_model_assembly_draws_no_global_random_numbers():
    """Why the kept reset can skip ``_load_model``: assembling the model draws nothing from the
    global generators, so the seeded placement ``_reset_internal`` draws after it is the same."""
    import random

    import numpy as np

    with fresh_env("libero_10", 9) as env:  # a task with a property sampler (the microwave door)
        inner = env._env.env
        np.random.seed(5)
        random.seed(5)
        before = (np.random.get_state(), random.getstate())
        inner._load_model()
        after = (np.random.get_state(), random.getstate())
    assert before[0][0] == after[0][0] and np.array_equal(before[0][1], after[0][1]) and before[0][2:] == after[0][2:]
    assert before[1] == after[1]
