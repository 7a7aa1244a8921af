"""Fuzzing the servers on 127.0.0.1, bounded in examples and CPU time (tests/fuzzing.py):

- ``serve-planner``'s app serving a stand-in planner (named as such: it writes the task back as
  a plan, no model), from its own ``/openapi.json`` with schemathesis, one field at a time, and
  with real images: no 5xx, every 4xx in OpenAI's error shape, healthy after; and each bug the
  fuzz found, as a regression test. The ``hf`` planner's fuzz is in tests/test_planners.py (its
  tiny model is built there);
- ``bridgelang serve-policy standin-image`` (the stand-in, not a VLA) on OpenVLA's ``/act``: from
  its schema, with json-numpy payloads checked against the stand-in in-process, and raw bytes;
- the same on openpi's websocket protocol: malformed msgpack, wrong keys, a text frame, an
  object array, a client gone mid-request, and generated frames; each answered or closed with
  1011 after the traceback, and a fresh client served right after.

Run with ``-s`` to see the counts.
"""

from __future__ import annotations

import base64
import io
import json
import sys
from collections import Counter

import numpy as np
import pytest
import requests
from hypothesis import strategies as st

from bridgelang.planners import PLANNERS, PlannerInfo
from bridgelang.planners.result import result_from_text
from bridgelang.policies.standin import UNNORM_KEYS, openpi_model_chunk, openvla_model_action
from bridgelang.serve.planner import make_app
from tests import fuzzing
from tests.fuzzing import REQUEST_TIMEOUT_S, Tally
from tests.standin_servers import answering_process, free_port, serve_app_in_thread

SCHEMA_EXAMPLES = 50  # per generation mode and endpoint; the other strategies' counts are beside them


class StandinTextPlanner:
    """A stand-in planner, not a VLM: writes the task back as a three-part plan, no image needed."""

    info = PlannerInfo("standin-text", "stand-in", needs_image=False, description="stand-in for the fuzz, no model")
    config_hash = "standin-text"

    def plan(self, image, task: str, scene=None):
        text = f"<objects> {task} </objects> <relations> </relations> <subgoals> 1:{task} </subgoals>"
        return result_from_text(text, planner_id=self.info.name, config_hash=self.config_hash, latency_s=0.0)


class FailingPlanner(StandinTextPlanner):
    """A stand-in whose backend raises: the server's own 500, in OpenAI's shape."""

    def plan(self, image, task: str, scene=None):
        raise RuntimeError("the stand-in backend broke")


