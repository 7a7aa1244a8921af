"""bridgelang as a vla-eval model server (``serve-policy NAME --protocol vla-eval``) and the planner
proxy in front of one (``serve-planner-proxy``), both served by vla-eval's own ``serve_async``
(through its ``api.serve_background``; PyPI ``vla-eval`` 0.8.0), with stand-ins only (no model):

- the stand-in policy ``standin-image`` served, played by bridgelang's own ``--policy vla-eval``
  client on a stand-in env: the hello names a stand-in, and the actions are the stand-in's called
  in-process; the observation mapping inverts both bridgelang's client and vla-eval's own
  ``LIBEROBenchmark.make_obs``; bad observations are vla-eval ``error`` messages and the
  connection goes on; concurrent connections get policies of their own; privileged policies and
  bad input are refused in one line, exit 2;
- with the simulator (``sim``): vla-eval's REAL ``LIBEROBenchmark`` under vla-eval's own
  orchestrator (``vla_eval.api.run``, in-process, no Docker) evaluates the served stand-in on one
  LIBERO episode;
- the proxy in front of vla-eval's own ``PredictModelServer`` wrapping a stand-in
  (``tests/vla_eval_own_server.py``), driven by bridgelang's client: the upstream saw the fused
  instruction (plan from the first frame, by the bench's fusion), the actions came back unchanged,
  the record holds both instructions; a dead upstream mid-episode is the episode's error with the
  reason and the next episode connects again; with the simulator, vla-eval's real
  ``LIBEROBenchmark`` and orchestrator play an episode through the proxy in front of the served
  stand-in;
- the two commands as processes, chained (client -> ``serve-planner-proxy`` -> ``serve-policy``).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import pytest
from vla_eval.api import serve_background
from vla_eval.protocol.messages import MessageType

from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import result_from_text
from bridgelang.policies import POLICIES
from bridgelang.policies.standin import vla_eval_model_chunk
from bridgelang.policies.vla_eval.hello import LIBERO_ACTION_SPEC, Terms
from bridgelang.policies.vla_eval.wire import Connection, ServerError, libero_gripper, libero_observation
from bridgelang.serve.vla_eval_proxy import planner_proxy
from bridgelang.serve.vla_eval_server import OBSERVATION_PARAMS, bridgelang_observation, check_servable, policy_server
from bridgelang.text.clean import clean_plan
from bridgelang.text.fuse import fuse
from bridgelang.text.plan import parse_strict
from tests.factories import play
from tests.fakes import FakeCameraEnv
from tests.standin_servers import answering_process, free_port
from tests.test_cli import bridgelang
from tests.test_vla_clients import client
from tests.test_vla_eval_client import FULL, ROOT, TheirLibero, raw_of, server_process, turned_observations
from tests.vla_eval_own_server import StandinVlaEvalServer, serve_in_thread

FAST = dict(timeout_s="5", retries="1", backoff_s="0.05")
SENT = Terms(send_wrist_image=True, send_state=True, quat_no_antipodal=True)  # what the hello asks for


def standin_server():
    return policy_server(POLICIES.build("standin-image"), lambda: POLICIES.build("standin-image"))


def played(env, steps: int) -> np.ndarray:
    """The policy's actions: the last ``steps`` the env was stepped with (the settle steps come first)."""
    return np.array(env.actions[-steps:])


# ---- serve-policy --protocol vla-eval ---------------------------------------------------------

def test_the_hello_is_vla_evals_and_names_the_stand_in_as_one():
    server = standin_server()
    with serve_background(server) as handle:
        remote = client("vla-eval", host=handle.url)
        remote.health()  # vla-eval's GET /health, then the handshake
        remote.close()
    assert remote.hello["model_server"] == "StandinBridgelangPolicyServer" and remote.hello["protocol_version"] == 1
    assert remote.hello["observation_params"] == OBSERVATION_PARAMS
    assert remote.hello["action_spec"] == {k: v.to_dict() for k, v in LIBERO_ACTION_SPEC.items()}
    assert (remote.terms.send_wrist_image, remote.terms.send_state, remote.terms.quat_no_antipodal) == (True,) * 3
    assert remote.info.kind == "stand-in" and remote.terms.dropped == {}
    idle = policy_server(POLICIES.build("idle"))  # not a stand-in: not named one
    with serve_background(idle) as handle:
        other = client("vla-eval", host=handle.url)
        other.health()
        other.close()
    assert other.hello["model_server"] == "BridgelangPolicyServer" and other.info.kind == "vla"


