"""The VLA clients against real servers on 127.0.0.1 hosting stand-ins (no weights anywhere).

- ``openvla`` and ``openpi`` against ``bridgelang serve-policy standin-image`` (a subprocess:
  the real CLI, HTTP and websocket), compared with the stand-in called in-process;
- the batching server under 8 concurrent clients;
- every failure a server can show (``tests/standin_servers.py``) ends the episode as an error
  with its reason, and the next episode is still played; a server that is down at the start
  fails the run at once;
- ``openvla-local`` loading a stand-in checkpoint through transformers' remote code, refusing
  one that ignores the image;
- with the simulator (``sim``): a few camera-on LIBERO steps through each client, checked
  against robosuite's own raw frames and state (flips, preprocessing, state layout, gripper).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from bridgelang.core.errors import BackendUnavailable
from bridgelang.envs.protocol import get_protocol
from bridgelang.policies.actions import openvla_gripper_to_env
from bridgelang.policies.openvla.preprocess import openvla_image
from bridgelang.policies.standin import StandinImagePolicy, openpi_model_chunk, openvla_model_action
from tests.factories import play
from tests.fakes import FakeCameraEnv
from tests.standin_servers import FaultyActServer, FaultyWebsocketServer, free_port, read_json, serve_app_in_thread

ROOT = Path(__file__).resolve().parents[1]


def start_server(*args: str, health: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "bridgelang.cli", "serve-policy", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for _ in range(200):
        try:
            with urllib.request.urlopen(health, timeout=1):
                return proc
        except OSError:
            if proc.poll() is not None:
                pytest.fail(f"serve-policy exited: {proc.stdout.read()}")
            time.sleep(0.1)
    proc.kill()
    pytest.fail(f"serve-policy did not answer {health} in 20 s")


@pytest.fixture(scope="module")
def act_url():
    port = free_port()
    proc = start_server("standin-image", "--port", str(port), health=f"http://127.0.0.1:{port}/health")
    yield f"http://127.0.0.1:{port}"
    proc.terminate()
    proc.wait(timeout=20)


@pytest.fixture(scope="module")
def ws_port():
    port = free_port()
    proc = start_server("standin-image", "--port", str(port), "--protocol", "websocket",
                        health=f"http://127.0.0.1:{port}/healthz")
    yield port
    proc.terminate()
    proc.wait(timeout=20)


def client(name: str, **options):
    from bridgelang.policies import POLICIES

    return POLICIES.build(name, **options)


def observations(n: int, instruction: str = "Open the top drawer of the cabinet"):
    env = FakeCameraEnv()
    out = []
    for _ in range(n):
        out.append(env.observation(instruction, privileged=False))
        env.step(np.zeros(7))
    return out


# ---- openvla over /act ----------------------------------------------------------------------

@pytest.mark.parametrize("encoded", ["false", "true"])
def test_openvla_over_act_is_the_stand_in_in_process(act_url, encoded):
    remote, local = client("openvla", url=act_url, encoded=encoded), StandinImagePolicy()
    assert remote.info.kind == "vla"
    remote.health()
    assert remote.info.name == "openvla" and remote.info.kind == "stand-in"  # the server said what it hosts
    for p in (remote, local):
        p.reset("Open the top drawer of the cabinet", 7, suite="libero_goal")
    for obs in observations(4):
        a, b = remote.act(obs), local.act(obs)
        assert a.shape == (7,) and np.array_equal(a, b) and a[-1] in (-1.0, 1.0)
    # the stand-in checkpoint knows only *_no_noops keys: the client fell back and kept the key
    assert remote._keys == {"libero_goal": "libero_goal_no_noops"}


def test_a_libero_pro_suite_asks_for_the_key_of_the_suite_it_perturbs(act_url):
    remote = client("openvla", url=act_url)
    remote.reset("Open the top drawer of the cabinet", 7, suite="libero_goal_lan")
    obs = observations(1)[0]
    want = openvla_gripper_to_env(openvla_model_action(openvla_image(obs.images["agentview"]), obs.instruction,
                                                       "libero_goal_no_noops"))
    assert np.array_equal(remote.act(obs), want) and remote._keys == {"libero_goal": "libero_goal_no_noops"}


def test_a_key_the_checkpoint_lacks_is_an_error_naming_both_tries(act_url):
    remote = client("openvla", url=act_url)
    remote.reset("x", 7, suite="libero_90")
    with pytest.raises(RuntimeError, match="'libero_90' and 'libero_90_no_noops'"):
        remote.act(observations(1)[0])


def test_the_server_adds_the_prompt_the_client_sends_the_instruction_as_given(act_url):
    """Two instructions that differ only in case give the same action: the server lower-cases,
    as deploy.py's get_openvla_prompt does."""
    a, b = (client("openvla", url=act_url, unnorm_key="libero_goal_no_noops") for _ in range(2))
    a.reset("Open The Drawer", 7, suite="libero_goal")
    b.reset("open the drawer", 7, suite="libero_goal")
    obs = observations(1)[0]
    assert np.array_equal(a.act(obs), b.act(obs))