def png_url(array: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


GOOD = {"model": "standin", "max_tokens": 16, "messages": [{"role": "user", "content": [
    {"type": "text", "text": "Task: put the bowl on the plate"},
    {"type": "image_url", "image_url": {"url": png_url(np.zeros((8, 8, 3), np.uint8))}}]}]}


@pytest.fixture(scope="module")
def planner_url():
    app = make_app(StandinTextPlanner, "standin", max_body_bytes=4 * 1024 * 1024)
    assert app.state.backend.wait(30)
    with serve_app_in_thread(app) as url:
        yield url


def test_schema_fuzz_of_serve_planner_on_a_standin(planner_url):
    tallies = fuzzing.planner_fuzz(planner_url, "standin", GOOD, schema_examples=SCHEMA_EXAMPLES, mutations=100,
                                   images=50)
    fuzzing.report("serve-planner (stand-in planner) fuzz", tallies)
    reply = fuzzing.still_healthy(planner_url, GOOD)
    assert reply["choices"][0]["message"]["content"].startswith("<objects> put the bowl on the plate")
    assert sum(t.statuses[200] for t in tallies) > 0 and sum(t.statuses[400] for t in tallies) > 0


def _with(path: tuple, value, base: dict = GOOD) -> dict:
    body = json.loads(json.dumps(base))
    holder = body
    for key in path[:-1]:
        holder = holder[key]
    holder[path[-1]] = value
    return body


def _bilevel_png(width: int, height: int) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("1", (width, height)).save(buf, format="PNG")  # a few KB that decode to width x height pixels
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


IMAGE = ("messages", 0, "content", 1, "image_url")
# each was a 500 (a TypeError, KeyError or AttributeError in the handler) or decoded a huge image
BAD_REQUESTS = {
    "text-not-a-string": (_with(("messages", 0, "content", 0, "text"), 5), "messages"),
    "image_url-without-url": (_with(IMAGE, {}), "messages"),
    "url-not-a-string": (_with(IMAGE, {"url": 5}), "messages"),
    "url-without-comma": (_with(IMAGE, {"url": "data:image/png;base64"}), "messages"),
    "png-truncated": (_with(IMAGE, {"url": GOOD["messages"][0]["content"][1]["image_url"]["url"][:60]}), "messages"),
    "png-of-25-megapixels": (_with(IMAGE, {"url": _bilevel_png(5000, 5000)}), "messages"),
    "stream_options-a-string": (_with(("stream_options",), "yes"), "stream_options"),
    "stream-a-string": (_with(("stream",), "yes"), "stream"),
    "seed-over-int64": (_with(("seed",), 2**64), "seed"),
}


@pytest.mark.parametrize("name", list(BAD_REQUESTS))
def test_what_the_fuzz_found_is_a_400_naming_the_field(planner_url, name):
    body, param = BAD_REQUESTS[name]
    response = requests.post(f"{planner_url}/v1/chat/completions", json=body, timeout=REQUEST_TIMEOUT_S)
    assert response.status_code == 400, response.text
    assert fuzzing.openai_error_problem(400, response.content) is None
    assert response.json()["error"]["param"] == param


def test_unknown_routes_and_methods_answer_in_openais_shape(planner_url):
    for method, path, status in [("GET", "/v1/nothing", 404), ("GET", "/v1/chat/completions", 405)]:
        response = requests.request(method, f"{planner_url}{path}", timeout=30)
        assert response.status_code == status and fuzzing.openai_error_problem(status, response.content) is None
        assert path in response.json()["error"]["message"]


def test_a_failing_backend_is_a_500_in_openais_shape_and_the_server_goes_on():
    app = make_app(FailingPlanner, "standin")
    assert app.state.backend.wait(30)
    with serve_app_in_thread(app) as url:
        for _ in range(2):
            response = requests.post(f"{url}/v1/chat/completions", json=GOOD, timeout=REQUEST_TIMEOUT_S)
            assert response.status_code == 500 and fuzzing.openai_error_problem(500, response.content) is None
            assert response.json()["error"]["code"] == "backend_error" and "stand-in backend broke" in response.text


@pytest.mark.parametrize("name", ["scene", "none"])
def test_a_planner_that_cannot_plan_from_a_request_is_not_served(name):
    app = make_app(lambda: PLANNERS.build(name), "planner")
    assert app.state.backend.wait(30)
    with serve_app_in_thread(app) as url:
        health = requests.get(f"{url}/health", timeout=30)
        response = requests.post(f"{url}/v1/chat/completions", json={**GOOD, "model": "planner"}, timeout=30)
    assert health.status_code == 503 and f"planner {name!r}" in health.json()["error"]
    assert response.status_code == 503 and response.json()["error"]["code"] == "model_load_failed"


# -- serve-policy: OpenVLA's /act ------------------------------------------------------------------
@pytest.fixture(scope="module")
def act_url(tmp_path_factory):
    port = free_port()
    log = tmp_path_factory.mktemp("act") / "server.log"  # one traceback per "error" answer: more than a pipe holds
    with answering_process([sys.executable, "-m", "bridgelang.cli", "serve-policy", "standin-image", "--port", str(port)],
                           f"http://127.0.0.1:{port}/health", what="serve-policy standin-image", seconds=300,
                           stop="terminate", log=log):
        yield f"http://127.0.0.1:{port}"


def decode_action(content: bytes):
    """``"error"``, or the action of an ``/act`` answer (json-numpy; a JSON string of it when encoded)."""
    import json_numpy

    answer = json.loads(content)
    if answer == "error":
        return "error"
    return json_numpy.loads(answer if isinstance(answer, str) else json.dumps(answer))


def act_problem(response, expected=None) -> str | None:
    """What is wrong with an ``/act`` answer; ``expected``: the stand-in's own action, or "error"."""
    status = response.status_code
    if status >= 500:
        return f"a server error: {response.content[:300]!r}"
    try:
        body = json.loads(response.content)
    except ValueError:
        return f"an answer that is not JSON: {response.content[:200]!r}"
    if status >= 400:
        return None if isinstance(body, dict) and "detail" in body else f"a {status} that is no JSON error: {body!r:.200}"
    action = decode_action(response.content)
    if expected is not None:
        same = (isinstance(expected, str) and isinstance(action, str)) or (
            not isinstance(expected, str) and not isinstance(action, str) and np.array_equal(action, expected))
        return None if same else f"answered {action!r:.200}, the stand-in in-process gives {expected!r:.200}"
    if isinstance(action, str) or (np.shape(action) == (7,) and np.isfinite(action).all()):
        return None
    return f"a 200 that is neither \"error\" nor 7 finite numbers: {action!r:.200}"


@st.composite
def act_payloads(draw):
    """(body, the stand-in's answer in-process or None when not computable here)."""
    import json_numpy

    h, w = draw(st.integers(2, 24)), draw(st.integers(2, 24))
    pixels = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).integers(0, 256, size=(h, w, 3))
    image = ["uint8"] * 4 + ["int64", "float32", "gray", "flat"]
    image = image[draw(st.integers(0, len(image) - 1))]  # mostly what the model takes
    array = {"uint8": pixels.astype(np.uint8), "int64": pixels, "float32": pixels.astype(np.float32),
             "gray": pixels[..., 0].astype(np.uint8), "flat": pixels.astype(np.uint8).reshape(-1)}[image]
    instruction = draw(fuzzing.json_values()) if draw(st.integers(0, 4)) == 0 else draw(st.text(max_size=30))
    keys = [*UNNORM_KEYS, None, "libero_goal", 3, *UNNORM_KEYS]
    key = keys[draw(st.integers(0, len(keys) - 1))]
    payload = {"image": array, "instruction": instruction, **({} if key is None else {"unnorm_key": key})}
    text = json_numpy.dumps(payload)
    body = json.dumps({"encoded": text}) if draw(st.booleans()) else text
    try:
        expected = openvla_model_action(array, instruction, key) if isinstance(instruction, str) else "error"
    except Exception:  # noqa: BLE001 - what the server answers "error" to
        expected = "error"
    return body.encode(), expected


