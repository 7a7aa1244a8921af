"""Planner backends with real parts: a tiny random-weight Qwen2.5-VL built offline (a stand-in
model, see tests/tiny_qwen.py), the hf path in-process, and the openai path over HTTP against
a real ``bridgelang serve-planner`` on 127.0.0.1 serving that same tiny model."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from bridgelang.planners import PLANNERS
from bridgelang.planners.cache import PlanCache
from bridgelang.planners.openai_chat import OpenAIPlanner
from tests import tiny_qwen
from tests.factories import start_server, stop_server
from tests.standin_servers import free_port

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


@pytest.fixture(scope="module")
def planner_server(tiny_model):
    proc, url = start_server(tiny_model, "--max-body-mb", "1")
    yield url
    stop_server(proc)


def test_openai_over_loopback_returns_what_the_model_writes(planner_server, hf_planner, frame):
    planner = OpenAIPlanner(base_url=planner_server, model="tiny", max_tokens=48)
    result = planner.plan(frame, TASK)
    assert result.status == "degenerate" and result.error is None and planner.attempts == 1
    # the PNG data URL round-trips exactly, decoding is greedy: the same text as in-process
    assert result.raw == hf_planner.plan(frame, TASK).raw
    assert result.finish_reason in ("stop", "length") and 0 < result.usage["completion_tokens"] <= 48


def test_a_reply_cut_at_max_tokens_is_a_truncated_plan(planner_server, frame):
    planner = OpenAIPlanner(base_url=planner_server, model="tiny", max_tokens=5)
    result = planner.plan(frame, TASK)
    assert result.finish_reason == "length" and result.usage["completion_tokens"] == 5
    assert result.status == "degenerate" and result.degenerate == "truncation"
    assert "MAX_TOKENS" in {f.code for f in result.findings}


def test_openai_batch_keeps_order_under_bounded_concurrency(planner_server, frame):
    planner = OpenAIPlanner(base_url=planner_server, model="tiny", concurrency=2)
    results = planner.plan_many([(frame, TASK), (frame[::-1].copy(), TASK), (frame, TASK)])
    assert [r.status for r in results] == ["degenerate"] * 3
    assert results[0].raw == results[2].raw and planner.attempts == 3


def test_a_dead_server_is_an_error_result_after_the_retries(frame):
    planner = OpenAIPlanner(base_url=f"http://127.0.0.1:{free_port()}/v1", retries=2, timeout_s=2)
    result = planner.plan(frame, TASK)
    assert result.status == "error" and "APIConnectionError" in result.error and planner.attempts == 3


def test_a_server_that_stalls_past_the_timeout_is_an_error_result(frame):
    with socket.socket() as stall:  # a stand-in server: accepts the connection, never answers
        stall.bind(("127.0.0.1", 0))
        stall.listen(8)
        planner = OpenAIPlanner(base_url=f"http://127.0.0.1:{stall.getsockname()[1]}/v1", retries=1, timeout_s=0.5)
        start = time.perf_counter()
        result = planner.plan(frame, TASK)
    assert result.status == "error" and "APITimeoutError" in result.error and planner.attempts == 2
    assert time.perf_counter() - start < 10


def test_the_run_goes_on_after_a_dead_server(tmp_path, frame):
    cache = PlanCache(OpenAIPlanner(base_url=f"http://127.0.0.1:{free_port()}/v1", retries=0, timeout_s=1),
                      tmp_path / "plans.sqlite")
    results = cache.plan_many([(frame, TASK, None), (frame[::-1].copy(), TASK, None)])
    assert [r.status for r in results] == ["error", "error"] and len(cache) == 0  # errors are retried next time


def test_openai_rejects_a_bad_base_url():
    with pytest.raises(ValueError, match="base_url must start with http"):
        OpenAIPlanner(base_url="127.0.0.1:8000")


def test_the_cache_spares_the_second_hf_call(tmp_path, hf_planner, frame):
    cache = PlanCache(hf_planner, tmp_path / "plans.sqlite")
    first, second = cache.plan(frame, TASK), cache.plan(frame, TASK)
    assert (cache.calls, cache.hits) == (1, 1)
    assert second.cached and second.raw == first.raw and second.status == first.status


# -- the official openai client against serve-planner ---------------------------------------------
@pytest.fixture(scope="module")
def client(planner_server):
    import openai
    return openai.OpenAI(base_url=planner_server, api_key="EMPTY", max_retries=0, timeout=60)


def _messages(frame):
    from bridgelang.planners.openai_chat import chat_messages
    from bridgelang.text.prompt import DEFAULT_PROMPT

    return chat_messages(DEFAULT_PROMPT, TASK, frame)


def test_official_client_lists_the_model(client):
    assert [m.id for m in client.models.list().data] == ["tiny"]


def test_official_client_chat_with_an_image_reports_length_and_usage(client, frame, hf_planner):
    reply = client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=5, temperature=0)
    choice = reply.choices[0]
    assert choice.finish_reason == "length" and reply.usage.completion_tokens == 5
    assert reply.usage.prompt_tokens > 50 and reply.usage.total_tokens == reply.usage.prompt_tokens + 5
    longer = client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=12, temperature=0)
    assert longer.choices[0].message.content.startswith(choice.message.content)  # greedy: a prefix


def test_official_client_streams_server_sent_events(client, frame):
    whole = client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=8, temperature=0)
    chunks = list(client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=8, temperature=0,
                                                 stream=True, stream_options={"include_usage": True}))
    text = "".join(c.choices[0].delta.content or "" for c in chunks if c.choices)
    assert text == whole.choices[0].message.content
    assert [c.choices[0].finish_reason for c in chunks if c.choices][-1] == "length"
    assert chunks[-1].usage.completion_tokens == 8


def test_stop_seed_and_temperature_are_honoured(client, frame):
    base = client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=16, temperature=0)
    text = base.choices[0].message.content
    stop = text[len(text) // 2:len(text) // 2 + 3]
    cut = client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=16, temperature=0, stop=stop)
    assert cut.choices[0].message.content == text[:text.index(stop)] and cut.choices[0].finish_reason == "stop"
    a, b = (client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=16, temperature=1.5,
                                           seed=3).choices[0].message.content for _ in range(2))
    assert a == b  # sampled, and seeded


def test_errors_come_in_openais_shape_with_their_status(client, planner_server, frame):
    import openai
    cases = [
        (openai.BadRequestError, 400, dict(model="tiny", messages=[])),
        (openai.NotFoundError, 404, dict(model="no-such-model", messages=_messages(frame))),
        (openai.BadRequestError, 400, dict(model="tiny", messages=_messages(frame), n=2)),
        (openai.BadRequestError, 400, dict(model="tiny", messages=_messages(frame), max_tokens=0)),
    ]
    for kind, status, kwargs in cases:
        with pytest.raises(kind) as err:
            client.chat.completions.create(**kwargs)
        assert err.value.status_code == status
        body = err.value.response.json()["error"]
        assert set(body) == {"message", "type", "param", "code"} and body["message"]
    huge = [{"role": "user", "content": [{"type": "text", "text": "Task: x"},
                                         {"type": "image_url", "image_url": {"url": "data:image/png;base64," + "A" * 2_000_000}}]}]
    with pytest.raises(openai.APIStatusError) as err:  # over the server's --max-body-mb 1
        client.chat.completions.create(model="tiny", messages=huge)
    assert err.value.status_code == 413 and err.value.response.json()["error"]["code"] == "request_too_large"


def test_official_client_text_only_request_is_a_400_naming_the_missing_image(client):
    """A plain user message and no image, to a planner that needs one: OpenAI's 400 naming
    ``messages``, decided before the backend runs (it used to reach ``Image.fromarray(None)``: a 500)."""
    import openai

    with pytest.raises(openai.BadRequestError) as err:
        client.chat.completions.create(model="tiny", messages=[{"role": "user", "content": f"Task: {TASK}"}])
    body = err.value.response.json()["error"]
    assert err.value.status_code == 400 and set(body) == {"message", "type", "param", "code"}
    assert body["param"] == "messages" and body["code"] == "image_required" and "image" in body["message"]


def test_what_the_backend_cannot_take_is_a_400_naming_the_field(client, frame):
    """Each was a 500: an image Qwen's processor refuses (an aspect ratio over 200), a reply longer
    than the model's context, a seed torch's generator cannot take."""
    import openai

    cases = [(dict(messages=_messages(np.zeros((1, 300, 3), np.uint8)), max_tokens=2), "messages", "300x1 image"),
             (dict(messages=_messages(frame), max_tokens=5000), "max_tokens", "context of 2048 tokens"),
             (dict(messages=_messages(frame), max_tokens=2, seed=2**64), "seed", "-2**63")]
    for kwargs, param, words in cases:
        with pytest.raises(openai.BadRequestError) as err:
            client.chat.completions.create(model="tiny", **kwargs)
        body = err.value.response.json()["error"]
        assert body["param"] == param and words in body["message"], body
    assert client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=2).choices


def test_schema_fuzz_of_serve_planner_hf(planner_server, frame):
    """The fuzz of tests/test_serve_fuzz.py against the hf planner on the tiny model: fewer examples
    (each real image costs a generation), ``max_tokens`` of 1 to 3 on the real images."""
    from hypothesis import strategies as st

    from bridgelang.planners.openai_chat import data_url
    from tests import fuzzing

    base = planner_server.removesuffix("/v1")
    good = {"model": "tiny", "max_tokens": 2, "messages": [{"role": "user", "content": [
        {"type": "text", "text": f"Task: {TASK}"}, {"type": "image_url", "image_url": {"url": data_url(frame)}}]}]}
    tallies = fuzzing.planner_fuzz(base, "tiny", good, schema_examples=25, mutations=40, images=8,
                                   tokens=st.integers(1, 3))
    fuzzing.report("serve-planner --planner hf (the tiny stand-in model) fuzz", tallies)
    reply = fuzzing.still_healthy(base, good)
    assert reply["usage"]["completion_tokens"] <= 2
    assert sum(t.statuses[200] for t in tallies) > 0


def test_concurrent_requests_are_queued_and_none_crashes_the_server(client, frame):
    from concurrent.futures import ThreadPoolExecutor

    def ask(_):
        return client.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=4).choices[0].message.content

    with ThreadPoolExecutor(max_workers=6) as pool:
        texts = list(pool.map(ask, range(6)))
    assert len(set(texts)) == 1  # one at a time, greedy: all the same
    assert client.models.list().data[0].id == "tiny"


def test_the_queue_admits_max_queue_requests_then_answers_429_and_frees_a_place_when_one_ends():
    from contextlib import ExitStack

    from bridgelang.serve.planner import MAX_QUEUE, Backend, RequestError

    backend = Backend(lambda: "a stand-in planner", max_queue=3)
    with ExitStack() as in_server:
        for _ in range(3):
            in_server.enter_context(backend.admitted())
        with pytest.raises(RequestError) as full:
            in_server.enter_context(backend.admitted())
    assert full.value.status == 429 and full.value.body()["error"]["code"] == "queue_full"
    assert "3 requests are already in the server" in str(full.value)
    with pytest.raises(ZeroDivisionError), backend.admitted():  # a request that fails...
        1 / 0
    with ExitStack() as in_server:  # ...and the three that ended gave their places back
        for _ in range(3):
            in_server.enter_context(backend.admitted())
    assert MAX_QUEUE >= 32  # benchmarks/server_load.py's 32 concurrent clients fit under the default
    with pytest.raises(ValueError, match="max_queue must be >= 1, got 0"):
        Backend(lambda: None, max_queue=0)


def test_the_server_answers_503_while_the_model_loads(tiny_model, frame):
    import openai
    proc, url = start_server(tiny_model, wait=False)  # listening, the model still loading
    try:
        early = openai.OpenAI(base_url=url, api_key="EMPTY", max_retries=0, timeout=30)
        with pytest.raises(openai.APIStatusError) as err:
            early.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=2)
        assert err.value.status_code == 503 and err.value.response.json()["error"]["code"] == "model_loading"
        # the client retries a 503 with backoff (at most 8 s apart): 30 retries wait over three minutes for
        # the load, which a loaded machine needs (8, about 35 s, were too few while benchmarks held the cores)
        patient = openai.OpenAI(base_url=url, api_key="EMPTY", max_retries=30, timeout=30)
        assert patient.chat.completions.create(model="tiny", messages=_messages(frame), max_tokens=2).choices
    finally:
        stop_server(proc)
