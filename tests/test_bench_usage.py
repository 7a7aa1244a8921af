"""The bench's options are checked at configure time: each bad one is a line naming the flag, the
value, what was expected and the closest valid name, and ``pytest bench`` ends with one usage
error (exit status 4) before anything is collected, written or played, never with a collection
error's traceback. ``bridgelang launch`` refuses what it sets per shard."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bridgelang.analysis.baselines import recorded_config_hashes
from bridgelang.cli import main
from bridgelang.runner import usage
from bridgelang.runner.shards import parse_shard

ROOT = Path(__file__).resolve().parents[1]
GOOD = {"--suites": "libero_goal,libero_10", "--modes": "none,cleaned", "--policy": "scripted", "--planner": "scene",
        "--policy-option": [], "--planner-option": [], "--protocol": "openvla", "--sim": "fast", "--reset": "full",
        "--shading": "protocol", "--episodes": 5,
        "--init-states": "", "--seeds": "7", "--shard": None, "--video": "none",
        "--plan-cache": "reports/plan_cache.sqlite", "--reports-dir": "reports", "--baselines-dir": "baselines",
        "--run-id": None, "--resume": None, "--gate-against": None}


def problems(**changed):
    return usage.problems({**GOOD, **{"--" + k.replace("_", "-"): v for k, v in changed.items()}},
                          recorded_config_hashes)


def test_the_defaults_and_good_values_have_no_problem():
    assert set(GOOD) == set(usage.FLAGS)
    assert problems() == []
    assert problems(shard="3/4", init_states="0,3,7", seeds="7,8,9", video="failures", plan_cache="off",
                    policy_option=["disabled_skills=push"], planner_option=["neighbours=3"], run_id="r-1.b_2",
                    modes="paper") == []


@pytest.mark.parametrize("changed, line", [
    ({"shard": "2/2"}, ("--shard 2/2: shards are 0-based, so I must be 0..1 for 2 shards (0/2 or 1/2), got I = 2; "
                       "did you mean 1/2? (the last of 2)")),
    ({"shard": "5/8"}, None),
    ({"shard": "9/8"}, "--shard 9/8: shards are 0-based, so I must be 0..7 for 8 shards (0/8, 1/8, ..., 7/8), got I = 9"),
    ({"shard": "1"}, "--shard expects I/N, shard I of N numbered from 0 (0/4 is the first of four), got '1'"),
    ({"shard": "0/0"}, "--shard 0/0: expected N, the number of shards, of at least 1, got 0"),
    ({"suites": "libero_gaol"}, ("--suites libero_gaol: unknown suite 'libero_gaol'; did you mean 'libero_goal'? "
                                "available: libero_10, ")),
    ({"suites": "libero_goal,libero_goal"}, "--suites libero_goal,libero_goal: 'libero_goal' is given twice"),
    ({"suites": ","}, "--suites ,: expected comma-separated suites, got none"),
    ({"modes": "none,cleand"}, "--modes none,cleand: unknown fusion mode 'cleand'; did you mean 'cleaned'? available: "),
    ({"shading": "shiny"}, "--shading shiny: unknown shading 'shiny'; expected one of protocol, flat"),
    ({"policy": "scriptd"}, "--policy scriptd: unknown policy 'scriptd'; did you mean 'scripted'? available: idle, "),
    ({"planner": "sceen"}, "--planner sceen: unknown planner 'sceen'; did you mean 'scene'? available: hf, none, "),
    ({"planner": "hf"}, "--planner hf: planner 'hf' needs option model_path (--planner-option model_path=...)"),
    ({"policy_option": ["disabled_skill=push"]},
     ("--policy-option disabled_skill=push: unknown policy 'scripted' option 'disabled_skill'; did you mean "
     "'disabled_skills'? its options: disabled_skills, resume")),
    ({"policy_option": ["disabled_skills"]},
     "--policy-option disabled_skills: expected KEY=VALUE, e.g. --policy-option key=value, got 'disabled_skills'"),
    ({"planner_option": ["neighbours=three"]},
     "--planner-option neighbours=three: planner 'scene' option neighbours: expected an integer, got 'three'"),
    ({"protocol": "openvl"}, "--protocol openvl: unknown protocol 'openvl'; did you mean 'openvla'? available: lerobot, openvla"),
    ({"sim": "fastest"}, "--sim fastest: unknown simulator path 'fastest'; did you mean 'fast'? available: exact, fast, stock"),
    ({"episodes": 0}, "--episodes 0: expected 1..50 (plays init states 0..N-1), got 0"),
    ({"init_states": "0,50"}, "--init-states 0,50: expected init states in 0..49, got 50"),
    ({"init_states": "0,x"}, "--init-states 0,x: expected comma-separated integers (init states), e.g. 0,3,7, got '0,x'"),
    ({"init_states": "3,3"}, "--init-states 3,3: 3 given twice: each of the init states is played once"),
    ({"seeds": "7,-1"}, "--seeds 7,-1: expected seeds of 0 or more, got -1"),
    ({"video": "failure"}, ("--video failure: unknown --video setting 'failure'; did you mean 'failures'? "
                           "available: all, failures, none")),
    ({"run_id": "my run"}, "--run-id 'my run': expected a run id: letters, digits, '.', '_' and '-'"),
    ({"gate_against": "bdb541f7"}, "--gate-against bdb541f7: expected a config hash, 12 lowercase hexadecimal digits"),
], ids=lambda x: json.dumps(x) if isinstance(x, dict) else None)
def test_a_bad_option_is_one_line_naming_it_its_value_and_what_was_expected(changed, line):
    found = problems(**changed)
    if line is None:
        assert found == []
    else:
        assert len(found) == 1 and found[0].startswith(line), found


def test_a_path_of_the_wrong_kind_is_refused(tmp_path):
    (tmp_path / "a-file").write_text("")
    assert problems(plan_cache=str(tmp_path), reports_dir=str(tmp_path / "a-file")) == [
        f"--plan-cache {tmp_path}: expected the path of a SQLite file, or off, got a directory",
        f"--reports-dir {tmp_path / 'a-file'}: expected a directory, got a file"]


def test_a_config_hash_and_a_run_id_are_looked_up_with_did_you_mean(tmp_path):
    (recorded := tmp_path / "baselines" / "recorded").mkdir(parents=True)
    (recorded / "scripted__scene__none__libero_goal__bdb541f7d602.json").write_text("{}")
    (tmp_path / "reports" / "20261218-run").mkdir(parents=True)
    (tmp_path / "reports" / "20261218-run" / "run.json").write_text("{}")
    where = {"--baselines-dir": str(tmp_path / "baselines"), "--reports-dir": str(tmp_path / "reports")}
    found = usage.problems({**GOOD, **where, "--gate-against": "bdb541f7d603", "--resume": "20261218-rnu"},
                           recorded_config_hashes)
    assert found == [
        (f"--resume 20261218-rnu: unknown run '20261218-rnu'; did you mean '20261218-run'? available: 20261218-run "
        f"(the runs in {tmp_path / 'reports'})"),
        (f"--gate-against bdb541f7d603: unknown config hash 'bdb541f7d603'; did you mean 'bdb541f7d602'? available: "
        f"bdb541f7d602 (the configurations with a baseline in {recorded})")]
    assert usage.problems({**GOOD, **where, "--resume": "20261218-run"}, recorded_config_hashes) == []
    assert usage.problems({**GOOD, **where, "--resume": "20261218-run", "--run-id": "other"}, recorded_config_hashes) == [
        "--run-id other: --resume 20261218-run continues the run it names; expected no --run-id, or the same one"]


def test_every_bad_option_is_reported_at_once():
    found = problems(shard="4/4", suites="libero_gaol", seeds="7,x", video="fail")
    assert [line.split(" ")[0] for line in found] == ["--suites", "--seeds", "--shard", "--video"]


def test_init_states_a_suite_does_not_have_name_the_option_used():
    def ten(suite):
        return 10
    assert usage.init_state_problems(["libero_goal_lan"], tuple(range(20)), ten, by_episodes=True) == [
        "--episodes 20: libero_goal_lan has 10 init states per task (0..9); expected --episodes 10 or fewer"]
    assert usage.init_state_problems(["libero_goal_lan"], (0, 12), ten, by_episodes=False) == [
        "--init-states 0,12: libero_goal_lan has 10 init states per task; expected init states in 0..9, got 12"]
    assert usage.init_state_problems(["libero_goal_lan"], (0, 9), ten, by_episodes=False) == []


def test_parse_shard_says_shards_are_0_based():
    assert parse_shard("0/1") == (0, 1) and parse_shard("2/3") == (2, 3)
    for bad, message in (("3/3", "did you mean 2/3?"), ("-1/2", "shards are 0-based"), ("a/b", "--shard expects I/N"),
                         ("0/0", "of at least 1")):
        with pytest.raises(ValueError, match=message):
            parse_shard(bad)


def bench(tmp_path, *args) -> subprocess.CompletedProcess:
    """`pytest bench` with a fresh reports directory: what it prints, and whether it wrote anything."""
    cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-p", "no:cacheprovider", "--reports-dir",
           str(tmp_path / "reports"), "--plan-cache", "off", *args]
    return subprocess.run(cmd, check=False, cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MUJOCO_GL": "egl"})


def test_pytest_bench_shard_2_of_2_is_a_usage_error_before_anything_is_played(tmp_path):
    out = bench(tmp_path, "--shard", "2/2")
    assert out.returncode == 4, out.stdout[-2000:] + out.stderr[-2000:]  # pytest's usage error
    assert ("ERROR: --shard 2/2: shards are 0-based, so I must be 0..1 for 2 shards (0/2 or 1/2), got I = 2; "
            "did you mean 1/2?") in out.stderr
    both = out.stdout + out.stderr
    assert "Traceback" not in both and "pluggy" not in both and "collecting" not in both
    assert not (tmp_path / "reports").exists()  # no run directory, no run.json, no episode


def test_pytest_bench_reports_every_bad_option_in_one_usage_error(tmp_path):
    out = bench(tmp_path, "--suites", "libero_gaol", "--modes", "none,cleand", "--planner-option", "neighbors=3",
                "--seeds", "7,7", "--video", "failure", "--run-id", "a b")
    assert out.returncode == 4, out.stdout[-2000:] + out.stderr[-2000:]
    err = out.stderr
    assert "ERROR: 6 bench options are wrong:" in err
    for line in ("--suites libero_gaol: unknown suite 'libero_gaol'; did you mean 'libero_goal'?",
                 "--modes none,cleand: unknown fusion mode 'cleand'; did you mean 'cleaned'?",
                 "--planner-option neighbors=3: unknown planner 'scene' option 'neighbors'; did you mean 'neighbours'?",
                 "--seeds 7,7: 7 given twice",
                 "--video failure: unknown --video setting 'failure'; did you mean 'failures'?",
                 "--run-id 'a b': expected a run id"):
        assert f"\n  {line}" in err, line
    assert "Traceback" not in out.stdout + err and not (tmp_path / "reports").exists()


def test_pytest_bench_help_configures_no_run(tmp_path):
    out = bench(tmp_path, "--help")
    assert out.returncode == 0 and "--shard=I/N" in out.stdout and "0-based" in out.stdout
    assert not (tmp_path / "reports").exists()


@pytest.mark.parametrize("args, message", [
    (["--shards", "0"], "--shards 0: expected the number of shards, at least 1"),
    (["--shards", "2", "--", "--suites", "libero_goal", "--shard", "0/2"],
     "--shard after --: launch gives every shard its own --shard (shard i of --shards N, numbered from 0;"),
    (["--shards", "2", "--", "--resume", "r"], "--resume after --: launch plays new shard runs"),
])
def test_launch_refuses_what_it_sets_per_shard_before_submitting(args, message, tmp_path, capsys):
    assert main(["launch", "--reports-dir", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bridgelang: error: ") and message in err
    assert not any(tmp_path.iterdir())  # no job folder: nothing was submitted