def test_an_episode_through_bridgelangs_client_plays_the_stand_ins_own_actions():
    local_env, remote_env, steps = FakeCameraEnv(), FakeCameraEnv(), 8
    local = play(local_env, POLICIES.build("standin-image"), max_steps=steps)
    server = standin_server()
    with serve_background(server) as handle:
        remote = client("vla-eval", host=handle.url, **FAST)
        remote.health()
        episode = play(remote_env, remote, max_steps=steps)
        remote.close()
    assert local.status == episode.status == "ok" and episode.steps == steps and remote.info.kind == "stand-in"
    want = np.array([libero_gripper(a.astype(np.float32)) for a in played(local_env, steps)])  # float32 on the wire
    got = played(remote_env, steps)
    assert np.array_equal(got, want) and len(np.unique(got[:, 0])) > 1  # the actions move with the frames
    # the seed the policy was reset with (the case's scene seed), sent in the task as vla-eval forwards a task's scalars
    assert server.episodes == [{"instruction": episode.instruction, "seed": episode.scene_seed, "suite": episode.suite}]
    assert episode.instruction and episode.suite


def test_the_observation_mapping_inverts_bridgelangs_client_and_vla_evals_make_obs():
    theirs, antipodal = TheirLibero(OBSERVATION_PARAMS), TheirLibero(FULL)
    for obs in turned_observations(12):
        for sent in (libero_observation(obs, SENT), theirs.observation(raw_of(obs), obs.instruction)):
            back = bridgelang_observation(sent)
            assert back.instruction == obs.instruction and sorted(back.images) == sorted(obs.images)
            assert all(np.array_equal(back.images[c], obs.images[c]) for c in obs.images)
            assert np.array_equal(back.eef_pos, obs.eef_pos) and np.array_equal(back.gripper_qpos, obs.gripper_qpos)
            assert np.allclose(back.eef_quat, obs.eef_quat, atol=1e-6), back.eef_quat  # w of either sign
            assert np.allclose(back.state(), obs.state(), atol=1e-5)
        flipped = bridgelang_observation(antipodal.observation(raw_of(obs), obs.instruction))  # vla-eval's default
        assert flipped.eef_quat[3] >= 0 and np.allclose(flipped.eef_quat, np.sign(obs.eef_quat[3]) * obs.eef_quat,
                                                        atol=1e-6)  # the same rotation


def test_a_bad_observation_is_vla_evals_error_message_and_the_connection_goes_on():
    server = standin_server()
    good = libero_observation(FakeCameraEnv().observation("open the drawer", privileged=False), SENT)
    with serve_background(server) as handle:
        conn = Connection(handle.url, 10)
        with pytest.raises(ServerError, match="observation_failed: RuntimeError: an observation outside an episode"):
            conn.act(good)
        conn.send(MessageType.EPISODE_START, {"task": {"name": "open the drawer", "suite": "libero_goal"}})
        with pytest.raises(ServerError, match=r"observation_failed: ValueError: the observation has no 'states'"):
            conn.act({k: v for k, v in good.items() if k != "states"})
        with pytest.raises(ServerError, match=r"images.agentview is \(4, 4\) float64; expected an HxWx3 uint8"):
            conn.act({**good, "images": {"agentview": np.zeros((4, 4))}})
        answer = conn.act(good)
        conn.close()
    assert answer["actions"].shape == (7,) and answer["actions"].dtype == np.float32


def test_concurrent_connections_play_on_policies_of_their_own():
    server = standin_server()
    obs = libero_observation(FakeCameraEnv().observation("x", privileged=False), SENT)
    with serve_background(server) as handle:
        a, b = Connection(handle.url, 10), Connection(handle.url, 10)
        a.send(MessageType.EPISODE_START, {"task": {"name": "open the drawer", "suite": "libero_goal"}})
        b.send(MessageType.EPISODE_START, {"task": {"name": "turn on the stove", "suite": "libero_goal"}})
        first, second = a.act(obs), b.act(obs)
        a.send(MessageType.EPISODE_END, {})
        a.close()
        b.close()
    assert server.built == 2  # the second connection's episode got a policy of its own
    assert not np.array_equal(first["actions"], second["actions"])  # each played its own instruction


@pytest.mark.parametrize("name", ["scripted", "learned-state"])
def test_privileged_policies_are_refused_naming_why(name):
    info = POLICIES.factory(name).info
    with pytest.raises(ValueError, match=f"policy '{name}' cannot be served over vla-eval: it reads the simulator's "
                                         "privileged scene"):
        check_servable(info)


