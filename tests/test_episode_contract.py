"""The episode contract on real episodes (marker ``sim``): a durable store that survives SIGKILL
and resumes, shards that merge into the unsharded run, replay with a video, the privileged
boundary, and the perturbation suites' instructions."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.factories import play

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[1]
FAST = ["-k", "libero_goal-t01 or libero_goal-t08", "--suites", "libero_goal", "--modes", "none,cleaned",
        "--init-states", "0,1"]  # 8 short episodes (~80 steps each)


def bench(tmp_path, *args, run_id=None, timeout=600, popen=False):
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-p", "no:cacheprovider", "--reports-dir", str(tmp_path),
           "--plan-cache", str(tmp_path / "plans.sqlite"), *args] + (["--run-id", run_id] if run_id else [])
    if popen:
        return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def records(run_dir: Path) -> dict:
    from bridgelang.core.store import read_records

    return {r.case_id: r for r in read_records(run_dir / "episodes.jsonl")}


def outcomes(recs: dict) -> dict:
    return {k: (r.outcome, r.trajectory_hash) for k, r in recs.items()}


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The uninterrupted, unsharded run of FAST: what the others must equal."""
    tmp = tmp_path_factory.mktemp("whole")
    out = bench(tmp, *FAST, run_id="whole")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    return records(tmp / "whole")


def test_sigkill_loses_at_most_the_episode_in_flight_and_resume_completes_the_run(tmp_path, whole):
    proc = bench(tmp_path, *FAST, run_id="killed", popen=True)
    path = tmp_path / "killed" / "episodes.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and (not path.exists() or len(path.read_text().splitlines()) < 3):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole process group, mid-run
    proc.wait(timeout=60)
    survived = records(tmp_path / "killed")
    assert 3 <= len(survived) < len(whole), f"killed after {len(survived)} of {len(whole)} episodes"
    assert outcomes(survived) == {k: v for k, v in outcomes(whole).items() if k in survived}  # what was written is whole
    resumed = bench(tmp_path, *FAST, "--resume", "killed")
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-2000:]
    assert f"resumed: {len(survived)} cases were already recorded" in resumed.stdout
    final = records(tmp_path / "killed")
    assert len((tmp_path / "killed" / "episodes.jsonl").read_text().splitlines()) == len(whole)  # no case twice
    assert outcomes(final) == outcomes(whole)  # exactly the uninterrupted run's cases, outcomes and hashes
    meta = json.loads((tmp_path / "killed" / "run.json").read_text())
    assert len(meta["resumed"]) == 1


def test_resume_refuses_a_changed_configuration_naming_what_changed(tmp_path, whole):
    out = bench(tmp_path, *FAST, run_id="r")
    assert out.returncode == 0
    again = bench(tmp_path, *FAST, "--resume", "r", "--policy-option", "disabled_skills=place", timeout=120)
    assert again.returncode != 0 and "the configuration changed" in again.stderr
    assert "policy option disabled_skills: [] -> ['place']" in again.stderr
    reuse = bench(tmp_path, *FAST, run_id="r", timeout=120)
    assert reuse.returncode != 0 and "already has records" in reuse.stderr and "--resume r" in reuse.stderr


