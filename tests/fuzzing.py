"""Bounded fuzzing of the servers on 127.0.0.1 (tests/test_serve_fuzz.py, tests/test_planners.py).

- ``operations``: a running server's own ``/openapi.json`` read by schemathesis, whose strategies
  generate requests that satisfy the schema (positive) or break it (negative);
- ``fuzz``: sends at most ``examples`` generated requests within a CPU-time budget. Nothing raises
  inside Hypothesis: a bad answer is recorded with the request that caused it, so the counts are
  exact and nothing is re-sent while shrinking; the test asserts on the ``Tally`` afterwards;
- ``Tally``: what one endpoint answered (a status histogram; for the websocket, outcomes), the
  5xx among it, and every problem found; ``report`` prints the tallies (visible with ``-s``)
  and fails on any problem, any 5xx, or fewer examples than asked for;
- the answer checks: OpenAI's error shape (``serve/schemas.py``, checked with jsonschema) for
  every 4xx of the planner, a completion or its event stream for a 200.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field

from bridgelang.serve import schemas


@dataclass
class Tally:
    endpoint: str
    minimum: int  # fewer examples sent than this (the CPU budget spent early) fails the test
    statuses: Counter = field(default_factory=Counter)
    problems: list = field(default_factory=list)
    cpu_s: float = 0.0  # this process's CPU time for the run (generating, sending, an in-thread server)

    @property
    def examples(self) -> int:
        return sum(self.statuses.values())

    @property
    def server_errors(self) -> int:
        return sum(n for s, n in self.statuses.items() if isinstance(s, int) and s >= 500)

    def record(self, status, problem: str | None = None, request=None) -> None:
        self.statuses[status] += 1
        if problem:
            self.problems.append(f"{self.endpoint} answered {status}: {problem}\n    request: {str(request)[:400]}")

    def line(self) -> str:
        hist = ", ".join(f"{s}: {n}" for s, n in sorted(self.statuses.items(), key=lambda kv: str(kv[0])))
        return f"{self.endpoint}: {self.examples} examples ({hist}); 5xx {self.server_errors}; {self.cpu_s:.1f} s CPU"


def fuzz(strategy, send, tally: Tally, *, examples: int, cpu_seconds: float = 120) -> None:
    """``send(request)`` for up to ``examples`` requests drawn from ``strategy``, within ``cpu_seconds``
    of this process's CPU time (generating, sending, and any server in its threads): a bound on the
    work that a busy machine stretches in wall time but does not cut short. Every request has its own
    timeout, so a server that hangs fails the test instead of stalling it."""
    from hypothesis import HealthCheck, Phase, given, settings

    start = time.process_time()
    budget = start + cpu_seconds

    @settings(max_examples=examples, deadline=None, database=None, derandomize=True, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def run(request):
        if time.process_time() < budget:
            send(request)

    run()
    tally.cpu_s += time.process_time() - start


def answered(tally: Tally, request, send, check):
    """``send()``'s response recorded with ``check``'s verdict; a dropped connection or a timeout
    is recorded as "no answer", a problem (the server crashed or hung on ``request``)."""
    import requests

    try:
        response = send()
    except requests.RequestException as exc:
        tally.record("no answer", f"{type(exc).__name__}: {exc}", request)
        return None
    tally.record(response.status_code, check(response), request)
    return response


def report(title: str, tallies: list[Tally]) -> None:
    print(f"\n{title}\n" + "\n".join(f"  {t.line()}" for t in tallies))
    problems = [p for t in tallies for p in t.problems]
    assert not problems, f"{len(problems)} bad answers; the first ones:\n" + "\n".join(problems[:5])
    assert all(t.server_errors == 0 for t in tallies)
    short = [f"{t.endpoint}: {t.examples} < {t.minimum}" for t in tallies if t.examples < t.minimum]
    assert not short, f"fewer examples than asked for within the CPU budget: {short}"


def operations(base_url: str) -> dict:
    """``"METHOD /path"`` -> schemathesis operation, from the server's own schema."""
    import schemathesis

    schema = schemathesis.openapi.from_url(f"{base_url}/openapi.json", timeout=30)
    found = [op.ok() for op in schema.get_all_operations()]
    return {f"{op.method.upper()} {op.path}": op for op in found}


def schema_cases(operation, negative: bool):
    from schemathesis import GenerationMode

    return operation.as_strategy(generation_mode=GenerationMode.NEGATIVE if negative else GenerationMode.POSITIVE)