# ---- openpi over websocket ------------------------------------------------------------------

def test_a_served_model_not_its_address_is_in_the_config_hash(act_url, ws_port):
    """serve-policy says what it hosts; the run's config hash names that, not the port."""
    from bridgelang.runner.config import RunConfig
    from bridgelang.serve.policy import make_app

    def run_hash(name, **options):
        policy = client(name, **options)
        policy.health()
        return policy.served, RunConfig(policy=name, policy_options=options).with_served(policy.served).hash

    served, here = run_hash("openvla", url=act_url)
    assert served == {"policy": "standin-image"}
    with serve_app_in_thread(make_app(StandinImagePolicy())) as same_model:
        assert run_hash("openvla", url=same_model, timeout_s="5") == (served, here)  # another port and timeout
    with serve_app_in_thread(make_app(StandinImagePolicy(center_crop=False))) as other_model:
        assert run_hash("openvla", url=other_model)[0] == {"policy": "standin-image", "center_crop": "false"}
        assert run_hash("openvla", url=other_model)[1] != here
    ws_served, ws_hash = run_hash("openpi", port=ws_port)
    assert ws_served == served and ws_hash == RunConfig(policy="openpi", policy_options={"port": 1}).with_served(served).hash


def test_openpi_replans_every_five_steps_from_the_servers_chunk(ws_port):
    from bridgelang.policies.openpi.client import openpi_observation

    remote = client("openpi", host="127.0.0.1", port=ws_port)
    remote.health()
    remote.reset("put the bowl on the plate", 7, suite="libero_goal")
    obs = observations(10, "put the bowl on the plate")
    got = [remote.act(o) for o in obs]
    first, second = (openpi_model_chunk(openpi_observation(obs[t]))["actions"] for t in (0, 5))
    assert np.array_equal(np.stack(got[:5]), first[:5]) and np.array_equal(np.stack(got[5:]), second[:5])
    assert remote.metadata["policy"] == "standin-image" and remote.metadata["kind"] == "stand-in"
    assert remote.info.name == "openpi" and remote.info.kind == "stand-in"
    remote.close()


def test_openpi_sends_the_state_openpis_example_sends():
    """position, axis-angle (robosuite's quat2axisangle), the two finger joints; images padded to 224."""
    from bridgelang.policies.openpi.client import openpi_observation

    obs = observations(1)[0]
    element = openpi_observation(obs)
    assert element["observation/state"].shape == (8,) and np.array_equal(element["observation/state"], obs.state())
    assert element["observation/image"].shape == element["observation/wrist_image"].shape == (224, 224, 3)
    assert element["prompt"] == obs.instruction


# ---- batching -------------------------------------------------------------------------------

