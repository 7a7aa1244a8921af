"""Shared test factories: records, recorded runs, episodes on stand-in envs, a Bridge-CoT tree, a
stand-in teacher, and a real loopback ``serve-planner``. Test modules import these from here,
never from each other. Every stand-in is named as such; none contains a model or a simulator.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from bridgelang.analysis.gate import gate_run, save_gate
from bridgelang.core.record import EpisodeRecord
from bridgelang.cot.build import BuildConfig, Builder
from bridgelang.cot.readers import BridgeRawReader
from bridgelang.envs.protocol import get_protocol
from bridgelang.planners import PlannerInfo
from bridgelang.planners.cache import PlanCache
from bridgelang.planners.result import config_hash, result_from_text
from bridgelang.policies.learned.dataset import DatasetWriter, Episode
from bridgelang.policies.learned.features import STATE_DIM, TOKEN_DIM
from bridgelang.runner.config import RunConfig
from bridgelang.runner.rollout import run_episode
from bridgelang.runner.session import fields_of
from tests.standin_servers import free_port


# -- records and runs ----------------------------------------------------------------------------
def record(**kw) -> EpisodeRecord:
    """An episode record with every field a table needs; keywords override."""
    base = dict(run_id="r", suite="libero_goal", task_id=0, task="t", init_state=0, seed=7, mode="none",
                policy="scripted", policy_kind="reference", planner="none", planner_kind="none",
                instruction="t", protocol="openvla", max_steps=300)
    base.update(kw)
    return EpisodeRecord(**base)


CONFIG = {"suites": ["libero_goal"], "modes": ["none", "cleaned"], "init_states": list(range(10)), "seeds": [7],
          "policy": "scripted", "planner": "scene", "protocol": "openvla", "planner_options": {}, "policy_options": {}}


def run_config(config=CONFIG) -> RunConfig:
    return RunConfig.from_record(config)


def write_run(root: Path, run_id: str, outcome, config=CONFIG, tasks=range(10), inits=range(10), status=lambda *k: "ok",
              seed: int = 7):
    """A run directory like `pytest bench` writes: outcome(task, init, mode) -> success."""
    run = root / run_id
    run.mkdir(parents=True)
    rc = run_config(config)
    (run / "run.json").write_text(json.dumps({"run_id": run_id, "commit": "abc1234", "config": config, "versions": {},
                                              "run_config": rc.as_record(), "config_hash": rc.hash}))
    lines = []
    for t in tasks:
        for i in inits:
            for mode in config["modes"]:
                st = status(t, i, mode)
                lines.append(record(run_id=run_id, task_id=t, init_state=i, seed=seed, mode=mode,
                                    success=outcome(t, i, mode) and st == "ok", status=st, steps=100, planner="scene").to_json())
    (run / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return run


FLIPPED_VIDEO = "libero_goal-t00-i00-s7-cleaned"  # the one flipped case of gated_runs' `flips` with a replay video


def gated_runs(root: Path) -> list[Path]:
    """Two stand-in runs, each gated (gate.json) against a stand-in baseline, to be reported together:
    ``flips`` (none and cleaned; 21 episodes flipped against its baseline, FLIPPED_VIDEO with a video)
    and ``replay-s8`` (none under seed 8, the noise floor's replay; nothing flipped)."""
    baselines, s8 = root / "gate-baselines", {**CONFIG, "modes": ["none"], "seeds": [8]}
    def usual(t, i, m):
        return t != 3
    gate_run(write_run(root / "bases", "base", usual), baselines)  # no baseline yet: these write them
    gate_run(write_run(root / "bases", "base-s8", usual, config=s8, seed=8), baselines)
    def flipped(t, i, m):
        return usual(t, i, m) != ((m == "cleaned" and t in (0, 1)) or (m == "none" and (t, i) == (3, 0)))
    flips = write_run(root, "flips", flipped)
    (flips / "videos.jsonl").write_text(json.dumps({"case_id": FLIPPED_VIDEO, "video": f"videos/{FLIPPED_VIDEO}.mp4"}) + "\n")
    replay = write_run(root, "replay-s8", usual, config=s8, seed=8)
    for run in (flips, replay):
        save_gate(gate_run(run, baselines), run)
    return [flips, replay]


def play(env, policy, *, max_steps: int, protocol=None, instruct=None, on_step=None, planner_backend=None,
         sequencing=None, **case) -> EpisodeRecord:
    """One episode through the runner's loop on ``env``, as a record: ``case`` names its fields
    (``instruction`` is what the policy is told when nothing instructs it); a sequenced arm's
    ``mode`` needs the ``planner_backend`` and the ``sequencing`` options."""
    rec = record(max_steps=max_steps, **case)
    told = case.get("instruction", rec.task)
    instruction, outcome = run_episode(env, policy, rec.case, told, max_steps, protocol or get_protocol("openvla"),
                                       instruct, on_step, planner=planner_backend, sequencing=sequencing)
    return dataclasses.replace(rec, **fields_of(instruction), **fields_of(outcome))


def write_demo_set(root, n_episodes, task, extra=None, frames=6, *, suite="libero_goal", task_id=0, plan=None):
    """A stand-in demonstration data set (random states, tokens and actions; no simulator) in the
    learned-state policy's layout; ``plan`` is recorded as the scene planner's plan of every scene."""
    writer = DatasetWriter(root)
    rng = np.random.default_rng(len(str(root)))
    for e in range(n_episodes):
        meta = {**({"plan": plan} if plan else {}), **dict(extra or {})}
        ep = Episode(suite, task_id, task, 100 + e, 0.0, ["plate", "bowl"], np.zeros(5), extra=meta)
        for _ in range(frames):
            ep.add(rng.normal(size=STATE_DIM), rng.normal(size=(2, TOKEN_DIM)), rng.uniform(-1, 1, 7), np.zeros(7))
        writer.write(ep)
    writer.close({"kind": "test set", "totals": {"kept": n_episodes}})


# -- Bridge-CoT ------------------------------------------------------------------------------------
GOOD = ("<objects> black_bowl:black:1 plate:white:1 </objects> <relations> black_bowl:near:plate </relations> "
        "<subgoals> 1:grasp black_bowl 2:place black_bowl on plate </subgoals>")
TASKS = ["put the bowl on the plate", "open the drawer", "wipe the table", "move the pot to the left"]


class _Bomb:
    """Unpickling this writes a marker: the reader must never unpickle BridgeData's .pkl files."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "unpickled"))


def make_tree(root: Path, n: int = 14, frames: int = 5) -> Path:
    """A small tree in BridgeData V2's raw layout, with an empty instruction and a poisoned pickle."""
    from PIL import Image

    rng = np.random.default_rng(0)
    for i in range(n):
        traj = root / "toykitchen1" / f"task{i % 3}" / "2023-01-01" / "raw" / "traj_group0" / f"traj{i}"
        for cam in ("images0", "images1"):
            (traj / cam).mkdir(parents=True)
            for k in range(frames):
                Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(traj / cam / f"im_{k}.jpg")
        task = "" if i == 3 else TASKS[i % len(TASKS)]
        (traj / "lang.txt").write_text(f"{task}\nconfidence: 1\n")
        (traj / "obs_dict.pkl").write_bytes(pickle.dumps(_Bomb(root / "UNPICKLED")))
    return root


class StandinTeacher:
    """A stand-in teacher (not a model): a valid plan for most tasks, and the failures a real
    teacher makes for the others, so every drop path is exercised."""

    info = PlannerInfo("standin-teacher", "standin", needs_image=True, description="stand-in teacher for tests")
    config_hash = config_hash({"planner": "standin-teacher"})

    def __init__(self, delay_s: float = 0.0):
        self.delay_s, self.calls = delay_s, 0

    def plan(self, image, task, scene=None):
        self.calls += 1
        time.sleep(self.delay_s)
        text = {"open the drawer": GOOD.replace("</objects>", ""),  # structure: a tag missing
                "wipe the table": GOOD.replace("2:place black_bowl on plate", "2:place sponge_blue on plate"),  # QC
                "move the pot to the left": "I cannot see a pot."}.get(task, GOOD)  # degenerate
        assert image is not None and image.shape == (24, 32, 3)
        return result_from_text(text, planner_id=self.info.name, config_hash=self.config_hash, latency_s=0.0)


def build_dataset(tree, out, teacher=None, **kw):
    """``dataset build`` of a BridgeData raw tree with a teacher (the stand-in by default)."""
    teacher = PlanCache(teacher or StandinTeacher(), Path(out) / "teacher_cache.sqlite")
    return Builder(BridgeRawReader(tree), teacher, out, BuildConfig(seed=0), **kw).run()


# -- a real serve-planner on loopback ------------------------------------------------------------
def start_server(tiny_model, *extra: str, wait: bool = True):
    """A real loopback ``bridgelang serve-planner`` with the hf planner on the tiny stand-in
    model: (process, base URL)."""
    port = free_port()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bridgelang.cli", "serve-planner", "--planner", "hf", "--planner-option",
         f"model_path={tiny_model}", "--planner-option", "max_new_tokens=48", "--port", str(port), "--model-name", "tiny",
         *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    for _ in range(480):
        try:
            with urllib.request.urlopen(f"{url}/health" if wait else f"{url}/v1/models", timeout=1) as r:
                if not wait or json.loads(r.read())["status"] == "ok":
                    return proc, f"{url}/v1"
        except OSError:  # not listening yet, or 503 while the model loads
            if proc.poll() is not None:
                pytest.fail(f"serve-planner exited: {proc.stdout.read()}")
            time.sleep(0.25)
    proc.kill()
    pytest.fail("serve-planner did not answer in 120 s")


def stop_server(proc) -> None:
    proc.terminate()
    proc.wait(timeout=20)