def header(response, name: str) -> str:
    for key, value in response.headers.items():
        if key.lower() == name:
            return value[0] if isinstance(value, list) else value
    return ""


def openai_error_problem(status: int, content: bytes) -> str | None:
    """None when ``content`` is OpenAI's error object, else what is wrong with it."""
    import jsonschema

    try:
        jsonschema.validate(json.loads(content), schemas.OPENAI_ERROR)
    except (ValueError, jsonschema.ValidationError) as exc:
        return f"a {status} not in OpenAI's error shape ({str(exc).splitlines()[0]}): {content[:200]!r}"
    return None


def completion_problem(content_type: str, content: bytes) -> str | None:
    """None when a 200 is a chat completion, or its event stream ending with ``[DONE]``."""
    if content_type.startswith("text/event-stream"):
        events = [line[len("data: "):] for line in content.decode().splitlines() if line.startswith("data: ")]
        if not events or events[-1] != "[DONE]":
            return f"an event stream that does not end with [DONE]: {content[-200:]!r}"
        chunks = [json.loads(e) for e in events[:-1]]
        if not all(c.get("object") == "chat.completion.chunk" for c in chunks):
            return f"an event stream with chunks of another kind: {content[:200]!r}"
        return None
    try:
        reply = json.loads(content)
        choice = reply["choices"][0]
        ok = (reply["object"] == "chat.completion" and isinstance(choice["message"]["content"], str)
              and choice["finish_reason"] in ("stop", "length"))
    except (ValueError, KeyError, IndexError, TypeError):
        ok = False
    return None if ok else f"a 200 that is no chat completion: {content[:200]!r}"


def planner_answer_problem(response) -> str | None:
    """What is wrong with a planner server's answer to a chat request: a 5xx, a 4xx not in
    OpenAI's shape, a 200 that is no completion."""
    status = response.status_code
    if status >= 500:
        return f"a server error: {response.content[:300]!r}"
    if status >= 400:
        return openai_error_problem(status, response.content)
    return completion_problem(header(response, "content-type"), response.content)


# -- strategies ------------------------------------------------------------------------------------
REQUEST_TIMEOUT_S = 120  # per request: a server that stops answering fails the test
JSON = {"Content-Type": "application/json"}


def json_values():
    """Any JSON value, small: what a confused client puts in a field."""
    from hypothesis import strategies as st

    leaves = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12)
    return st.recursive(leaves, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner,
                                                                                              max_size=3), max_leaves=6)


def mutated(base: dict, paths: list[tuple]):
    """``base`` with the value at one of ``paths`` replaced by any JSON value, or removed: a request
    that is right but for one field, which is where a handler trusts a type it never checked."""
    import copy

    from hypothesis import strategies as st

    @st.composite
    def build(draw):
        body, path = copy.deepcopy(base), draw(st.sampled_from(paths))
        *parents, last = path
        holder = body
        for key in parents:
            holder = holder[key]
        if draw(st.integers(0, 9)) == 0 and isinstance(holder, dict):
            holder.pop(last, None)
        else:
            holder[last] = draw(json_values())
        return body

    return build()


def data_url(width: int, height: int, fmt: str, mode: str, seed: int) -> str:
    import base64
    import io

    import numpy as np
    from PIL import Image

    rgb = np.random.default_rng(seed).integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    image = Image.fromarray(rgb).convert(mode)
    buf = io.BytesIO()
    image.save(buf, format=fmt)
    return f"data:image/{fmt.lower()};base64," + base64.b64encode(buf.getvalue()).decode()


def image_requests(model: str, tokens=None):
    """Chat requests with a real image (PNG or JPEG in the modes a client may send, extreme aspect
    ratios included) and random generation options: the requests that reach the backend.
    ``tokens``: a strategy that ``max_tokens`` is always drawn from (a slow backend), else optional."""
    from hypothesis import strategies as st

    sizes = st.one_of(st.tuples(st.integers(1, 48), st.integers(1, 48)),
                      st.sampled_from([(1, 300), (300, 1), (1, 1), (2, 500)]))
    kinds = st.sampled_from([("PNG", m) for m in ("RGB", "L", "RGBA", "P", "1", "I;16")]
                            + [("JPEG", m) for m in ("RGB", "L", "CMYK")])
    options = {"temperature": st.sampled_from([0, 0.0, 0.5, 2]), "seed": st.none() | st.integers(-2**63, 2**63 - 1),
               "stop": st.none() | st.text(min_size=1, max_size=3) | st.lists(st.text(min_size=1, max_size=3), max_size=4),
               "stream": st.booleans(), "stream_options": st.fixed_dictionaries({"include_usage": st.booleans()})}
    required = {"max_tokens": tokens} if tokens is not None else {}
    if tokens is None:
        options["max_tokens"] = st.none() | st.integers(1, 64)

    @st.composite
    def build(draw):
        (width, height), (fmt, mode) = draw(sizes), draw(kinds)
        parts = [{"type": "text", "text": f"Task: {draw(st.text(max_size=40))}"},
                 {"type": "image_url", "image_url": {"url": data_url(width, height, fmt, mode, draw(st.integers(0, 2**32 - 1)))}}]
        if draw(st.booleans()):
            parts.reverse()
        chosen = draw(st.fixed_dictionaries(required, optional=options))
        return {"model": model, "messages": [{"role": "user", "content": parts}], **chosen}

    return build()


