"""The LIBERO benchmark as pytest cases: one per suite x task x init state x seed x mode.

    pytest bench -k libero_goal                 # 10 tasks x 5 init states x modes none, cleaned
    pytest bench -k "libero_spatial-t00-i00-s7-none"   # exactly one episode
    pytest bench --suites libero_10 --episodes 50 -n 2
    pytest bench -k libero_goal --gate --strict  # then gate it against baselines/recorded/
    pytest bench --resume RUN_ID                 # play only what RUN_ID has not recorded
    pytest bench --shard 1/4                     # the second of four shards (bridgelang merge joins them)
    pytest bench -k libero_goal --sequential     # stop each mode-vs-none comparison once decided
    pytest bench -k libero_goal --gate --sequential   # and each mode's comparison with its baseline
    pytest bench --suites libero_10 --delivery append,sequenced --detector oracle,stall   # the plan step by step

Each case plays one episode and appends its record to reports/<run-id>/episodes.jsonl. A case
passes when its episode was played and recorded — a success, a failure or a refusal of the
task: the benchmark measures success rates, it does not require success. It fails when the
episode ended in an error (recorded with its reason), and errors when the harness itself broke.

With ``--sequential`` the cases are played pair by pair in the sequential paired test's
stratified order (``analysis.sequential_bench``); once a comparison of a mode against ``none``
is decided, its remaining cases are reported as skipped with the decision, never as passed,
and the verdicts are printed at the end. Every decision is read from the run's store, so it is
the same with xdist as serially (it may come a few cases later there). With ``--gate`` too, each
(suite, mode) is also compared with its recorded baseline in that order, a case is skipped once
every comparison that needs it is decided, and those decisions gate the run (``analysis.gate``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from bridgelang.analysis import baselines as bl
from bridgelang.analysis.failure_modes import DEFAULT_THRESHOLDS
from bridgelang.analysis.settings import GateSettings
from bridgelang.core.case import DEFAULT_SEED, MAIN_SUITES
from bridgelang.core.errors import BackendUnavailable, StoreError
from bridgelang.core.run import RunMeta
from bridgelang.core.store import (
    RECORDS,
    check_writable,
    new_run_id,
    read_lines,
    read_meta,
    read_records,
    read_run,
    recorded_case_ids,
    repair_torn_tail,
    write_meta,
)
from bridgelang.envs import runtime
from bridgelang.envs.kept_reset import DEFAULT_RESET, RESETS
from bridgelang.envs.shading import DEFAULT_SHADING, SHADINGS
from bridgelang.envs.protocol import DEFAULT_SIM, SIM_PATHS
from bridgelang.envs.suites import n_init_states, tasks
from bridgelang.policies import POLICIES
from bridgelang.registry import UnknownNameError
from bridgelang.runner import usage
from bridgelang.runner.config import DEFAULT_EPISODES, BenchConfig, key_values, resumed
from bridgelang.runner.replay import replay_run
from bridgelang.runner.session import BenchSession, build_policy
from bridgelang.runner.shards import parse_shard, shard_cases
from bridgelang.runner.video import live_video_lines

RUN_ID_KEY = "bridgelang_run_id"
# analysis.sequential.Design's defaults (a test holds them equal), kept here so that a run without
# --sequential never imports scipy
SEQUENTIAL_ALPHA, SEQUENTIAL_EFFECT = 0.05, 0.10
STORE_FAULT = "bridgelang_store_fault"  # the user property test_episode sets on a record it could not store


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
    g.addoption("--modes", default="none,cleaned",
                help="fusion modes, comma-separated; 'paper' (the paper's six) and 'all' (the ten) name sets "
                     "(default: none,cleaned)")
    g.addoption("--delivery", default="append",
                help="how a plan reaches the policy, comma-separated: append (the paper's: once, fused), sequenced (one "
                     "subgoal at a time), sequenced_task (the task sentence and the current subgoal); none and blank "
                     "are played once, appended (default: append; docs/sequenced.md)")
    g.addoption("--detector", default="oracle",
                help="sequenced deliveries: what says a subgoal is done, comma-separated: oracle (the privileged "
                     "scene), stall (the hand's stall, non-privileged) (default: oracle)")
    g.addoption("--sequencing-option", action="append", default=[], metavar="KEY=VALUE",
                help="sequenced deliveries, repeatable: hold_steps, stall_window, stall_distance, stall_angle, stall_gripper, "
                     "on_stall (advance or replan), replan_after (steps; 0: never), max_plans")
    g.addoption("--episodes", type=int, default=DEFAULT_EPISODES, help="init states 0..N-1 (default 5)")
    g.addoption("--init-states", default="", help="explicit init states, e.g. 0,3,7 (overrides --episodes)")
    g.addoption("--seeds", default=str(DEFAULT_SEED), help="seeds, e.g. 7,8,9 (default 7)")
    g.addoption("--suites", default=",".join(MAIN_SUITES), help="suites, comma-separated (`bridgelang suites` lists them)")
    g.addoption("--protocol", default="openvla", help="evaluation protocol: openvla or lerobot")
    g.addoption("--sim", default=DEFAULT_SIM,
                help=f"simulator path: {', '.join(SIM_PATHS)} (default {DEFAULT_SIM}; stock is robosuite's own step)")
    g.addoption("--reset", default=DEFAULT_RESET,
                help=f"reset path: {', '.join(RESETS)} (default {DEFAULT_RESET}: the task's compiled model kept, the same "
                     "episodes as full, LIBERO's hard reset with the model rebuilt every episode; docs/simulator-paths.md)")
    g.addoption("--shading", default=DEFAULT_SHADING,
                help=f"camera frames: {', '.join(SHADINGS)} (default {DEFAULT_SHADING}: the frames LIBERO renders; "
                     "flat: no reflections or shadows, cheaper, other pixels, labelled in the config hash)")
    g.addoption("--run-id", default=None, help="run id (default: timestamp + random)")
    g.addoption("--resume", default=None, metavar="RUN_ID",
                help="continue run RUN_ID: skip the cases it has recorded; refused if the configuration changed")
    g.addoption("--shard", default=None, metavar="I/N", help="play only shard I of N (0-based; balanced by task)")
    g.addoption("--gate", action="store_true",
                help="after the run, gate it against the recorded baseline of its configuration (fails on a regression; "
                     "a missing baseline is written and fails the run)")
    g.addoption("--gate-against", default=None, metavar="CONFIG_HASH",
                help="gate against the baselines of another configuration (e.g. the checkpoint before)")
    g.addoption("--force-regen", action="store_true",
                help="overwrite the recorded baselines of this configuration with this run, print what changed, and fail")
    g.addoption("--baselines-dir", default="baselines", help="baselines directory (default: baselines)")
    g.addoption("--reports-dir", default="reports", help="where runs are written (default: reports)")
    g.addoption("--sequential", action="store_true",
                help="play each (suite, mode) comparison against none (with --gate: and against its baseline, which "
                     "then gates) in the sequential paired test's order and skip its remaining cases once it is "
                     "decided (docs/sequential.md)")
    g.addoption("--sequential-alpha", type=float, default=SEQUENTIAL_ALPHA,
                help=f"--sequential: false-positive rate of 'differs' (default {SEQUENTIAL_ALPHA})")
    g.addoption("--sequential-effect", type=float, default=SEQUENTIAL_EFFECT,
                help=f"--sequential: delta of 'no difference above delta', in success rate (default {SEQUENTIAL_EFFECT})")
    g.addoption("--sequential-seed", type=int, default=0,
                help="--sequential: seed of the stratified case order (default 0, as compare --order-seed)")
    g.addoption("--video", default="none", metavar="|".join(usage.VIDEO_CHOICES),
                help="MP4s of the failed (or all) cases: replayed with the camera on after the run, or, for a "
                     "camera-on policy (a VLA), filmed while played (default: none)")


def _bench_config(config) -> BenchConfig:
    if not hasattr(config, "_bridgelang_bench"):
        o = config.getoption
        try:
            config._bridgelang_bench = BenchConfig.from_options(
                suites=o("--suites"), modes=o("--modes"), episodes=o("--episodes"),
                init_states=o("--init-states"), seeds=o("--seeds"), policy=o("--policy"),
                planner=o("--planner"), protocol=o("--protocol"), sim=o("--sim"), reset=o("--reset"),
                shading=o("--shading"),
                planner_options=key_values(o("--planner-option")),
                policy_options=key_values(o("--policy-option"), "--policy-option"),
                delivery=o("--delivery"), detector=o("--detector"),
                sequencing=key_values(o("--sequencing-option"), "--sequencing-option"),
            )
        except (UnknownNameError, ValueError) as exc:
            raise pytest.UsageError(str(exc)) from None
    return config._bridgelang_bench


def _is_worker(config) -> bool:
    return hasattr(config, "workerinput")


def _run_dir(config) -> Path:
    return Path(config.getoption("--reports-dir")) / config._bridgelang_run_id


def pytest_configure(config):
    if config.option.help:  # `pytest bench --help` configures too: it must not check, build or write a run
        return
    if not _is_worker(config):  # the controller checked the options its workers are given
        _check_usage(config)
    bench = _bench_config(config)
    _check_sequential(config, bench)
    if _is_worker(config):
        config._bridgelang_run_id = config.workerinput[RUN_ID_KEY]
        index = runtime.xdist_worker_index(os.environ.get("PYTEST_XDIST_WORKER", ""))
        if index is not None:
            runtime.pin_to_core(index)
        return
    config.pluginmanager.register(StoreFaults(), StoreFaults.name)
    bench = config._bridgelang_bench = bench.with_served(_check_health(bench))
    resume = config.getoption("--resume")
    config._bridgelang_run_id = resume or config.getoption("--run-id") or new_run_id()
    try:
        write_meta(_run_dir(config), _start_meta(config, bench, resume))
    except StoreError as exc:  # a full disk or a folder not writable: said now, before any episode is played
        raise pytest.UsageError(f"{exc}; no episode was played (--reports-dir names where runs are written)") from None


def _start_meta(config, bench: BenchConfig, resume: str | None) -> RunMeta:
    """The run.json the run starts with, once its folder has taken a file and its records can be appended."""
    run_dir = _run_dir(config)
    if resume:
        meta = resumed(_resumable(run_dir, bench), tuple(config.invocation_params.args))
        config._bridgelang_resumed = len(recorded_case_ids(run_dir))  # the controller collects nothing under xdist
    elif (run_dir / RECORDS).exists():
        raise pytest.UsageError(f"run {config._bridgelang_run_id} already has records in {run_dir}; "
                                f"continue it with --resume {config._bridgelang_run_id}, or pick another --run-id")
    else:
        meta = _new_meta(config, bench)
    check_writable(run_dir)
    return meta


def _check_usage(config) -> None:
    """Every bench option, before anything is built, collected, written or played: each bad one
    named with its value, what was expected and the closest valid name (``runner.usage``), as one
    usage error (exit status 4)."""
    found = usage.problems({flag: config.getoption(flag) for flag in usage.FLAGS}, bl.recorded_config_hashes)
    if not found:  # the cheap checks passed: the suites are known, so their init states can be counted
        bench = _bench_config(config)
        found = usage.init_state_problems(bench.suites, bench.init_states, n_init_states,
                                          by_episodes=not config.getoption("--init-states"))
    if found:
        head = "" if len(found) == 1 else f"{len(found)} bench options are wrong:\n  "
        raise pytest.UsageError(head + "\n  ".join(found))


def _check_sequential(config, bench: BenchConfig) -> None:
    if not config.getoption("--sequential"):
        return
    if config.getoption("--shard"):
        raise pytest.UsageError("--sequential decides on the whole run's pairs; it cannot be combined with --shard")
    if config.getoption("--force-regen"):
        raise pytest.UsageError("--force-regen writes the baseline from every case of the run, and --sequential "
                                "skips cases once decided: regenerate without --sequential")
    from bridgelang.analysis import sequential_bench as sb  # scipy: only for sequential runs
    from bridgelang.analysis.sequential import Design

    alpha, effect = config.getoption("--sequential-alpha"), config.getoption("--sequential-effect")
    try:
        Design(alpha=alpha)
    except ValueError as exc:
        raise pytest.UsageError(f"--sequential-alpha {alpha!r}: expected a false-positive rate in (0, 1) ({exc})") from None
    try:
        Design(effect=effect)
    except ValueError as exc:
        raise pytest.UsageError(f"--sequential-effect {effect!r}: expected a difference in success rate in (0, 1) "
                                f"({exc})") from None
    try:
        sb.check_options(alpha, effect, bench.modes, gated=config.getoption("--gate"))
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None


def _new_meta(config, bench: BenchConfig) -> RunMeta:
    cache = config.getoption("--plan-cache")
    return bench.run_meta(config._bridgelang_run_id, shard=config.getoption("--shard"),
                          plan_cache=None if cache == "off" else cache, args=tuple(config.invocation_params.args),
                          failure_mode_thresholds=DEFAULT_THRESHOLDS.as_record())


def _resumable(run_dir: Path, bench: BenchConfig) -> RunMeta:
    try:
        meta = read_meta(run_dir)
    except (FileNotFoundError, ValueError) as exc:
        raise pytest.UsageError(f"--resume: {exc}") from None
    if meta.config_hash != bench.run.hash:
        changed = bench.run.differences(meta.run_config or {})
        raise pytest.UsageError(f"--resume {meta.run_id}: the configuration changed (config hash "
                                f"{meta.config_hash} -> {bench.run.hash}): " + "; ".join(changed))
    if repair_torn_tail(run_dir / RECORDS):
        print(f"resume: cut a torn last line off {run_dir / RECORDS} (the run was killed while writing it)")
    return meta


def _check_health(bench: BenchConfig) -> dict:
    """A dead backend fails the run here, with its message, instead of every episode. Returns
    what the policy's server said it hosts (the config hash names it)."""
    policy = build_policy(bench.run)
    try:
        policy.health()
        return dict(getattr(policy, "served", {}) or {})
    except BackendUnavailable as exc:
        raise pytest.UsageError(f"policy {bench.policy!r} is not available: {exc}") from None
    finally:
        policy.close()