@pytest.mark.parametrize("args, message", [
    (["serve-policy", "scripted", "--protocol", "vla-eval"], "policy 'scripted' cannot be served over vla-eval"),
    (["serve-policy", "standin-imag", "--protocol", "vla-eval"], "unknown policy 'standin-imag'"),
    (["serve-planner-proxy", "--planner", "scene", "--upstream", "ws://127.0.0.1:9"],
     "planner 'scene' cannot plan behind a vla-eval benchmark: it reads the simulator's privileged scene"),
    (["serve-planner-proxy", "--planner", "none", "--upstream", "ws://127.0.0.1:9"],
     "mode 'cleaned' fuses a plan, and planner 'none' makes none"),
    (["serve-planner-proxy", "--planner", "none", "--mode", "none", "--upstream", "http://127.0.0.1:9"],
     "--upstream 'http://127.0.0.1:9': expected ws://HOST:PORT"),
    (["serve-planner-proxy", "--planner", "none", "--mode", "none", "--upstream", "ws://127.0.0.1:{port}"],
     "--upstream 'ws://127.0.0.1:{port}': no vla-eval model server answers there"),
], ids=["privileged-policy", "unknown-policy", "privileged-planner", "planless-planner", "not-ws", "dead-upstream"])
def test_bad_input_is_one_line_and_exit_status_2(args, message):
    port = str(free_port())
    out = bridgelang(*[a.replace("{port}", port) for a in args])
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.startswith("bridgelang: error: ") and message.replace("{port}", port) in out.stderr
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1


@pytest.mark.sim
def test_vla_evals_own_libero_benchmark_and_orchestrator_evaluate_the_served_stand_in(tmp_path):
    """vla-eval's REAL ``LIBEROBenchmark`` (LIBERO and robosuite in this venv, rendered with EGL as
    its module sets; the variables it sets are put back after) under vla-eval's own orchestrator
    (``vla_eval.api.run``: in-process, not in Docker, nothing saved) evaluates the served stand-in
    on one episode of libero_goal's first task, 6 steps; every answer is the stand-in's own on the
    observation it was given, and that observation is the real one (both cameras, the state)."""
    from vla_eval.api import run

    policy, asked = POLICIES.build("standin-image"), []
    own = policy.act

    def act(obs):
        asked.append((obs, own(obs)))
        return asked[-1][1]

    policy.act = act
    server = policy_server(policy)
    config = {"server": {"timeout": 60}, "output_dir": str(tmp_path),
              "benchmarks": [{"benchmark": "vla_eval.benchmarks.libero.benchmark:LIBEROBenchmark",
                              "params": {"suite": "libero_goal", "seed": 7}, "max_tasks": 1, "episodes_per_task": 1,
                              "max_steps": 6}]}
    saved = {k: os.environ.get(k) for k in ("EGL_PLATFORM", "PYOPENGL_PLATFORM")}
    try:
        with serve_background(server) as handle:
            results = run(config, server_url=handle.url, docker=False, no_save=True)
    finally:
        for key, value in saved.items():
            os.environ.pop(key, None) if value is None else os.environ.__setitem__(key, value)
    (result,) = results
    assert result["num_errors"] == 0 and result["server_info"]["model_server"] == "StandinBridgelangPolicyServer"
    (task,) = result["tasks"]
    assert task["task"] == "open the middle drawer of the cabinet"
    (episode,) = task["episodes"]
    assert episode["steps"] == 6 and "failure_reason" not in episode, episode
    assert server.episodes == [{"instruction": task["task"], "seed": 7, "suite": "libero_goal"}]
    assert len(asked) == 6
    fresh = POLICIES.build("standin-image")
    fresh.reset(task["task"], 7, suite="libero_goal")
    for obs, answered in asked:
        assert sorted(obs.images) == ["agentview", "robot0_eye_in_hand"] and obs.instruction == task["task"]
        assert all(f.shape == (256, 256, 3) and f.dtype == np.uint8 for f in obs.images.values())
        assert np.isclose(np.linalg.norm(obs.eef_quat), 1.0) and obs.eef_pos[2] > 0.5  # a real hand above the table
        assert np.array_equal(answered, fresh.act(obs))
    assert len({a.tobytes() for _, a in asked}) > 1  # the frames changed what it answered


# ---- serve-planner-proxy ----------------------------------------------------------------------------

PLAN = ("<objects> black_bowl:black:1 plate:gray:1 </objects> <relations> black_bowl:near:plate </relations> "
        "<subgoals> 1:grasp black_bowl 2:place black_bowl on plate </subgoals>")


class StandinFramePlanner:
    """A stand-in planner (not a model) that plans from the frame alone and keeps what it was given."""

    info = PlannerInfo("standin-frame", "stand-in", needs_image=True, description="a stand-in for tests")
    config_hash = "standin-frame"

    def __init__(self):
        self.seen = []

    def plan(self, image, task, scene=None):
        self.seen.append((np.array(image, copy=True), task, scene))
        return result_from_text(PLAN, planner_id="standin-frame", config_hash=self.config_hash, latency_s=0.0)