CHAT_PATHS = [("model",), ("messages",), ("messages", 0), ("messages", 0, "role"), ("messages", 0, "content"),
              ("messages", 0, "content", 0), ("messages", 0, "content", 0, "text"), ("messages", 0, "content", 1),
              ("messages", 0, "content", 1, "image_url"), ("messages", 0, "content", 1, "image_url", "url"),
              ("max_tokens",), ("max_completion_tokens",), ("temperature",), ("seed",), ("stop",), ("stream",),
              ("stream_options",), ("n",), ("top_p",), ("tools",), ("logprobs",), ("response_format",)]


# -- the planner server ----------------------------------------------------------------------------
def planner_fuzz(base_url: str, model: str, good: dict, *, schema_examples: int, mutations: int, images: int,
                 tokens=None) -> list[Tally]:
    """Every route of a planner server from its own schema (positive and negative), ``good``
    mutated field by field, and requests with real images; each answer checked."""
    import requests

    ops, session = operations(base_url), requests.Session()
    chat = ops["POST /v1/chat/completions"]

    def via_schema(tally, check):
        def send(case):
            answered(tally, case.body, lambda: case.call(base_url=base_url, session=session, timeout=REQUEST_TIMEOUT_S),
                     check)
        return send

    def via_json(tally):
        def send(body):
            answered(tally, body, lambda: session.post(f"{base_url}/v1/chat/completions", data=json.dumps(body),
                                                       headers=JSON, timeout=REQUEST_TIMEOUT_S), planner_answer_problem)
        return send

    runs = [
        ("GET /health (schema)", schema_cases(ops["GET /health"], False), 10, 1, lambda r: _health_problem(r)),
        ("GET /v1/models (schema)", schema_cases(ops["GET /v1/models"], False), 10, 1, lambda r: _models_problem(r, model)),
        ("POST /v1/chat/completions (schema, positive)", schema_cases(chat, False), schema_examples, schema_examples,
         planner_answer_problem),
        ("POST /v1/chat/completions (schema, negative)", schema_cases(chat, True), schema_examples, schema_examples,
         planner_answer_problem),
    ]
    tallies = []
    for name, strategy, examples, minimum, check in runs:
        tallies.append(Tally(name, minimum))
        fuzz(strategy, via_schema(tallies[-1], check), tallies[-1], examples=examples)
    for name, strategy, examples in [("POST /v1/chat/completions (one field mutated)", mutated(good, CHAT_PATHS), mutations),
                                     ("POST /v1/chat/completions (real images)", image_requests(model, tokens), images)]:
        tallies.append(Tally(name, examples))
        fuzz(strategy, via_json(tallies[-1]), tallies[-1], examples=examples)
    return tallies


def _health_problem(response) -> str | None:
    ok = response.status_code == 200 and json.loads(response.content).get("status") == "ok"
    return None if ok else f"/health is not ok: {response.content[:200]!r}"


def _models_problem(response, model: str) -> str | None:
    ok = response.status_code == 200 and [m["id"] for m in json.loads(response.content)["data"]] == [model]
    return None if ok else f"/v1/models does not list {model!r}: {response.content[:200]!r}"


def still_healthy(base_url: str, good: dict) -> dict:
    """After the fuzz: /health ok and a good request answered; the completion."""
    import requests

    assert requests.get(f"{base_url}/health", timeout=30).json()["status"] == "ok"
    response = requests.post(f"{base_url}/v1/chat/completions", json=good, timeout=REQUEST_TIMEOUT_S)
    assert response.status_code == 200 and completion_problem(header(response, "content-type"), response.content) is None
    return response.json()
