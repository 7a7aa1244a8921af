"""OpenVLA's own code (``--third-party DIR``/openvla: ``prismatic_hf`` and ``vla-scripts/deploy.py``,
unmodified) on a tiny checkpoint of its real classes with random weights, built offline by
``tests/openvla_tiny_checkpoint.py`` into a tmp dir.

That code runs only under OpenVLA's pins (transformers 4.40.1), so it runs in the OpenVLA venv
(``make openvla-venv``: ``.venv-openvla``), started here as a subprocess (``tests/openvla_venv_run.py``);
this process, the main venv (transformers 5), is the client. A missing ``.venv-openvla`` fails
these tests, naming the command that builds it.

- ``openvla-local`` loads the checkpoint in the OpenVLA venv and plays a LIBERO episode, camera on;
  its record is a stand-in's, and the policy says real code, random weights (``sim``);
- ``bridgelang serve-policy openvla-local`` there, ``--policy openvla`` here: an episode through ``/act`` (``sim``);
- OpenVLA's ``deploy.py`` there (sdpa instead of its flash-attention default), ``--policy openvla``
  here: an episode through ``/act`` (``sim``);
- eager attention: OpenVLA's ``predict_action`` crashes on it (the mask it does not extend);
  ``openvla-local`` gives eager the ids and mask extended together, and the same actions as sdpa;
- deploy.py's prompt, the v01 one included, is ``openvla-local``'s;
- in the main venv, ``openvla-local`` refuses the checkpoint before loading, naming the pins.
"""

from __future__ import annotations

import json
import os
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from bridgelang.core.errors import BackendUnavailable
from tests.standin_servers import answering_process, free_port

pytestmark = pytest.mark.third_party

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / ".venv-openvla" / "bin" / "python"
RUN = ROOT / "tests" / "openvla_venv_run.py"
CASE_STEPS = 6


def venv_env() -> dict:
    """The OpenVLA venv runs this checkout's bridgelang, one BLAS thread, headless."""
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl",
            "TOKENIZERS_PARALLELISM": "false", "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}


def in_venv(*args: str, timeout: float = 600) -> dict:
    out = subprocess.run([str(VENV_PYTHON), *args], env=venv_env(), capture_output=True, text=True, timeout=timeout,
                         cwd=ROOT)
    if out.returncode != 0:
        pytest.fail(f"{' '.join(args[:2])} failed in .venv-openvla (rc {out.returncode}):\n{out.stderr[-4000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def openvla_venv() -> Path:
    if not VENV_PYTHON.exists():
        pytest.fail(f"{VENV_PYTHON} is missing: the tests of OpenVLA's own code run in its venv; build it with "
                    "`make openvla-venv` (OpenVLA's pins: transformers 4.40.1, tokenizers 0.19.1, timm 0.9.16)")
    return VENV_PYTHON


@pytest.fixture(scope="session")
def tiny_checkpoint(openvla_venv, third_party, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("openvla-real-code")
    done = subprocess.run([str(openvla_venv), str(ROOT / "tests" / "openvla_tiny_checkpoint.py"), str(third_party),
                           str(out)], env=venv_env(), capture_output=True, text=True, timeout=600, cwd=ROOT)
    if done.returncode != 0:
        pytest.fail(f"building the tiny OpenVLA checkpoint failed:\n{done.stderr[-4000:]}")
    return Path(done.stdout.strip().splitlines()[-1])


def start(args: list[str], url: str):
    """A server in the OpenVLA venv, once ``url`` answers (any HTTP status)."""
    return answering_process([str(VENV_PYTHON), *args], url, what=" ".join(args[:3]), seconds=240, stop="terminate",
                             env=venv_env(), cwd=ROOT)


def client_episode(options: dict, tmp_path: Path):
    """``--policy openvla`` (this venv) plays the case the in-venv episode plays."""
    import dataclasses

    from bridgelang.core.case import Case
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession

    session = BenchSession(RunConfig(policy="openvla", planner="none", policy_options=options), "client", tmp_path)
    max_steps = {k: CASE_STEPS for k in session.protocol.max_steps}
    session.protocol = dataclasses.replace(session.protocol, max_steps=max_steps)
    try:
        return session.run(Case.parse("libero_goal-t00-i00-s7-none")), session.policy.info
    finally:
        session.close()


@pytest.mark.sim
def test_openvla_local_plays_a_libero_episode_on_openvlas_own_code(tiny_checkpoint, tmp_path):
    out = in_venv(str(RUN), "episode", str(tiny_checkpoint), str(tmp_path), str(CASE_STEPS))
    record = out["record"]
    assert record["status"] in ("ok", "failure") and record["error"] is None, record
    assert record["steps"] == CASE_STEPS and record["policy"] == "openvla-local"
    assert record["policy_kind"] == "stand-in" == out["kind"]
    assert "OpenVLA's own model code" in out["description"] and "random weights" in out["description"]
    assert (tmp_path / "openvla-own-code" / "videos" / f"{record['case_id']}.mp4").stat().st_size > 1000


@pytest.mark.sim
def test_serve_policy_openvla_local_in_the_openvla_venv_plays_through_act(tiny_checkpoint, tmp_path):
    port = free_port()
    with start(["-m", "bridgelang.cli", "serve-policy", "openvla-local", "--path", str(tiny_checkpoint),
                "--trust-remote-code", "--policy-option", "dtype=float32", "--policy-option", "device=cpu",
                "--port", str(port)], f"http://127.0.0.1:{port}/health"):
        health = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=5).read())
        record, info = client_episode({"url": f"http://127.0.0.1:{port}"}, tmp_path)
    assert health["policy"] == "openvla-local" and health["kind"] == "stand-in"
    assert health["model"]["path"] == "openvla-tiny-random-weights"
    assert record.error is None and record.steps == CASE_STEPS and record.policy == "openvla"
    assert record.policy_kind == "stand-in" and "'openvla-local', a stand-in" in info.description