def test_the_proxy_plans_from_the_first_frame_forwards_the_fused_instruction_and_records_both(tmp_path):
    upstream, planner, env, steps = StandinVlaEvalServer(FULL), StandinFramePlanner(), FakeCameraEnv(), 6
    record = tmp_path / "proxy.jsonl"
    with serve_in_thread(upstream) as port:
        proxy = planner_proxy(planner, "cleaned", f"ws://127.0.0.1:{port}", record=record, timeout_s=5, retries=1)
        with serve_background(proxy) as handle:
            remote = client("vla-eval", host=handle.url, **FAST)
            remote.health()
            episode = play(env, remote, max_steps=steps)
            remote.close()
            # the episode_end goes through the proxy on its own time: stopping the proxy first would
            # end the upstream's episode with vla-eval's empty disconnect result instead
            for _ in range(100):
                if upstream.ends:
                    break
                time.sleep(0.05)
    told = episode.instruction
    plan = parse_strict(PLAN)
    fused = fuse(told, "cleaned", plan, clean_plan(plan))
    assert episode.status == "ok" and episode.steps == steps and fused != told and told in fused
    assert remote.hello["model_server"] == "StandinBridgelangPlannerProxy"  # in front of a stand-in
    assert remote.hello["observation_params"] == FULL  # the upstream's, so the benchmark sends what it asked for
    assert upstream.starts == [{"task": {"name": fused, "suite": episode.suite, "seed": episode.scene_seed}}]
    assert len(upstream.received) == steps and all(o["task_description"] == fused for o in upstream.received)
    assert len(planner.seen) == 1 and planner.seen[0][1] == told and planner.seen[0][2] is None
    assert np.array_equal(planner.seen[0][0], upstream.received[0]["images"]["agentview"])  # the first frame
    want = np.array([libero_gripper(vla_eval_model_chunk(o)[0].astype(np.float32)) for o in upstream.received])
    assert np.array_equal(played(env, steps), want)  # the upstream's actions, unchanged
    assert upstream.ends == [{"steps": steps}]
    lines = [json.loads(line) for line in record.read_text().splitlines()]
    assert len(lines) == 1 and lines[0] == json.loads(json.dumps(proxy.records[0], default=str))
    line = lines[0]
    assert (line["original_instruction"], line["fused_instruction"], line["mode"]) == (told, fused, "cleaned")
    assert line["plan_status"] == "ok" and line["plan_raw"] == PLAN and line["plan_cleaned"] == clean_plan(plan)
    assert line["plan_fallback"] is False and line["upstream_server"] == "StandinVlaEvalServer"
    assert line["upstream_episode_start"]["task"]["name"] == fused


def test_a_dead_upstream_mid_episode_is_the_episodes_error_and_the_next_episode_connects_again(tmp_path):
    port = free_port()
    with server_process(port, FULL, "die", "3") as proc:
        proxy = planner_proxy(StandinFramePlanner(), "none", f"ws://127.0.0.1:{port}", timeout_s=5, retries=1)
        handle = serve_background(proxy)
        remote = client("vla-eval", host=handle.url, **FAST)
        first = play(FakeCameraEnv(), remote, max_steps=8)
        assert proc.wait(timeout=10) == 3
    try:
        down = play(FakeCameraEnv(), remote, max_steps=8)  # nothing upstream: the episode's error, the proxy lives
        with server_process(port, FULL):  # the upstream, started again
            second = play(FakeCameraEnv(), remote, max_steps=8)
        remote.close()
    finally:
        handle.close()
    assert first.status == "error" and first.steps == 3, first
    assert f"the upstream ws://127.0.0.1:{port} failed mid-episode: ConnectionClosed" in first.error, first.error
    assert down.status == "error" and down.steps == 0
    assert f"the upstream ws://127.0.0.1:{port} could not start the episode: ConnectionError" in down.error, down.error
    assert second.status == "ok" and second.steps == 8 and second.error is None
    assert [r["fused_instruction"] for r in proxy.records] == [first.instruction, second.instruction]  # mode none



def command(*args: str, port: int):
    """``bridgelang ARGS`` as a process, once vla-eval's ``GET /health`` answers on ``port``."""
    return answering_process([sys.executable, "-m", "bridgelang", *args], f"http://127.0.0.1:{port}/health",
                             what=f"bridgelang {' '.join(args)}", seconds=60, stop="terminate", cwd=ROOT)


