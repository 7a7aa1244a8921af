"""Planner backends with real parts: a tiny random-weight Qwen2.5-VL built offline (a stand-in
model, see tests/tiny_qwen.py), the hf path in-process, and the openai path over HTTP against
a real ``bridgelang serve-planner`` on 127.0.0.1 serving that same tiny model."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from bridgelang.planners import PLANNERS  # noqa: E402
from bridgelang.planners.cache import PlanCache  # noqa: E402
from bridgelang.planners.openai_chat import OpenAIPlanner  # noqa: E402
from tests import tiny_qwen  # noqa: E402

TASK = "put the bowl on the plate"


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    return tiny_qwen.build(tmp_path_factory.mktemp("tiny-qwen") / "model")


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 255, size=(64, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def hf_planner(tiny_model):
    return PLANNERS.build("hf", model_path=str(tiny_model), max_new_tokens="48")


def test_hf_plans_end_to_end_and_records_nonsense_faithfully(hf_planner, frame):
    result = hf_planner.plan(frame, TASK)
    assert result.status in ("ok", "degenerate") and result.error is None
    assert result.raw and result.planner_id == "hf" and result.latency_s > 0
    # random weights write no three-part text: the pipeline must say so, not invent a plan
    assert result.plan is None and result.status == "degenerate"
    assert result.degenerate in ("no_plan", "repetition", "truncation", "empty_subgoals")
    assert any(f.code for f in result.findings) or result.degenerate == "repetition"


def test_hf_is_greedy_and_its_config_hash_follows_its_options(tiny_model, hf_planner, frame):
    assert hf_planner.plan(frame, TASK).raw == hf_planner.plan(frame, TASK).raw
    other = PLANNERS.build("hf", model_path=str(tiny_model), max_new_tokens="16")
    assert other.config_hash != hf_planner.config_hash
    assert len(other.generate(frame, TASK)[0]) <= len(hf_planner.generate(frame, TASK)[0])


def test_hf_bad_path_and_options_name_the_value(tmp_path):
    with pytest.raises(FileNotFoundError, match="no model at"):
        PLANNERS.build("hf", model_path=str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="dtype must be one of"):
        PLANNERS.build("hf", model_path=str(tmp_path), dtype="int3") if (tmp_path / "config.json").write_text("{}") else None


def test_hf_without_an_image_is_an_error_result(hf_planner):
    result = hf_planner.plan(None, TASK)
    assert result.status == "error" and "first camera frame" in result.error


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def planner_server(tiny_model):
    """A real loopback server: ``bridgelang serve-planner`` with the hf planner on the tiny model."""
    pytest.importorskip("fastapi")
    pytest.importorskip("uvicorn")
    port = _free_port()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bridgelang.cli", "serve-planner", "--planner", "hf", "--planner-option",
         f"model_path={tiny_model}", "--planner-option", "max_new_tokens=48", "--port", str(port), "--model-name", "tiny"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    for _ in range(240):
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=1) as r:
                if json.loads(r.read())["status"] == "ok":
                    break
        except OSError:
            if proc.poll() is not None:
                pytest.fail(f"serve-planner exited: {proc.stdout.read()}")
            time.sleep(0.5)
    else:
        proc.kill()
        pytest.fail("serve-planner did not answer /health in 120 s")
    yield f"{url}/v1"
    proc.terminate()
    proc.wait(timeout=20)


def test_openai_over_loopback_returns_what_the_model_writes(planner_server, hf_planner, frame):
    planner = OpenAIPlanner(base_url=planner_server, model="tiny", max_tokens=48)
    result = planner.plan(frame, TASK)
    assert result.status == "degenerate" and result.error is None and planner.attempts == 1
    # the PNG data URL round-trips exactly, decoding is greedy: the same text as in-process
    assert result.raw == hf_planner.plan(frame, TASK).raw


def test_openai_batch_keeps_order_under_bounded_concurrency(planner_server, frame):
    planner = OpenAIPlanner(base_url=planner_server, model="tiny", concurrency=2)
    results = planner.plan_many([(frame, TASK), (frame[::-1].copy(), TASK), (frame, TASK)])
    assert [r.status for r in results] == ["degenerate"] * 3
    assert results[0].raw == results[2].raw


def test_openai_server_rejects_a_request_without_a_task(planner_server):
    req = urllib.request.Request(f"{planner_server}/chat/completions", data=b'{"messages": []}',
                                 headers={"Content-Type": "application/json"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=10)
    assert err.value.code == 400


def test_a_dead_server_is_an_error_result_after_the_retries(frame):
    planner = OpenAIPlanner(base_url=f"http://127.0.0.1:{_free_port()}/v1", retries=2, backoff_s=0.01, timeout_s=2)
    result = planner.plan(frame, TASK)
    assert result.status == "error" and "after 3 attempts" in result.error and planner.attempts == 3


def test_openai_rejects_a_bad_base_url():
    with pytest.raises(ValueError, match="base_url must start with http"):
        OpenAIPlanner(base_url="127.0.0.1:8000")


def test_the_cache_spares_the_second_hf_call(tmp_path, hf_planner, frame):
    cache = PlanCache(hf_planner, tmp_path / "plans.sqlite")
    first, second = cache.plan(frame, TASK), cache.plan(frame, TASK)
    assert (cache.calls, cache.hits) == (1, 1)
    assert second.cached and second.raw == first.raw and second.status == first.status