ACT_PATHS = [("image",), ("image", "__numpy__"), ("image", "dtype"), ("image", "shape"), ("instruction",),
             ("unnorm_key",)]


def _act_good() -> dict:
    import json_numpy

    return json.loads(json_numpy.dumps({"image": np.zeros((4, 4, 3), np.uint8), "instruction": "open the drawer",
                                        "unnorm_key": "libero_goal_no_noops"}))


def test_schema_fuzz_of_serve_policy_act(act_url):
    from tests.fuzzing import fuzz, operations, schema_cases

    ops, session = operations(act_url), requests.Session()
    tallies = [Tally("POST /act (schema, positive)", SCHEMA_EXAMPLES), Tally("POST /act (schema, negative)", SCHEMA_EXAMPLES),
               Tally("POST /act (one field mutated)", 100), Tally("POST /act (json-numpy payloads)", 50),
               Tally("POST /act (raw bytes)", 25), Tally("GET /health (schema)", 1)]

    def via_schema(tally, check):
        def send(case):
            fuzzing.answered(tally, case.body, lambda: case.call(base_url=act_url, session=session,
                                                                 timeout=REQUEST_TIMEOUT_S), check)
        return send

    answers = Counter()  # of the json-numpy payloads: an action, or "error"

    def post(tally, body: bytes, expected=None):
        response = fuzzing.answered(tally, body[:300], lambda: session.post(
            f"{act_url}/act", data=body, headers=fuzzing.JSON, timeout=REQUEST_TIMEOUT_S), lambda r: act_problem(r, expected))
        if expected is not None and response is not None and response.status_code == 200:
            answers["error" if isinstance(decode_action(response.content), str) else "action"] += 1

    health_ok = lambda r: None if r.status_code == 200 and r.json()["status"] == "ok" else f"not ok: {r.text[:200]}"  # noqa: E731
    fuzz(schema_cases(ops["POST /act"], False), via_schema(tallies[0], act_problem), tallies[0], examples=SCHEMA_EXAMPLES)
    fuzz(schema_cases(ops["POST /act"], True), via_schema(tallies[1], act_problem), tallies[1], examples=SCHEMA_EXAMPLES)
    fuzz(fuzzing.mutated(_act_good(), ACT_PATHS), lambda b: post(tallies[2], json.dumps(b).encode()), tallies[2],
         examples=100)
    fuzz(act_payloads(), lambda p: post(tallies[3], *p), tallies[3], examples=50)
    fuzz(st.binary(max_size=200), lambda b: post(tallies[4], b), tallies[4], examples=25)
    fuzz(schema_cases(ops["GET /health"], False), via_schema(tallies[5], health_ok), tallies[5], examples=10)
    fuzzing.report("serve-policy /act (standin-image, a stand-in) fuzz", tallies)
    good = session.post(f"{act_url}/act", data=json.dumps(_act_good()), timeout=REQUEST_TIMEOUT_S)
    health = session.get(f"{act_url}/health", timeout=30).json()
    assert np.array_equal(decode_action(good.content),
                          openvla_model_action(np.zeros((4, 4, 3), np.uint8), "open the drawer", "libero_goal_no_noops"))
    assert health["status"] == "ok" and health["kind"] == "stand-in"
    print(f"  of the json-numpy payloads: {dict(answers)} (each the stand-in's own answer in-process)")
    assert answers["action"] > 0 and answers["error"] > 0 and sum(answers.values()) == tallies[3].examples