def pytest_configure_node(node):  # xdist: every worker writes into the controller's run
    node.workerinput[RUN_ID_KEY] = node.config._bridgelang_run_id


def pytest_generate_tests(metafunc):
    if "case" in metafunc.fixturenames:
        bench = _bench_config(metafunc.config)
        cases = bench.cases(lambda s: len(tasks(s)))
        shard = metafunc.config.getoption("--shard")
        if shard:  # checked at configure time (_check_usage)
            cases = shard_cases(cases, *parse_shard(shard))
        metafunc.parametrize("case", cases, ids=[c.id for c in cases])


def _case_of(item):
    return getattr(item, "callspec", None) and item.callspec.params.get("case")


@pytest.hookimpl(trylast=True)  # after -k and -m have deselected: a sequential plan is of the cases selected
def pytest_collection_modifyitems(config, items):
    if config.getoption("--sequential"):
        _plan_sequential(config, items)
    done = recorded_case_ids(_run_dir(config)) if config.getoption("--resume") else set()
    keep, skipped = [], []
    for item in items:
        case = _case_of(item)
        if case is None:
            keep.append(item)
            continue
        if case.id in done:
            skipped.append(item)
            continue
        # a task's episodes on one worker, so its env is reused; sequentially a pair's, played in order
        group = _pair_group(case) if config.getoption("--sequential") else case.task_key
        item.add_marker(pytest.mark.xdist_group(group))
        keep.append(item)
    if skipped:
        config.hook.pytest_deselected(items=skipped)
        items[:] = keep


