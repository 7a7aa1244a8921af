"""The command line: its documented command list is its own help, and bad input ends in a clear
message and exit status 2 (a pytest usage error from the bench), never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bridgelang.cli import build_parser, docs

ROOT = Path(__file__).resolve().parents[1]


def bridgelang(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridgelang", *args], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)


def test_the_documented_command_list_is_the_parsers_help():
    assert docs.PAGE.read_text() == docs.page(), "docs/cli.md is stale: run `python -m bridgelang.cli.docs`"
    shown = bridgelang("--help")
    assert shown.returncode == 0 and shown.stdout.strip() in docs.PAGE.read_text()
    commands = docs.subparsers(build_parser())
    assert len(commands) == 26 and all(f"\n## {name}\n" in docs.PAGE.read_text() for name in commands)


@pytest.mark.parametrize("args, message", [
    (["serve-policy", "standin-image", "--policy-option", "latency=5"],
     "unknown policy 'standin-image' option 'latency'; did you mean 'latency_ms'? its options: latency_ms, center_crop"),
    (["serve-policy", "standin-image", "--policy-option", "latency_ms=five"],
     "policy 'standin-image' option latency_ms: expected a number, got 'five'"),
    (["serve-policy", "standin-image", "--policy-option", "center_crop"], "--policy-option expects KEY=VALUE, got 'center_crop'"),
    (["plan", "--suite", "libero_goal", "--planner-option", "neighbors=3"],
     "unknown planner 'scene' option 'neighbors'; did you mean 'neighbours'? its options: neighbours"),
    (["plan", "--suite", "libero_goal", "--planner", "hf"], "planner 'hf' needs option model_path"),
    (["plan", "--suite", "libero_gaol"], "unknown suite 'libero_gaol'; did you mean 'libero_goal'?"),
    (["serve-planner", "--max-queue", "0"], "--max-queue must be >= 1, got 0"),
    (["serve-planner", "--planner", "scene"], "planner 'scene' cannot be served: it reads the simulator's privileged scene"),
    (["serve-planner", "--planner", "none"], "planner 'none' writes no plan: there is nothing to serve"),
], ids=["unknown-policy-option", "bad-value", "no-equals", "unknown-planner-option", "missing-required", "unknown-suite",
        "no-queue", "serve-privileged-planner", "serve-no-planner"])
def test_bad_input_is_one_line_and_exit_status_2(args, message):
    out = bridgelang(*args)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.startswith("bridgelang: error: ") and message in out.stderr and "Traceback" not in out.stderr


def test_the_bench_refuses_a_bad_option_as_a_usage_error_before_playing():
    out = subprocess.run([sys.executable, "-m", "pytest", "bench", "--collect-only", "-q", "-p", "no:cacheprovider",
                          "--policy", "openpi", "--policy-option", "replan_steps=five"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 4, out.stdout + out.stderr  # pytest's usage error
    assert "policy 'openpi' option replan_steps: expected an integer, got 'five'" in out.stderr
    assert "Traceback" not in out.stderr