# -- serve-policy --protocol websocket: openpi's ---------------------------------------------------
@pytest.fixture(scope="module")
def ws_server(tmp_path_factory):
    port = free_port()
    log = tmp_path_factory.mktemp("ws") / "server.log"
    with answering_process([sys.executable, "-m", "bridgelang.cli", "serve-policy", "standin-image", "--port", str(port),
                            "--protocol", "websocket"], f"http://127.0.0.1:{port}/healthz",
                           what="serve-policy --protocol websocket", seconds=300, stop="terminate", log=log) as proc:
        yield proc, port


def observation(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"observation/image": rng.integers(0, 256, (16, 16, 3), dtype=np.uint8),
            "observation/wrist_image": rng.integers(0, 256, (16, 16, 3), dtype=np.uint8),
            "observation/state": rng.normal(size=8), "prompt": "put the bowl on the plate"}


def exchange(port: int, frame, close_early: bool = False) -> str:
    """Connect, read the metadata, send ``frame``: "actions" (a valid chunk came back), "closed 1011
    after the traceback" (openpi's error convention), or what went wrong, prefixed "problem:"."""
    import websockets
    from websockets.sync.client import connect

    from bridgelang.policies.openpi import codec

    with connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None, open_timeout=REQUEST_TIMEOUT_S) as ws:
        metadata = codec.unpackb(ws.recv(timeout=REQUEST_TIMEOUT_S))
        if metadata.get("kind") != "stand-in":
            return f"problem: metadata {metadata!r:.200}"
        ws.send(frame)
        if close_early:
            return "closed by the client"
        try:
            reply = ws.recv(timeout=REQUEST_TIMEOUT_S)
        except websockets.ConnectionClosed as exc:
            return f"problem: closed ({exc.rcvd.code if exc.rcvd else None}) with no answer"
        except TimeoutError:
            return "problem: no answer"
        if isinstance(reply, str):
            try:
                ws.recv(timeout=REQUEST_TIMEOUT_S)
            except websockets.ConnectionClosed as exc:
                code = exc.rcvd.code if exc.rcvd else None
                ok = code == 1011 and "Traceback" in reply
                return "closed 1011 after the traceback" if ok else f"problem: closed {code} after {reply[:200]!r}"
            return "problem: the connection stayed open after the traceback"
        actions = np.asarray(codec.unpackb(reply).get("actions"))
        return "actions" if actions.shape == (10, 7) and np.isfinite(actions).all() else f"problem: {actions!r:.200}"


def served_right_after(proc, port: int) -> None:
    """A fresh client gets the metadata and the stand-in's exact chunk; the process is alive."""
    import websockets.sync.client
    from openpi_client import msgpack_numpy

    from bridgelang.policies.openpi import codec

    assert proc.poll() is None, "the websocket server died"
    obs = observation(7)
    with websockets.sync.client.connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None) as ws:
        assert codec.unpackb(ws.recv(timeout=REQUEST_TIMEOUT_S))["policy"] == "standin-image"
        ws.send(msgpack_numpy.packb(obs))
        answer = codec.unpackb(ws.recv(timeout=REQUEST_TIMEOUT_S))
    assert np.array_equal(answer["actions"], openpi_model_chunk(obs)["actions"])