def _pair_group(case) -> str:
    return "{}-t{:02d}-i{:02d}-s{}".format(*case.pair_key)


def _plan_sequential(config, items) -> None:
    """Order the items pair by pair in the sequential test's order and write the plan the
    skips and the summary read (every process that collects writes the same plan)."""
    from bridgelang.analysis import sequential_bench as sb

    cases = [c for c in (_case_of(i) for i in items) if c is not None]
    baseline = _baseline_outcomes(config, cases) if config.getoption("--gate") else {}
    plan = sb.make_plan(cases, config.getoption("--sequential-alpha"), config.getoption("--sequential-effect"),
                        config.getoption("--sequential-seed"), baseline)
    rank = {c: n for n, c in enumerate(sb.play_order(cases, plan))}
    items.sort(key=lambda item: rank.get(_case_of(item), len(rank)))
    config._bridgelang_sequential = plan
    sb.write_plan(_run_dir(config), plan)


def _baseline_outcomes(config, cases) -> dict:
    """--gate --sequential: the recorded baseline's outcomes of the run's configuration (its
    run.json, written by the controller before any worker collects), arm A of the gate's
    comparisons; a suite without a baseline has none (the gate fails on it at the end)."""
    meta = read_meta(_run_dir(config))
    try:
        return bl.recorded_outcomes(Path(config.getoption("--baselines-dir")), meta, sorted({c.suite for c in cases}),
                                    config.getoption("--gate-against"))
    except bl.BaselineError as exc:
        raise pytest.UsageError(f"--gate --sequential: {exc}") from None


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """--sequential: skip a case whose comparison the recorded episodes have decided."""
    plan = getattr(item.config, "_bridgelang_sequential", None)
    case = _case_of(item)
    if plan is None or case is None:
        return
    from bridgelang.analysis import sequential_bench as sb

    path = _run_dir(item.config) / RECORDS
    outcomes = sb.outcomes_of(read_lines(path, while_written=True)) if path.exists() else {}
    reason = sb.skip_reason(case, plan, sb.decisions(plan, outcomes))
    if reason is not None:
        pytest.skip(reason)


