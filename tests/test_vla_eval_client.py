"""``--policy vla-eval`` against vla-eval's own model server (its ``PredictModelServer`` under its
``serve_async``, PyPI ``vla-eval`` 0.8.0) wrapping a stand-in model (``tests/vla_eval_own_server.py``;
no model anywhere): the hello handshake and what the server asked for; what the server was sent
against what vla-eval's own ``LIBEROBenchmark.make_obs`` builds, and the actions played against
what its ``LIBEROBenchmark.step`` plays, both run here on a stand-in env; a server's error message
and a dropped connection each ending one episode; a server that is down; requests refused with
why; the served model in the config hash; and, with the simulator, camera-on LIBERO steps
against ``make_obs`` on robosuite's raw observation.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import re
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bridgelang.core.errors import BackendUnavailable
from bridgelang.policies.standin import vla_eval_model_chunk
from bridgelang.policies.vla_eval.hello import LIBERO_ACTION_SPEC, LIBERO_DUMMY_ACTION, LIBERO_PARAMS
from bridgelang.policies.vla_eval.wire import LIBERO_ENV_RESOLUTION, robosuite_axis_angle
from bridgelang.runner.config import RunConfig
from tests.factories import play
from tests.fakes import FakeCameraEnv
from tests.standin_servers import answering_process, free_port
from tests.test_vla_clients import client, observations
from tests.vla_eval_own_server import StandinVlaEvalServer, serve_in_thread

SERVER = Path(__file__).with_name("vla_eval_own_server.py")
ROOT = SERVER.parents[1]
FULL = {"send_state": True, "send_wrist_image": True}
FAST = dict(timeout_s="2", retries="1", backoff_s="0.05")
TASK = "put the bowl on the plate"


# ---- vla-eval's own LIBERO adapter, on a stand-in env ---------------------------------------------

def libero_benchmark_class():
    """vla-eval's ``LIBEROBenchmark``; importing it sets EGL variables for the process, which this
    undoes so that the simulator tests after it render as they would alone."""
    saved = {k: os.environ.get(k) for k in ("EGL_PLATFORM", "PYOPENGL_PLATFORM")}
    from vla_eval.benchmarks.libero.benchmark import LIBEROBenchmark

    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    return LIBEROBenchmark


class TheirLibero:
    """vla-eval's ``LIBEROBenchmark`` built with a server's ``observation_params`` as its orchestrator
    merges them, on a stand-in env (``robots`` given: the simulator's own) that keeps what it is stepped with."""

    def __init__(self, params: dict, robots=None):
        from vla_eval.recording import NullEpisodeRecorder

        cls = libero_benchmark_class()
        self.bench = cls(**{k: v for k, v in params.items() if k in LIBERO_PARAMS})
        controller = SimpleNamespace(ee_pos=np.zeros(3), ee_ori_mat=np.eye(3))
        self.played, self._raw = [], None
        self.bench._env = SimpleNamespace(robots=robots or [SimpleNamespace(controller=controller)], step=self._step)
        self.bench._recorder = NullEpisodeRecorder()

    def _step(self, action):
        self.played.append(np.asarray(action, dtype=np.float64))
        return self._raw, 0.0, False, {}

    def observation(self, raw: dict, instruction: str) -> dict:
        return self.bench.make_obs(raw, {"name": instruction})

    def play(self, answer: dict, raw: dict) -> np.ndarray:
        self._raw = raw
        self.bench.step(answer)
        return self.played[-1]


def raw_of(obs) -> dict:
    """robosuite's raw observation an upright bridgelang observation came from (frames upside down)."""
    return {"agentview_image": obs.images["agentview"][::-1, ::-1],
            "robot0_eye_in_hand_image": obs.images["robot0_eye_in_hand"][::-1, ::-1],
            "robot0_eef_pos": obs.eef_pos, "robot0_eef_quat": obs.eef_quat, "robot0_gripper_qpos": obs.gripper_qpos}


def turned_observations(n: int, instruction: str = TASK):
    """Stand-in observations whose hand turns through quaternions of either sign of w (where
    vla-eval's antipodal flip and robosuite's formula differ)."""
    rng = np.random.default_rng(5)
    out = []
    for obs in observations(n, instruction):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        out.append(dataclasses.replace(obs, eef_quat=quat, eef_pos=obs.eef_pos + rng.normal(scale=0.05, size=3)))
    return out


def assert_sent_as_vla_eval_sends(sent: dict, theirs: dict) -> None:
    """Key by key, value by value, dtype by dtype; ``controller_states`` is the one key not sent."""
    assert set(theirs) - set(sent) <= {"controller_states"} and set(sent) <= set(theirs), (sorted(sent), sorted(theirs))
    assert sent["task_description"] == theirs["task_description"]
    assert list(sent["images"]) == list(theirs["images"])
    for name, frame in theirs["images"].items():
        assert sent["images"][name].dtype == frame.dtype and np.array_equal(sent["images"][name], frame), name
    if "states" in theirs:
        assert sent["states"].dtype == theirs["states"].dtype and np.array_equal(sent["states"], theirs["states"])


# ---- the handshake and what is sent -------------------------------------------------------------

def test_the_hello_handshake_says_what_the_server_asked_for():
    model = StandinVlaEvalServer({**FULL, "quat_no_antipodal": True, "max_episode_steps": 300})
    with serve_in_thread(model) as port:
        remote = client("vla-eval", host="127.0.0.1", port=port)
        assert remote.info.kind == "vla"
        remote.health()  # vla-eval's GET /health, then the hello
        remote.close()
    assert remote.hello["model_server"] == "StandinVlaEvalServer" and remote.hello["protocol_version"] == 1
    assert remote.hello["observation_params"] == {**FULL, "quat_no_antipodal": True, "max_episode_steps": 300}
    assert (remote.terms.send_state, remote.terms.send_wrist_image, remote.terms.quat_no_antipodal) == (True,) * 3
    assert remote.terms.dropped == {"max_episode_steps": 300}  # LIBEROBenchmark takes no such key: vla-eval drops it
    assert remote.info.name == "vla-eval" and remote.info.kind == "stand-in"  # the server's class names a stand-in
    assert json.loads(remote.served["observation_params"]) == remote.hello["observation_params"]
    assert json.loads(remote.served["action_spec"]) == {k: v.to_dict() for k, v in LIBERO_ACTION_SPEC.items()}


@pytest.mark.parametrize("params", [{}, FULL, {**FULL, "quat_no_antipodal": True}, {"send_wrist_image": True}],
                         ids=["agentview", "state+wrist", "state+wrist+no-antipodal", "wrist"])
def test_what_is_sent_and_played_is_what_vla_evals_libero_adapter_sends_and_plays(params):
    model, theirs = StandinVlaEvalServer(params), TheirLibero(params)
    obs = turned_observations(6)
    with serve_in_thread(model) as port:
        remote = client("vla-eval", host="127.0.0.1", port=port)
        remote.health()
        remote.reset(TASK, 7, suite="libero_goal")
        got = [remote.act(o) for o in obs]
        remote.reset("open the drawer", 7, suite="libero_goal")  # the first episode's end is sent here
        remote.close()
        time.sleep(0.2)
    assert model.starts[0] == {"task": {"name": TASK, "suite": "libero_goal", "seed": 7}}
    assert model.ends[0] == {"steps": 6} and len(model.ends) == 2  # at the next reset, then at close
    grippers = set()
    for o, sent, action in zip(obs, model.received, got):
        want = theirs.observation(raw_of(o), TASK)
        assert_sent_as_vla_eval_sends(sent, want)
        answer = {"actions": vla_eval_model_chunk(want)[0].astype(np.float32)}  # PredictModelServer sends float32
        assert np.array_equal(action, theirs.play(answer, raw_of(o)))
        grippers.add((np.sign(answer["actions"][-1]), action[-1]))
    assert {g for _, g in grippers} == {-1.0, 1.0} and all(s == g for s, g in grippers)  # binarised, both ways


def test_a_chunk_is_played_one_action_per_observation_by_vla_evals_server():
    model, theirs = StandinVlaEvalServer(FULL, chunk_size=4), TheirLibero(FULL)
    obs = turned_observations(8)
    with serve_in_thread(model) as port:
        remote = client("vla-eval", port=port)
        remote.reset(TASK, 7, suite="libero_goal")  # no health(): the first reset reads the hello
        got = [remote.act(o) for o in obs]
        remote.close()
    assert len(model.received) == 2  # the model was asked at steps 0 and 4
    for t, action in enumerate(got):
        chunk = vla_eval_model_chunk(theirs.observation(raw_of(obs[t - t % 4]), TASK)).astype(np.float32)
        assert np.array_equal(action, theirs.play({"actions": chunk[t % 4]}, raw_of(obs[t])))


def test_vla_evals_libero_constructor_spec_and_rotations_are_the_ones_the_client_reads():
    cls = libero_benchmark_class()
    from vla_eval.benchmarks.libero import benchmark as their
    from vla_eval.rotation import quat_to_axisangle

    assert tuple(inspect.signature(cls.__init__).parameters)[1:] == LIBERO_PARAMS
    assert cls().get_action_spec() == LIBERO_ACTION_SPEC
    assert their.LIBERO_ENV_RESOLUTION == LIBERO_ENV_RESOLUTION
    assert tuple(their.LIBERO_DUMMY_ACTION) == LIBERO_DUMMY_ACTION
    quats = np.random.default_rng(0).normal(size=(200, 4))
    quats = np.vstack([quats / np.linalg.norm(quats, axis=1, keepdims=True), [[0, 0, 0, 1.0], [0, 0, 0, -1.0]]])
    for q in quats:
        assert np.array_equal(robosuite_axis_angle(q), their._quat_to_axisangle_robosuite(q))
    flipped = [q for q in quats if q[3] < 0 and np.linalg.norm(q[:3]) > 1e-3]
    assert flipped and all(not np.allclose(robosuite_axis_angle(q), quat_to_axisangle(q)) for q in flipped)


# ---- failures: an episode error with its reason, the next episode played ----------------------------

def test_a_server_error_message_ends_the_episode_with_it_and_the_next_episode_is_played():
    model = StandinVlaEvalServer(FULL, fault="raise", after=3)
    with serve_in_thread(model) as port:
        policy = client("vla-eval", port=port, **FAST)
        policy.health()
        first = play(FakeCameraEnv(), policy, max_steps=12)
        second = play(FakeCameraEnv(), policy, max_steps=12)
        policy.close()
    assert first.status == "error" and first.steps == 3  # the three good answers were played
    assert "observation_failed: ValueError: stand-in vla-eval model failed on purpose" in first.error, first.error
    assert second.status == "ok" and second.steps == 12 and second.error is None


def server_process(port: int, params: dict, *fault: str):
    return answering_process([sys.executable, str(SERVER), str(port), json.dumps(params), *fault],
                             f"http://127.0.0.1:{port}/health", what="vla-eval's server", env={"PYTHONPATH": str(ROOT)})


def test_a_dropped_connection_ends_the_episode_and_the_next_one_reconnects():
    port = free_port()
    policy = client("vla-eval", port=port, **FAST)
    with server_process(port, FULL, "die", "3") as proc:
        policy.health()
        first = play(FakeCameraEnv(), policy, max_steps=12)
        assert proc.wait(timeout=10) == 3
    with server_process(port, FULL):  # the same server, started again
        second = play(FakeCameraEnv(), policy, max_steps=12)
        policy.close()
    assert first.status == "error" and first.steps == 3
    assert re.search(r"failed mid-episode .*ConnectionClosed", first.error), first.error
    assert second.status == "ok" and second.steps == 12


def test_an_answer_that_comes_too_late_is_a_timeout_and_the_next_episode_is_played():
    model = StandinVlaEvalServer(FULL, fault="hang", after=2)
    with serve_in_thread(model) as port:
        policy = client("vla-eval", port=port, timeout_s="1", retries="1", backoff_s="0.05")
        first = play(FakeCameraEnv(), policy, max_steps=6)
        second = play(FakeCameraEnv(), policy, max_steps=6)  # on a new connection, once the model is free
        policy.close()
    assert first.status == "error" and first.steps == 2
    assert re.search(r"no answer within 1 s \(timeout\)", first.error), first.error
    assert second.status == "ok" and second.steps == 6


def test_a_server_down_at_start_fails_the_health_check_with_one_message():
    port = free_port()
    with pytest.raises(BackendUnavailable, match=f"^no vla-eval server answers at ws://127.0.0.1:{port} ") as info:
        client("vla-eval", port=port, timeout_s="1").health()
    assert "\n" not in str(info.value) and info.value.__cause__ is None


# ---- what cannot be honoured is refused with why ------------------------------------------------------

@pytest.mark.parametrize("params, action_spec, why", [
    ({"absolute_action": True}, None, r"absolute_action=True: bridgelang's env plays OSC_POSE deltas"),
    ({"env_seed": 0, "quat_no_antipodal": True}, None, r"env_seed=0: vla-eval seeds its env once .* case_seeds=true"),
    ({"seed": 0}, None, r"seed=0: .*bridgelang seeds every reset from the case"),
    ({"max_steps": 100}, None, r"max_steps=100: the protocol fixes each suite's step limit"),
    ({"num_steps_wait": 5}, None, r"num_steps_wait=5: every bridgelang protocol settles \[10\] steps"),
    ({"suite": "libero_10"}, None, r"suite='libero_10': each case fixes its suite"),
    ({}, {"gripper": {"name": "gripper", "dims": 1, "format": "continuous_01", "range": [0, 1]}},
     r"action spec does not fit LIBERO's \(gripper: continuous_01 vs binary_close_positive\)"),
])
def test_a_request_that_cannot_be_honoured_is_refused_naming_it_and_why(params, action_spec, why):
    with serve_in_thread(StandinVlaEvalServer(params, action_spec=action_spec)) as port:
        with pytest.raises(BackendUnavailable, match=why):
            client("vla-eval", port=port).health()


def test_case_seeds_plays_a_server_that_asks_for_a_seed_and_records_the_request():
    params = {"env_seed": 0, "quat_no_antipodal": True, "num_steps_wait": 10, "absolute_action": False}
    with serve_in_thread(StandinVlaEvalServer(params)) as port:  # what vla-eval's OFT server asks for
        remote = client("vla-eval", port=port, case_seeds="true")
        remote.health()
        episode = play(FakeCameraEnv(), remote, max_steps=3)
        remote.close()
    assert episode.status == "ok" and remote.terms.dropped == {"env_seed": 0} and remote.terms.quat_no_antipodal
    assert json.loads(remote.served["observation_params"])["env_seed"] == 0


# ---- the served model in the config hash ----------------------------------------------------------

def test_the_served_model_is_in_the_config_hash():
    def run_hash(server, **options):
        with serve_in_thread(server) as port:
            policy = client("vla-eval", port=port, **options)
            policy.health()
            policy.close()
        return policy.served, RunConfig(policy="vla-eval", policy_options={"port": port, **options}).with_served(
            policy.served).hash

    name = "standin-a"
    served, named = run_hash(StandinVlaEvalServer(FULL), model=name)
    assert served["model_server"] == "StandinVlaEvalServer" and served["model"] == name and "address" not in served
    assert run_hash(StandinVlaEvalServer(FULL), model=name, timeout_s="5") == (served, named)  # another port
    assert run_hash(StandinVlaEvalServer({"send_state": True}), model=name)[1] != named  # asked for other things
    other_spec = {**{k: v.to_dict() for k, v in LIBERO_ACTION_SPEC.items()}, "extra": {"name": "x", "dims": 1,
                                                                                       "format": "raw"}}
    assert run_hash(StandinVlaEvalServer(FULL, action_spec=other_spec), model=name)[1] != named
    unnamed = [run_hash(StandinVlaEvalServer(FULL)) for _ in range(2)]  # no checkpoint named: the address tells
    assert all("address" in s for s, _ in unnamed) and unnamed[0][1] != unnamed[1][1]


# ---- with the simulator: camera-on LIBERO steps against make_obs on robosuite's raw observation ---------

@pytest.mark.sim
@pytest.mark.parametrize("params", [FULL, {**FULL, "quat_no_antipodal": True}], ids=["antipodal", "robosuite-quat"])
def test_camera_on_libero_steps_send_what_vla_evals_make_obs_builds_from_robosuites_observation(params):
    from tests.test_vla_clients import _camera_env

    env, model = _camera_env(), StandinVlaEvalServer(params)
    theirs = TheirLibero(params, robots=env._env.env.robots)
    try:
        with serve_in_thread(model) as port:
            policy = client("vla-eval", port=port)
            policy.reset(env.task.language, 7, suite="libero_goal")
            for t in range(3):
                raw = {k: np.array(v, copy=True) for k, v in env._raw.items()}
                action = policy.act(env.observation(env.task.language, privileged=False))
                want = theirs.observation(raw, env.task.language)
                assert_sent_as_vla_eval_sends(model.received[t], want)
                assert "controller_states" in want and "controller_states" not in model.received[t]
                played = theirs.play({"actions": vla_eval_model_chunk(want)[0].astype(np.float32)}, raw)
                assert np.array_equal(action, played)
                env.step(action)
            policy.close()
    finally:
        env.close()


@pytest.mark.sim
def test_a_libero_episode_through_vla_evals_own_server_is_recorded_as_a_stand_ins(tmp_path):
    from bridgelang.core.case import Case
    from bridgelang.runner.session import BenchSession

    model = StandinVlaEvalServer(FULL)
    with serve_in_thread(model) as port:
        config = RunConfig(policy="vla-eval", planner="none", policy_options={"port": str(port), "model": "standin"})
        session = BenchSession(config, "vla-eval-own", tmp_path)
        session.protocol = dataclasses.replace(session.protocol, max_steps={k: 8 for k in session.protocol.max_steps})
        try:
            record = session.run(Case.parse("libero_goal-t00-i00-s7-none"))
        finally:
            session.close()
    assert record.status == "ok" and record.steps == 8 and record.policy == "vla-eval" and record.error is None
    assert record.policy_kind == "stand-in" and len(model.received) == 8
    assert session.run_config.served["model_server"] == "StandinVlaEvalServer"
    assert session.run_config.hash == config.with_served(session.run_config.served).hash != config.hash