def test_concurrent_clients_are_batched_and_get_their_own_answers():
    """8 clients at once against a stand-in with a 50 ms model call: calls carry several
    requests, and every answer is the one that client would get alone."""
    port = free_port()
    proc = start_server("standin-image", "--port", str(port), "--policy-option", "latency_ms=50", "--max-batch", "8",
                        "--max-wait-ms", "5", health=f"http://127.0.0.1:{port}/health")
    try:
        url, obs = f"http://127.0.0.1:{port}", observations(8)
        want = [StandinImagePolicy() for _ in obs]
        for p in want:
            p.reset("open the drawer", 7, suite="libero_goal")
        results = [None] * 8

        def run(i):
            c = client("openvla", url=url, unnorm_key="libero_goal_no_noops")
            c.reset("open the drawer", 7, suite="libero_goal")
            results[i] = [c.act(obs[i]) for _ in range(3)]

        threads = [threading.Thread(target=run, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        for i, got in enumerate(results):
            assert got is not None and all(np.array_equal(a, want[i].act(obs[i])) for a in got)
        sizes = {int(k): v for k, v in read_json(f"{url}/health")["batch_sizes"].items()}
        assert sum(k * v for k, v in sizes.items()) == 24 and max(sizes) > 1, sizes
    finally:
        proc.terminate()
        proc.wait(timeout=20)


# ---- failures: recorded with their reason, the run goes on ------------------------------------

def _episode(policy, max_steps: int = 12):
    env = FakeCameraEnv()
    return play(env, policy, max_steps=max_steps)


FAST = dict(timeout_s="0.5", retries="1", backoff_s="0.01")


@pytest.mark.parametrize("mode, reason", [
    ("error", "answered 'error' for unnorm_key 'libero_goal' and 'libero_goal_no_noops'"),
    ("nan", "non-finite action"),
    ("shape", r"shape \(2, 7\), expected \(7,\)"),
    ("die", "failed after 2 attempts"),
    ("hang", r"no answer within 0.5 s \(timeout\)"),
])
def test_an_openvla_server_failure_is_an_episode_error_with_its_reason(mode, reason):
    with FaultyActServer(mode, after=3) as server:
        policy = client("openvla", url=server.url, **FAST)
        policy.health()
        assert policy.info.kind == "vla"  # a server that does not say what it hosts (deploy.py) stays a VLA's
        first, second = _episode(policy), _episode(policy)
    assert first.status == "error" and re.search(reason, first.error), first.error
    assert first.steps == (3 if mode == "die" else 0)  # the three good answers were played
    assert second.status == "error"  # the run went on: the next episode was played and recorded


@pytest.mark.parametrize("mode, reason", [
    ("traceback", "stand-in model failed"),
    ("shape", "fewer than the 5 steps between replans"),
    ("die", "failed after 2 attempts"),
    ("hang", r"no answer within 0.5 s \(timeout\)"),
])
def test_an_openpi_server_failure_is_an_episode_error_with_its_reason(mode, reason):
    with FaultyWebsocketServer(mode, after=1) as server:
        policy = client("openpi", host="127.0.0.1", port=server.port, **FAST)
        first = _episode(policy)
        second = _episode(policy)
        policy.close()
    assert first.status == "error" and re.search(reason, first.error), first.error
    assert first.steps == (5 if mode == "die" else 0)  # one good chunk: five steps played
    assert second.status == "error"


@pytest.mark.parametrize("name, options", [("openvla", {"url": "http://127.0.0.1:{port}"}),
                                           ("openpi", {"host": "127.0.0.1", "port": "{port}"})])
def test_a_server_down_at_start_fails_the_health_check_with_one_message(name, options):
    port = free_port()
    policy = client(name, **{k: v.format(port=port) for k, v in options.items()}, timeout_s="1")
    with pytest.raises(BackendUnavailable, match=f"no (openpi )?server answers at .*{port}"):
        policy.health()


def test_a_bench_run_against_a_dead_server_stops_at_once(tmp_path):
    port = free_port()
    out = subprocess.run([sys.executable, "-m", "pytest", "bench", "-k", "libero_goal-t00-i00-s7-none", "-p",
                          "no:cacheprovider", "--policy", "openvla", "--policy-option", f"url=http://127.0.0.1:{port}",
                          "--reports-dir", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    text = out.stdout + out.stderr
    assert out.returncode == 4, text[-2000:]  # pytest's usage error: nothing was played
    assert f"policy 'openvla' is not available: no server answers at http://127.0.0.1:{port}" in text
    assert not list(tmp_path.iterdir())  # no run was started


# ---- serve-policy refuses what it cannot serve ----------------------------------------------

def test_serve_policy_refuses_a_privileged_policy():
    out = subprocess.run([sys.executable, "-m", "bridgelang.cli", "serve-policy", "scripted", "--port", str(free_port())],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "policy 'scripted' cannot be served over http" in (out.stdout + out.stderr)


# ---- openvla-local: a stand-in checkpoint through transformers' remote code ------------------

@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    from tests.tiny_openvla import build_checkpoint

    root = tmp_path_factory.mktemp("openvla-standin")
    return build_checkpoint(root / "sees"), build_checkpoint(root / "blind", sees_image=False)


def test_openvla_local_loads_and_acts(checkpoints):
    sees, _ = checkpoints
    policy = client("openvla-local", path=str(sees), trust_remote_code="true", dtype="float32")
    policy.health()
    policy.reset("Open the top drawer", 7, suite="libero_goal")
    assert policy._key == "libero_goal_no_noops"  # OpenVLA's rule: the suite, else *_no_noops
    obs = observations(2)
    actions = [policy.act(o) for o in obs]
    assert all(a.shape == (7,) and np.all(np.isfinite(a)) and a[-1] in (-1.0, 1.0) for a in actions)
    assert not np.array_equal(actions[0], actions[1])


def test_openvla_local_needs_an_explicit_opt_in_for_remote_code(checkpoints):
    with pytest.raises(BackendUnavailable, match="trust_remote_code=true"):
        client("openvla-local", path=str(checkpoints[0])).health()


def test_openvla_local_refuses_a_model_that_ignores_the_image(checkpoints):
    with pytest.raises(BackendUnavailable, match="ignores the image.*issue 346"):
        client("openvla-local", path=str(checkpoints[1]), trust_remote_code="true", dtype="float32").health()


def test_openvla_local_served_over_act(checkpoints):
    """serve-policy openvla-local answers /act as deploy.py does: the same action as in-process."""
    from bridgelang.serve.policy import make_app

    served = client("openvla-local", path=str(checkpoints[0]), trust_remote_code="true", dtype="float32")
    local = client("openvla-local", path=str(checkpoints[0]), trust_remote_code="true", dtype="float32")
    with serve_app_in_thread(make_app(served)) as url:
        remote = client("openvla", url=url)
        for p in (remote, local):
            p.reset("Open the top drawer", 7, suite="libero_goal")
        obs = observations(2)
        assert all(np.array_equal(remote.act(o), local.act(o)) for o in obs)


# ---- with the simulator: camera-on steps, checked against robosuite's raw frames -------------

class Recording:
    """Wraps the stand-in model to keep what the server was sent."""

    def __init__(self):
        self.inner, self.received = StandinImagePolicy(), []
        self.info = self.inner.info

    def act_batch(self, requests):
        self.received.extend(requests)
        return self.inner.act_batch(requests)

    def infer_batch(self, observations):
        self.received.extend(observations)
        return self.inner.infer_batch(observations)


def _camera_env(task_id: int = 0):
    from bridgelang.core.case import scene_seed
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task
    from bridgelang.runner.rollout import reset_and_settle

    protocol = get_protocol("openvla")
    env = LiberoEnv(get_task("libero_goal", task_id), cameras=True, camera_size=256)
    reset_and_settle(env, 0, scene_seed("libero_goal", task_id, 0, 7), protocol)
    return env


def _quat2axisangle(quat):  # robosuite's transform_utils.quat2axisangle, as openpi's example copies it
    import math

    quat = np.array(quat, dtype=np.float64)
    quat[3] = min(max(quat[3], -1.0), 1.0)
    den = np.sqrt(1.0 - quat[3] * quat[3])
    return np.zeros(3) if math.isclose(den, 0.0) else quat[:3] * 2.0 * math.acos(quat[3]) / den


@pytest.mark.sim
def test_openvla_camera_on_steps_match_openvlas_pipeline_on_robosuites_frames():
    from bridgelang.serve.policy import make_app

    model, env = Recording(), _camera_env()
    try:
        with serve_app_in_thread(make_app(model)) as url:
            policy = client("openvla", url=url)
            policy.reset(env.task.language, 7, suite="libero_goal")
            for _ in range(4):
                raw = env._raw["agentview_image"]  # robosuite's own frame, upside down
                action = policy.act(env.observation(env.task.language, privileged=False))
                sent = model.received[-1]
                assert np.array_equal(sent["image"], openvla_image(np.ascontiguousarray(raw[::-1, ::-1])))
                assert sent["instruction"] == env.task.language and sent["unnorm_key"] == "libero_goal_no_noops"
                want = openvla_gripper_to_env(openvla_model_action(sent["image"], env.task.language, "libero_goal_no_noops"))
                assert np.array_equal(action, want)
                env.step(action)
    finally:
        env.close()


@pytest.mark.sim
def test_openpi_camera_on_steps_send_robosuites_state_and_frames():
    import asyncio

    from openpi_client import image_tools

    from bridgelang.serve.websocket import run_websocket

    model, env, port = Recording(), _camera_env(), free_port()
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    task = loop.create_task(run_websocket(model, "127.0.0.1", port, ready=lambda s: ready.set()))

    def serve():
        try:
            loop.run_until_complete(task)
        except asyncio.CancelledError:  # how the test stops it
            pass

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        assert ready.wait(20)
        policy = client("openpi", host="127.0.0.1", port=port, replan_steps=2)
        policy.reset(env.task.language, 7, suite="libero_goal")
        for t in range(4):
            raw = env._raw
            action = policy.act(env.observation(env.task.language, privileged=False))
            if t % 2 == 0:  # a new chunk was asked for: check what was sent
                sent = model.received[-1]
                state = np.concatenate([raw["robot0_eef_pos"], _quat2axisangle(raw["robot0_eef_quat"]),
                                        raw["robot0_gripper_qpos"]])
                assert np.allclose(sent["observation/state"], state, atol=1e-12, rtol=0)
                for key, cam in (("observation/image", "agentview_image"), ("observation/wrist_image", "robot0_eye_in_hand_image")):
                    want = image_tools.convert_to_uint8(image_tools.resize_with_pad(
                        np.ascontiguousarray(raw[cam][::-1, ::-1]), 224, 224))
                    assert np.array_equal(sent[key], want)
                chunk = openpi_model_chunk(sent)["actions"]
            assert np.array_equal(action, chunk[t % 2])
            env.step(action)
        policy.close()
    finally:
        loop.call_soon_threadsafe(task.cancel)
        thread.join(timeout=10)
        env.close()


# ---- camera-on episodes are filmed while played ----------------------------------------------

@pytest.mark.sim
def test_a_camera_on_policys_episode_is_filmed_while_played(tmp_path):
    """--video for a VLA: the MP4 comes from the frames the episode rendered (no replay)."""
    import dataclasses

    from bridgelang.core.case import Case
    from bridgelang.core.store import VIDEOS, read_lines
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession
    from bridgelang.runner.video import live_video_lines

    session = BenchSession(RunConfig(policy="standin-image", planner="none"), "live", tmp_path, video="all")
    session.protocol = dataclasses.replace(session.protocol, max_steps={k: 5 for k in session.protocol.max_steps})
    try:
        record = session.run(Case.parse("libero_goal-t00-i00-s7-none"))
    finally:
        session.close()
    run_dir = tmp_path / "live"
    index = read_lines(run_dir / VIDEOS)
    assert record.status == "ok" and record.steps == 5 and record.policy_kind == "stand-in"
    assert index == [{"case_id": record.case_id, "video": f"videos/{record.case_id}.mp4", "live": True, "frames": 6}]
    assert (run_dir / index[0]["video"]).stat().st_size > 1000  # the settled frame and one per step
    assert "filmed while played, 6 frames" in live_video_lines(run_dir)[0]


@pytest.mark.parametrize("transformers_version, timm_version, says", [
    ("4.57.6", "1.0.31", "this venv has transformers 4.57.6 (4.57 fails loading it: no _supports_sdpa"),
    ("5.27.0", "1.0.31", "this venv has transformers 5.27.0 (4.57 fails loading it: no _supports_sdpa; 5.x fails "
                         "importing PaddingStrategy"),
    ("4.40.1", "1.0.31", "which accepts timm 0.9.10, 0.9.11, 0.9.12, 0.9.16 only; this venv has timm 1.0.31"),
])
def test_openvla_local_refuses_openvlas_own_code_outside_its_pins_before_loading(monkeypatch, transformers_version,
                                                                                   timm_version, says):
    """The versions OpenVLA's modeling_prismatic.py cannot run under, each refused naming the pins
    (the message is printed: `pytest -s`); the load itself is tested in tests/test_openvla_own_code.py."""
    import importlib.metadata

    import transformers

    from bridgelang.policies.openvla.local import OPENVLA_PINS, check_openvla_pins

    monkeypatch.setattr(transformers, "__version__", transformers_version)
    monkeypatch.setattr(importlib.metadata, "version", lambda name: timm_version if name == "timm" else "0")
    with pytest.raises(BackendUnavailable) as refused:
        check_openvla_pins(Path("ckpt"))
    print(f"\ntransformers {transformers_version}, timm {timm_version}: {refused.value}")
    message = str(refused.value)
    assert says in message and OPENVLA_PINS in message and "make openvla-venv" in message
    monkeypatch.setattr(transformers, "__version__", "4.40.1")
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.9.16")
    check_openvla_pins(Path("ckpt"))  # OpenVLA's pins pass