@pytest.fixture(scope="session")
def bench_session(pytestconfig):
    cache = pytestconfig.getoption("--plan-cache")
    session = BenchSession(_bench_config(pytestconfig), pytestconfig._bridgelang_run_id,
                           Path(pytestconfig.getoption("--reports-dir")), None if cache == "off" else Path(cache),
                           video=pytestconfig.getoption("--video"))
    yield session
    session.close()


class StoreFaults:
    """The controller's note of the first record that could not be stored, read from the report
    of the case that hit it (a worker's reports reach the controller under xdist too)."""

    name = "bridgelang-store-faults"

    def __init__(self):
        self.fault = None

    def pytest_runtest_logreport(self, report):
        for key, value in report.user_properties:
            if key == STORE_FAULT and self.fault is None:
                self.fault = value


def pytest_sessionfinish(session, exitstatus):
    """On the controller, once every episode is recorded: replay videos, then the gate. With
    --gate (or --force-regen) the gate decides the exit status; without it the verdict is printed
    when a baseline of the configuration exists."""
    config = session.config
    if _is_worker(config) or config.option.collectonly:
        return
    run_dir = _run_dir(config)
    fault = config.pluginmanager.get_plugin(StoreFaults.name).fault
    if fault is not None:  # the run stopped part-way: neither videos nor a gate of it
        if config.getoption("--gate") or config.getoption("--force-regen"):
            config._bridgelang_gate = [("gate: not run: the run stopped before its end (bridgelang store, above, "
                                        "says why); gate it once --resume has completed it")]
        return
    if not recorded_case_ids(run_dir):
        if config.getoption("--gate") or config.getoption("--force-regen"):
            config._bridgelang_gate = ["gate: no episodes were recorded; nothing to gate"]
            session.exitstatus = pytest.ExitCode.TESTS_FAILED
        return
    if config.getoption("--video") != "none":
        if POLICIES.factory(_bench_config(config).policy).info.needs_cameras:  # filmed while played
            config._bridgelang_videos = live_video_lines(run_dir)
        else:
            config._bridgelang_videos = replay_run(run_dir, which=config.getoption("--video"))
    _gate(session, config, run_dir)