def test_the_commands_chain_client_proxy_and_served_policy(tmp_path):
    """The two commands as processes: bridgelang's client -> ``serve-planner-proxy`` (planner none,
    mode blank: the upstream is told the empty instruction) -> ``serve-policy standin-image
    --protocol vla-eval``; the actions are the stand-in's, told the empty instruction, in-process."""
    policy_port, proxy_port, record, steps = free_port(), free_port(), tmp_path / "proxy.jsonl", 5
    with command("serve-policy", "standin-image", "--protocol", "vla-eval", "--port", str(policy_port),
                 port=policy_port) as served:
        with command("serve-planner-proxy", "--upstream", f"ws://127.0.0.1:{policy_port}", "--planner", "none",
                     "--mode", "blank", "--port", str(proxy_port), "--record", str(record), port=proxy_port) as proxy:
            remote, env = client("vla-eval", port=proxy_port, **FAST), FakeCameraEnv()
            remote.health()
            episode = play(env, remote, max_steps=steps)
            remote.close()
            proxy.terminate()
            said = proxy.communicate(timeout=10)[0]
        served.terminate()
        said += served.communicate(timeout=10)[0]
    assert episode.status == "ok" and episode.steps == steps and remote.info.kind == "stand-in"
    assert remote.hello["model_server"] == "StandinBridgelangPlannerProxy"
    assert "serving policy standin-image (stand-in) as a vla-eval model server (StandinBridgelangPolicyServer)" in said
    assert "serving planner none (mode blank)" in said
    local_env = FakeCameraEnv()
    play(local_env, POLICIES.build("standin-image"), max_steps=steps, instruction="")
    want = np.array([libero_gripper(a.astype(np.float32)) for a in played(local_env, steps)])
    assert np.array_equal(played(env, steps), want)
    (line,) = [json.loads(x) for x in record.read_text().splitlines()]
    assert (line["original_instruction"], line["fused_instruction"]) == (episode.instruction, "")
    assert line["upstream_server"] == "StandinBridgelangPolicyServer" and line["plan_status"] is None


@pytest.mark.sim
def test_vla_evals_own_libero_benchmark_asks_the_bridgelang_question_through_the_proxy(tmp_path):
    """vla-eval's REAL ``LIBEROBenchmark`` under its own orchestrator (``vla_eval.api.run``,
    in-process) plays one 4-step libero_goal episode through the proxy (a stand-in planner, mode
    cleaned) in front of the served stand-in policy: the policy was reset with the fused instruction
    and told it at every step, the planner planned once from the benchmark's first frame; in front of a
    stand-in the proxy names itself one."""
    from vla_eval.api import run

    planner, policy = StandinFramePlanner(), POLICIES.build("standin-image")
    told = []
    own = policy.act

    def act(obs):
        told.append(obs.instruction)
        return own(obs)

    policy.act = act
    config = {"server": {"timeout": 60}, "output_dir": str(tmp_path),
              "benchmarks": [{"benchmark": "vla_eval.benchmarks.libero.benchmark:LIBEROBenchmark",
                              "params": {"suite": "libero_goal", "seed": 7}, "max_tasks": 1, "episodes_per_task": 1,
                              "max_steps": 4}]}
    saved = {k: os.environ.get(k) for k in ("EGL_PLATFORM", "PYOPENGL_PLATFORM")}
    server = policy_server(policy)
    try:
        with serve_background(server) as upstream:
            proxy = planner_proxy(planner, "cleaned", upstream.url, record=tmp_path / "proxy.jsonl", timeout_s=30)
            with serve_background(proxy) as handle:
                (result,) = run(config, server_url=handle.url, docker=False, no_save=True)
    finally:
        for key, value in saved.items():
            os.environ.pop(key, None) if value is None else os.environ.__setitem__(key, value)
    task = "open the middle drawer of the cabinet"
    plan = parse_strict(PLAN)
    fused = fuse(task, "cleaned", plan, clean_plan(plan))
    assert result["num_errors"] == 0 and result["server_info"]["model_server"] == "StandinBridgelangPlannerProxy"
    assert result["tasks"][0]["episodes"][0]["steps"] == 4
    assert server.episodes == [{"instruction": fused, "seed": 7, "suite": "libero_goal"}] and told == [fused] * 4
    assert len(planner.seen) == 1 and planner.seen[0][1] == task and planner.seen[0][0].shape == (256, 256, 3)
    (line,) = proxy.records
    assert (line["original_instruction"], line["fused_instruction"]) == (task, fused)
    assert line["task"]["episode_idx"] == 0 and line["task"]["suite"] == "libero_goal"