def test_two_shards_launched_locally_merge_into_the_unsharded_run(tmp_path, whole):
    cmd = [sys.executable, "-m", "bridgelang", "launch", "--executor", "local", "--shards", "2", "--run-id", "sharded",
           "--reports-dir", str(tmp_path), "--", *FAST, "--plan-cache", str(tmp_path / "plans.sqlite")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "2 shards (exit codes [0, 0]) merged" in out.stdout
    parts = [records(tmp_path / f"sharded-shard{i}of2") for i in range(2)]
    assert parts[0] and parts[1] and not parts[0].keys() & parts[1].keys()
    merged = records(tmp_path / "sharded")
    assert outcomes(merged) == outcomes(whole)  # the same cases, outcomes and hashes
    meta = json.loads((tmp_path / "sharded" / "run.json").read_text())
    assert [m["shard"] for m in meta["merged_from"]] == ["0/2", "1/2"]


def test_merge_refuses_mixed_configurations_and_conflicting_outcomes(tmp_path, whole):
    from bridgelang.core.run import RunMeta
    from bridgelang.core.store import append_record, write_meta
    from bridgelang.runner.merge import MergeError, merge_runs

    def run(name, recs, digest="h1"):
        d = tmp_path / name
        write_meta(d, RunMeta(run_id=name, config_hash=digest, run_config={}))
        for r in recs:
            append_record(d / "episodes.jsonl", r)
        return d

    rs = list(whole.values())
    a, b = run("a", rs[:5]), run("b", rs[3:])
    _, n = merge_runs([a, b], tmp_path / "ab")
    assert n == len(rs)  # the overlap (same outcomes) is kept once
    with pytest.raises(MergeError, match="different configurations"):
        merge_runs([a, run("c", rs[:2], digest="h2")], tmp_path / "ac")
    import dataclasses

    flipped = dataclasses.replace(rs[4], success=not rs[4].success)
    with pytest.raises(MergeError, match=f"case {rs[4].case_id} has different outcomes"):
        merge_runs([a, run("d", [flipped])], tmp_path / "ad")


def test_replay_writes_a_video_of_a_failed_case_that_retraces_its_record(tmp_path):
    out = bench(tmp_path, "-k", "libero_spatial-t00-i00-s7-none", "--suites", "libero_spatial", "--modes", "none",
                "--policy", "idle", "--planner", "none", run_id="idle")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    (record,) = records(tmp_path / "idle").values()
    assert not record.succeeded and record.steps == 220  # the idle baseline fails, as it should
    video = tmp_path / "failed.mp4"
    cli = subprocess.run([sys.executable, "-m", "bridgelang", "replay", str(tmp_path / "idle"), record.case_id,
                          "--video", str(video)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert cli.returncode == 0, cli.stdout[-2000:] + cli.stderr[-2000:]
    assert f"replay {record.case_id}: the same episode" in cli.stdout and record.trajectory_hash in cli.stdout
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    assert meta["size"] == (256, 256) and len(frames) == record.steps + 1  # the settled frame and one per step
    assert frames[0].std() > 10  # a picture of the scene, not a blank buffer


NEEDS_BACKEND = {"openvla": {}, "openpi": {}, "vla-eval": {}, "openvla-local": {"path": "a-checkpoint-folder"}}


def test_no_registered_non_privileged_policy_receives_an_object_pose():
    """Over every registered policy: a non-privileged one gets images and proprioception only;
    nothing in its observation (any field, any key) carries an object's pose."""
    from bridgelang.core.observation import Observation
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.suites import get_task
    from bridgelang.policies import POLICIES
    with LiberoEnv(get_task("libero_goal", 8), cameras=True, camera_size=64) as env:
        for name in POLICIES.names():
            policy, seen = POLICIES.build(name, **NEEDS_BACKEND.get(name, {})), []
            # a client of a server or checkpoint gets the observation as any policy does; what it
            # would send on is built from that (its own tests run it against stand-in servers)
            act = (lambda obs: np.array([0, 0, 0, 0, 0, 0, -1.0])) if name in NEEDS_BACKEND else policy.act
            if name in NEEDS_BACKEND:  # no server or checkpoint to reset against
                policy.reset = lambda instruction, seed, suite="": None
            policy.act = lambda obs, act=act: (seen.append(obs), act(obs))[1]
            rec = play(env, policy, task_id=8, instruction="put the bowl on the plate", max_steps=3)
            assert rec.status == "ok" and len(seen) == 3, (name, rec.error)
            poses = [env.scene.pos(o) for o in env.scene.objects] + [env.scene.quat(o) for o in env.scene.objects]
            for obs in seen:
                assert isinstance(obs, Observation)
                if policy.info.privileged:
                    assert obs.scene is not None, name
                    continue
                assert obs.scene is None, name
                values = _leaves(obs)
                assert not any(k.endswith(("_pos", "_quat", "_to_robot0_eef_pos")) and not k.startswith("eef")
                               for k in values), (name, sorted(values))
                for pose in poses:
                    for arr in values.values():
                        flat = np.asarray(arr, dtype=float).ravel()
                        assert not any(np.allclose(flat[i:i + len(pose)], pose, atol=1e-6)
                                       for i in range(0, max(len(flat) - len(pose) + 1, 0))), name


def _leaves(obj, prefix="") -> dict:
    """Every array-like leaf of an observation, named by its path (images are skipped: pixels)."""
    out = {}
    items = vars(obj).items() if hasattr(obj, "__dict__") else obj.items() if isinstance(obj, dict) else []
    for k, v in items:
        name = f"{prefix}{k}"
        if k == "images" or isinstance(v, str) or v is None:
            continue
        if isinstance(v, dict) or hasattr(v, "__dict__"):
            out.update(_leaves(v, name + "."))
        else:
            out[name] = v
    return out


def test_a_perturbation_suite_plays_its_paraphrased_instruction(tmp_path):
    from bridgelang.envs.suites import tasks

    lan, orig = tasks("libero_goal_lan")[8], tasks("libero_goal")[8]
    assert lan.language_source == "bddl" and lan.language != orig.language  # LIBERO's table would give the original
    out = bench(tmp_path, "-k", "libero_goal_lan-t08-i00-s7-none", "--suites", "libero_goal_lan", "--modes", "none",
                run_id="lan")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    (rec,) = records(tmp_path / "lan").values()
    assert rec.instruction == rec.task == lan.language and rec.max_steps == 300  # libero_goal's step limit