@pytest.mark.sim
def test_openvlas_own_deploy_py_serves_the_openvla_client_an_episode(third_party, tiny_checkpoint, tmp_path):
    port = free_port()
    with start([str(RUN), "deploy", str(third_party), str(tiny_checkpoint), str(port)], f"http://127.0.0.1:{port}/"):
        record, info = client_episode({"url": f"http://127.0.0.1:{port}", "model": "openvla-tiny-random-weights"},
                                      tmp_path)
    assert record.error is None and record.steps == CASE_STEPS and record.policy == "openvla"
    assert record.policy_kind == "vla"  # deploy.py says nothing of what it hosts: `model=` names it in the hash


def test_eager_attention_crashes_openvlas_call_but_not_openvla_local(tiny_checkpoint):
    out = in_venv(str(RUN), "eager", str(tiny_checkpoint))
    assert "must match the size of tensor b" in out.get("openvla_eager_error", ""), out  # OpenVLA's own bug
    assert out["eager"] == out["sdpa"] == out["openvla_sdpa"]  # the same actions as OpenVLA's call under sdpa
    assert out["eager"][0] != out["eager"][1]


def test_openvla_local_prompts_as_deploy_py_does_v01_included(openvla_venv, third_party):
    out = in_venv(str(RUN), "prompts", str(third_party), timeout=300)
    for path, both in out.items():
        assert both["deploy"] == both["ours"], path
    assert out["/ckpts/openvla-v01-7b"]["ours"].startswith("A chat between a curious user")
    assert out["/ckpts/openvla-7b-finetuned-libero-goal"]["ours"] == (
        "In: What action should the robot take to open the top drawer?\nOut:")


def test_the_main_venvs_transformers_is_refused_before_loading_naming_the_pins(tiny_checkpoint):
    import transformers

    from bridgelang.policies import POLICIES

    assert not transformers.__version__.startswith("4.40.")
    policy = POLICIES.build("openvla-local", path=str(tiny_checkpoint), trust_remote_code="true", dtype="float32")
    with pytest.raises(BackendUnavailable) as refused:
        policy.health()
    message = str(refused.value)
    print(message)
    assert "transformers==4.40.1 tokenizers==0.19.1 timm==0.9.16" in message and "make openvla-venv" in message
    assert f"this venv has transformers {transformers.__version__}" in message
    assert policy._model is None
