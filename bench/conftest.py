"""The LIBERO benchmark as pytest cases: one per suite x task x init state x seed x mode.

    pytest bench -k libero_goal                 # 10 tasks x 5 init states x modes none, cleaned
    pytest bench -k "libero_spatial-t00-i00-s7-none"   # exactly one episode
    pytest bench --suites libero_10 --episodes 50 -n 2
    pytest bench -k libero_goal --gate          # then gate it against baselines/recorded/

Each case plays one episode and appends its record to reports/<run-id>/episodes.jsonl. A case
passes when its episode ran and was recorded, success or not; it fails when the episode
ended in an error (recorded with its reason), and errors when the harness itself broke.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bridgelang.core.config import DEFAULT_EPISODES, DEFAULT_SEED, BenchConfig, planner_options
from bridgelang.envs.suites import MAIN_SUITES, tasks
from bridgelang.registry import UnknownNameError
from bridgelang.core.record import git_commit, new_run_id, read_records, versions

RUN_ID_KEY = "bridgelang_run_id"


def pytest_addoption(parser):
    g = parser.getgroup("bridgelang", "bridgelang benchmark")
    g.addoption("--policy", default="scripted", help="policy backend name (default: scripted)")
    g.addoption("--planner", default="scene", help="planner backend name (default: scene, oracle perception)")
    g.addoption("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                help="planner option, repeatable, e.g. model_path=/models/qwen (hf) or base_url=... (openai)")
    g.addoption("--policy-option", action="append", default=[], metavar="KEY=VALUE",
                help="policy option, repeatable, e.g. disabled_skills=push (scripted: plants a regression)")
    g.addoption("--plan-cache", default="reports/plan_cache.sqlite",
                help="SQLite plan cache shared by runs (default: reports/plan_cache.sqlite); 'off' disables it")
    g.addoption("--modes", default="none,cleaned", help="fusion modes, comma-separated, or 'all' (default: none,cleaned)")
    g.addoption("--episodes", type=int, default=DEFAULT_EPISODES, help="init states 0..N-1 (default 5)")
    g.addoption("--init-states", default="", help="explicit init states, e.g. 0,3,7 (overrides --episodes)")
    g.addoption("--seeds", default=str(DEFAULT_SEED), help="seeds, e.g. 7,8,9 (default 7)")
    g.addoption("--suites", default=",".join(MAIN_SUITES), help="suites, comma-separated")
    g.addoption("--protocol", default="openvla", help="evaluation protocol: openvla or lerobot")
    g.addoption("--run-id", default=None, help="run id (default: timestamp + random)")
    g.addoption("--gate", action="store_true",
                help="after the run, gate it against the recorded baseline of its configuration (fails on a regression; "
                     "a missing baseline is written and fails the run)")
    g.addoption("--force-regen", action="store_true",
                help="overwrite the recorded baselines of this configuration with this run, printing what changed")
    g.addoption("--baselines-dir", default="baselines", help="baselines directory (default: baselines)")
    g.addoption("--reports-dir", default="reports", help="where runs are written (default: reports)")


def _bench_config(config) -> BenchConfig:
    if not hasattr(config, "_bridgelang_bench"):
        o = config.getoption
        try:
            config._bridgelang_bench = BenchConfig.from_options(
                suites=o("--suites"), modes=o("--modes"), episodes=o("--episodes"),
                init_states=o("--init-states"), seeds=o("--seeds"), policy=o("--policy"),
                planner=o("--planner"), protocol=o("--protocol"),
                planner_options=planner_options(o("--planner-option")),
                policy_options=planner_options(o("--policy-option"), "--policy-option"),
            )
        except (UnknownNameError, ValueError) as exc:
            raise pytest.UsageError(str(exc)) from None
    return config._bridgelang_bench


def _is_worker(config) -> bool:
    return hasattr(config, "workerinput")


def pytest_configure(config):
    bench = _bench_config(config)
    if _is_worker(config):
        config._bridgelang_run_id = config.workerinput[RUN_ID_KEY]
        return
    config._bridgelang_run_id = config.getoption("--run-id") or new_run_id()
    run_dir = Path(config.getoption("--reports-dir")) / config._bridgelang_run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    from bridgelang.analysis.failure_modes import DEFAULT_THRESHOLDS

    meta = {"run_id": config._bridgelang_run_id, "commit": git_commit(), "config": bench.as_record(), "versions": versions(),
            "failure_mode_thresholds": DEFAULT_THRESHOLDS.as_record(), "args": config.invocation_params.args}
    (run_dir / "run.json").write_text(json.dumps(meta, indent=2, default=str))


def pytest_configure_node(node):  # xdist: every worker writes into the controller's run
    node.workerinput[RUN_ID_KEY] = node.config._bridgelang_run_id


def pytest_generate_tests(metafunc):
    if "case" in metafunc.fixturenames:
        cases = _bench_config(metafunc.config).cases(lambda s: len(tasks(s)))
        metafunc.parametrize("case", cases, ids=[c.id for c in cases])


def pytest_collection_modifyitems(config, items):
    for item in items:
        case = getattr(item, "callspec", None) and item.callspec.params.get("case")
        if case is not None:  # keep a task's episodes on one worker, so its env is reused
            item.add_marker(pytest.mark.xdist_group(case.task_key))


@pytest.fixture(scope="session")
def bench_session(pytestconfig):
    from bridgelang.runner.session import BenchSession

    cache = pytestconfig.getoption("--plan-cache")
    session = BenchSession(_bench_config(pytestconfig), pytestconfig._bridgelang_run_id,
                           Path(pytestconfig.getoption("--reports-dir")), None if cache == "off" else Path(cache))
    yield session
    session.close()


def pytest_sessionfinish(session, exitstatus):
    """The gate runs on the controller once every episode is recorded; it can fail the run."""
    config = session.config
    if _is_worker(config) or config.option.collectonly or not (config.getoption("--gate") or config.getoption("--force-regen")):
        return
    from bridgelang.analysis.gate import GateSettings, gate_run, save_gate

    run_dir = Path(config.getoption("--reports-dir")) / config._bridgelang_run_id
    if not (run_dir / "episodes.jsonl").exists():
        config._bridgelang_gate = ["gate: no episodes were recorded; nothing to gate"]
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        return
    # --strict is pytest's own flag (it also turns on pytest's strict mode); with --gate it fails on any flip
    result = gate_run(run_dir, Path(config.getoption("--baselines-dir")), GateSettings(strict=bool(config.getoption("strict"))),
                      force_regen=config.getoption("--force-regen"))
    save_gate(result, run_dir)
    config._bridgelang_gate = result.lines()
    if result.failed and not config.getoption("--force-regen"):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _is_worker(config):
        return
    from bridgelang.analysis import summary

    path = Path(config.getoption("--reports-dir")) / config._bridgelang_run_id / "episodes.jsonl"
    if not path.exists():
        return
    records = read_records(path)
    tr = terminalreporter
    tr.section("bridgelang results")
    for line in summary.short_form(records):
        tr.write_line(line)
    tr.write_line(f"records: {path} ({len(records)} episodes); versions: {json.dumps(records[0]['versions'])}")
    gate = getattr(config, "_bridgelang_gate", None)
    if gate is not None:
        tr.section("bridgelang gate")
        for line in gate:
            tr.write_line(line)
