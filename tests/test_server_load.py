"""The load benchmark's own arithmetic (``benchmarks/server_load.py``): percentiles, the per-phase
summary and the verdict. Its figures come from running it, never from a test."""

from __future__ import annotations

import importlib.util
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "server_load.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("server_load", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up by name
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


@pytest.mark.parametrize("n", [1, 2, 7, 100, 1001])
def test_percentiles_are_numpys_linear_interpolation(bench, n):
    values = list(np.random.default_rng(n).exponential(50.0, size=n))
    for q in (0, 1, 25, 50, 90, 99, 99.9, 100):
        assert bench.percentile(values, q) == pytest.approx(float(np.percentile(values, q)), rel=1e-12)


def test_percentiles_of_a_small_known_sample(bench):
    assert bench.percentile([4.0, 1.0, 3.0, 2.0], 50) == 2.5  # halfway between the 2nd and 3rd
    assert bench.percentile([1.0, 2.0, 3.0, 4.0, 5.0], 99) == pytest.approx(4.96)
    assert math.isnan(bench.percentile([], 50))
    with pytest.raises(ValueError, match="q must be in"):
        bench.percentile([1.0], 101)


def test_the_summary_counts_errors_as_requests_and_keeps_the_first_distinct_messages(bench):
    tally = bench.Tally(latencies_ms=[10.0, 20.0, 30.0], wall_s=2.0,
                        errors=["HTTP 429: full"] * 3 + [f"timeout {i}" for i in range(6)],
                        statuses=Counter({200: 3, 429: 3, "exception": 6}))
    s = bench.summarize(tally)
    assert (s["requests"], s["ok"], s["errors"], s["requests_per_s"]) == (12, 3, 9, 6.0)
    assert (s["p50_ms"], s["max_ms"]) == (20.0, 30.0)
    assert s["first_errors"] == ["HTTP 429: full", "timeout 0", "timeout 1", "timeout 2", "timeout 3"]
    assert s["statuses"] == {"200": 3, "429": 3, "exception": 6}


def _result(errors: int = 0, growth: float = 0.0) -> dict:
    phase = {"errors": 0, "requests": 100}
    return {"baseline_1_client": phase, "warmup": phase, "loaded": {"errors": errors, "requests": 100},
            "rss_mb": {"growth": growth}}


def test_the_verdict_fails_on_any_error_or_on_memory_past_the_bound(bench):
    assert bench.verdicts({"policy": _result()}, 20.0) == []
    assert bench.verdicts({"policy": _result(growth=20.0)}, 20.0) == []  # at the bound is within it
    assert bench.verdicts({"planner": _result(errors=1)}, 20.0) == ["planner (loaded): 1 of 100 requests failed"]
    assert bench.verdicts({"websocket": _result(growth=20.5)}, 20.0) == [
        "websocket: RSS grew 20.5 MB under load (bound 20 MB)"]


def test_bad_servers_are_refused_by_name(bench, capsys):
    with pytest.raises(SystemExit):
        bench.parse(["--servers", "planner,polcy"])
    assert "--servers: expected some of planner, policy, websocket, got 'planner,polcy'" in capsys.readouterr().err