def _gate(session, config, run_dir: Path) -> None:
    enforce, regen = config.getoption("--gate"), config.getoption("--force-regen")
    baselines_dir, against = Path(config.getoption("--baselines-dir")), config.getoption("--gate-against")
    if not (enforce or regen):
        meta, records = read_run(run_dir)
        if not any(bl.find_baseline(baselines_dir, k, against) for k in bl.keys_of_run(records, meta)):
            return
    # --strict is pytest's own flag (it also turns on pytest's strict mode); with --gate it fails on any flip
    settings = GateSettings(strict=bool(config.getoption("strict")))
    from bridgelang.analysis.gate import gate_run, save_gate  # scipy and statsmodels: the controller's, at the end

    plan = None
    if config.getoption("--sequential"):
        from bridgelang.analysis import sequential_bench as sb

        plan = sb.read_plan(run_dir)
    result = gate_run(run_dir, baselines_dir, settings, force_regen=regen, against=against,
                      write_missing=enforce or regen, sequential=plan)
    save_gate(result, run_dir)
    lines = result.lines()
    if not (enforce or regen):
        lines[-1] += " (informational: pass --gate to make the run's exit status follow it)"
    config._bridgelang_gate = lines
    if result.failed and (enforce or regen):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _is_worker(config):
        return
    tr, path = terminalreporter, _run_dir(config) / RECORDS
    records = read_records(path) if path.exists() else []
    fault = config.pluginmanager.get_plugin(StoreFaults.name).fault
    if fault is not None:
        tr.section("bridgelang store")
        tr.write_line(f"stopped: {fault}")
        tr.write_line(f"recorded before it, whole and readable: {len(records)} episodes in {path}")
    if records:
        _results_summary(tr, config, path, records)
    gate = getattr(config, "_bridgelang_gate", None)
    if gate is not None and (records or fault is not None):
        tr.section("bridgelang gate")
        for line in gate:
            tr.write_line(line)


def _results_summary(tr, config, path: Path, records) -> None:
    from bridgelang.analysis import summary  # scipy and statsmodels: the controller's, at the end

    tr.section("bridgelang results")
    if getattr(config, "_bridgelang_resumed", 0):
        tr.write_line(f"resumed: {config._bridgelang_resumed} cases were already recorded and were not played again")
    for line in summary.short_form(records):
        tr.write_line(line)
    tr.write_line(f"records: {path} ({len(records)} episodes); config {records[-1].config_hash}; "
                  f"versions: {json.dumps(records[-1].versions)}")
    for line in getattr(config, "_bridgelang_videos", None) or []:
        tr.write_line(line)
    if config.getoption("--sequential"):
        _sequential_summary(tr, config, records)


def _sequential_summary(tr, config, records) -> None:
    from bridgelang.analysis import sequential_bench as sb

    plan = sb.read_plan(_run_dir(config))  # written where the cases were collected (the workers, under xdist)
    tr.section("bridgelang sequential")
    if plan is None or not plan.comparisons:
        tr.write_line("sequential: no comparison against none among the cases played")
        return
    outcomes = {r.case_id: r.succeeded for r in records}
    for line in sb.summary_lines(plan, outcomes):
        tr.write_line(line)