def _packb(value) -> bytes:
    from openpi_client import msgpack_numpy

    return msgpack_numpy.packb(value)


def _object_array() -> bytes:  # openpi's decoder would make 8 wild pointers of it: a segfault on first touch
    return _packb({**observation(), "observation/state": {b"__ndarray__": True, b"data": b"\x41" * 64, b"dtype": "|O",
                                                          b"shape": [8]}})


FRAMES = {
    "not-msgpack": (b"\xc1", "closed 1011 after the traceback"),
    "msgpack-cut-short": (lambda: _packb(observation())[:-5], "closed 1011 after the traceback"),
    "msgpack-of-a-list": (lambda: _packb([1, 2, 3]), "closed 1011 after the traceback"),
    "wrong-keys": (lambda: _packb({"image": 1, "instruction": "x"}), "closed 1011 after the traceback"),
    "no-prompt": (lambda: _packb({k: v for k, v in observation().items() if k != "prompt"}), "closed 1011 after the traceback"),
    "state-of-7": (lambda: _packb({**observation(), "observation/state": np.zeros(7)}), "closed 1011 after the traceback"),
    "object-array": (_object_array, "closed 1011 after the traceback"),
    "text-frame": ("hello", "closed 1011 after the traceback"),
    "good": (lambda: _packb(observation()), "actions"),
}


@pytest.mark.parametrize("name", list(FRAMES))
def test_each_bad_frame_is_answered_or_closed_and_the_next_client_is_served(ws_server, name):
    proc, port = ws_server
    frame, outcome = FRAMES[name]
    assert exchange(port, frame() if callable(frame) else frame) == outcome
    served_right_after(proc, port)


def test_a_client_gone_mid_request_leaves_the_server_serving(ws_server):
    proc, port = ws_server
    for seed in range(3):
        assert exchange(port, _packb(observation(seed)), close_early=True) == "closed by the client"
    served_right_after(proc, port)


def ws_frames():
    """Frames a broken or hostile client may send: bytes, any msgpack, observations with random
    values in each key (arrays of any dtype, wild shapes, too little data), text."""
    leaves = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8)
              | st.binary(max_size=8))
    values = st.recursive(leaves, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
        st.text(max_size=6) | st.binary(max_size=4), inner, max_size=3), max_leaves=6)
    @st.composite
    def arrays(draw):  # openpi's array form; its data mostly random bytes of the size its dtype and shape need
        dtype = draw(st.sampled_from(["<f8", "|u1", "<i4", "|b1", "<U2", "|O", "|V8", "<c16"]))
        shape = draw(st.lists(st.integers(-1, 8), max_size=3))
        size = int(np.prod([max(n, 0) for n in shape])) * np.dtype(dtype).itemsize
        fitting = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).bytes(size)
        data = fitting if draw(st.integers(0, 3)) else draw(st.binary(max_size=80))
        return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}

    good = observation()

    @st.composite
    def observations(draw):  # a good observation, or one with a key dropped or holding something else
        obs, key = dict(good), draw(st.sampled_from([None, *good]))
        if key is not None and draw(st.booleans()):
            del obs[key]
        elif key is not None:
            obs[key] = draw(arrays() | values)
        return obs

    return st.one_of(st.binary(max_size=64), values.map(_packb), observations().map(_packb), observations().map(_packb),
                     arrays().map(_packb), st.text(max_size=20))


def test_fuzz_of_the_websocket_protocol(ws_server):
    proc, port = ws_server
    tally = Tally("websocket frames (generated)", 100)

    def send(frame):
        try:
            outcome = exchange(port, frame)
        except Exception as exc:  # noqa: BLE001 - no connection, a broken handshake: the server died or hung
            outcome = f"problem: {type(exc).__name__}: {exc}"
        tally.record(outcome, outcome if outcome.startswith("problem") else None, frame[:200])

    fuzzing.fuzz(ws_frames(), send, tally, examples=100)
    fuzzing.report("serve-policy --protocol websocket (standin-image, a stand-in) fuzz", [tally])
    served_right_after(proc, port)
    assert tally.statuses["closed 1011 after the traceback"] > 0 and tally.statuses["actions"] > 0
