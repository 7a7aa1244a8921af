"""``pytest bench --sequential`` (``analysis.sequential_bench`` and the bench plugin), on stand-in
outcomes: no simulator. The plugin's own runs play a stand-in session (named as one below) in
place of ``BenchSession``; everything else is the bench plugin as `pytest bench` loads it."""

import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bridgelang.analysis import sequential_bench as sb
from bridgelang.analysis.sequential import Design, run_pairs, stratified_order
from bridgelang.core.case import Case

ROOT = Path(__file__).resolve().parents[1]


def _cases(modes=("none", "cleaned", "raw"), tasks=range(10), inits=range(3)):
    return [Case("libero_goal", t, i, 7, m) for t in tasks for i in inits for m in modes]


def _script(case: Case) -> bool:
    """The stand-in outcomes: none and raw always succeed, cleaned always fails (a break per pair)."""
    return case.mode != "cleaned"


def test_the_plan_plays_pairs_in_the_compare_commands_order_none_first():
    cases = _cases()
    plan = sb.make_plan(cases, 0.05, 0.10, seed=0)
    assert [(c.suite, c.mode) for c in plan.comparisons] == [("libero_goal", "cleaned"), ("libero_goal", "raw")]
    keys = {c.pair_key for c in cases}
    assert plan.comparisons[0].order == tuple(stratified_order(keys, 0))  # what compare --sequential feeds
    order = sb.play_order(cases, plan)
    first = plan.comparisons[0].order[0]
    assert [c.id for c in order[:3]] == [Case(*first, m).id for m in ("none", "cleaned", "raw")]
    assert sorted(order) == sorted(cases)
    assert sb.SequentialPlan.from_dict(plan.to_dict()) == plan


def test_the_decision_is_the_serial_one_whatever_order_the_records_arrive_in():
    cases = _cases()
    plan = sb.make_plan(cases, 0.05, 0.10, seed=0)
    cleaned = plan.comparisons[0]
    serial = run_pairs({k: True for k in cleaned.order}, {k: False for k in cleaned.order},
                       Design(max_pairs=len(cleaned.order)), seed=0)
    assert serial.label == "differs (B worse)" and serial.pairs == 8
    # every pair but the 3rd recorded (another worker still plays it): the prefix stops there, undecided
    outcomes = {c.id: _script(c) for c in cases if c.pair_key != cleaned.order[2]}
    held = sb.decide(cleaned, plan.design(cleaned), outcomes)
    assert not held.stopped and held.pairs == 2
    assert sb.skip_reason(Case(*cleaned.order[20], "cleaned"), plan, sb.decisions(plan, outcomes)) is None
    outcomes.update({c.id: _script(c) for c in cases})  # it arrives: the same decision as serially
    decided = sb.decisions(plan, outcomes)
    assert decided[cleaned] == serial
    reason = sb.skip_reason(Case(*cleaned.order[20], "cleaned"), plan, decided)
    assert reason == "sequential: cleaned vs none on libero_goal decided 'differs (B worse)' after 8 pairs"
    # after 10 pairs raw (never discordant) still runs, so none's cases are still needed
    first_ten = {c.id: _script(c) for c in cases if c.pair_key in cleaned.order[:10]}
    midway = sb.decisions(plan, first_ten)
    assert midway[cleaned] == serial and not midway[plan.comparisons[1]].stopped
    assert sb.skip_reason(Case(*cleaned.order[20], "none"), plan, midway) is None
    assert sb.skip_reason(Case(*cleaned.order[20], "cleaned"), plan, midway) == reason


def test_a_none_case_is_skipped_only_once_every_comparison_of_its_suite_is_decided():
    cases = _cases(modes=("none", "cleaned"))
    plan = sb.make_plan(cases, 0.05, 0.10, seed=0)
    decided = sb.decisions(plan, {c.id: _script(c) for c in cases})
    key = plan.comparisons[0].order[-1]
    assert sb.skip_reason(Case(*key, "none"), plan, decided).endswith("decided 'differs (B worse)' after 8 pairs")


def test_bad_options_are_refused_naming_the_value():
    with pytest.raises(ValueError, match="alpha must be in"):
        sb.check_options(1.5, 0.1, ("none", "cleaned"))
    with pytest.raises(ValueError, match="--modes must hold none and at least one other mode, got none"):
        sb.check_options(0.05, 0.1, ("none",))


def test_the_plugin_defaults_are_the_designs():
    sys.path.insert(0, str(ROOT))
    from bench import conftest as plugin

    assert (plugin.SEQUENTIAL_ALPHA, plugin.SEQUENTIAL_EFFECT) == (Design.alpha, Design.effect)


STANDIN_CONFTEST = '''
import os
import sys
sys.path.insert(0, {root!r})
from bench.conftest import *  # noqa: F401,F403 - the bench plugin itself: options, hooks, fixtures
import pytest
from bench.conftest import _run_dir
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.store import RECORDS, append_record


FAILING_MODES = os.environ.get("STANDIN_FAILING_MODES", "cleaned").split(",")


class StandInSession:
    """A stand-in for BenchSession (no simulator): every mode succeeds but those that
    STANDIN_FAILING_MODES names (default: cleaned fails); each record is appended to the run's
    store as the real session appends it."""

    config_hash = "standin"

    def __init__(self, records_path):
        self.records_path = records_path

    def run(self, case):
        record = EpisodeRecord(case.suite, case.task_id, case.init_state, case.seed, case.mode,
                               run_id="standin", config_hash=self.config_hash, success=case.mode not in FAILING_MODES)
        append_record(self.records_path, record)
        return record


@pytest.fixture(scope="session")
def bench_session(pytestconfig):
    yield StandInSession(_run_dir(pytestconfig) / RECORDS)
'''


def _bench(tmp_path, run_id, *args, failing_modes="cleaned"):
    where = tmp_path / "standin_bench"
    if not where.exists():
        where.mkdir()
        (where / "conftest.py").write_text(textwrap.dedent(STANDIN_CONFTEST.format(root=str(ROOT))))
        shutil.copy(ROOT / "bench" / "test_libero.py", where / "test_libero.py")
    cmd = [sys.executable, "-m", "pytest", str(where), "-q", "-rs", "-p", "no:cacheprovider", "--rootdir", str(where),
           "--reports-dir", str(tmp_path / "reports"), "--run-id", run_id, "--suites", "libero_goal",
           "--modes", "none,cleaned,raw", "--episodes", "3", "--plan-cache", "off", *args]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STANDIN_FAILING_MODES": failing_modes}
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=900, env=env, cwd=tmp_path)


def _verdicts(out: str) -> list[str]:
    return [line for line in out.splitlines() if re.match(r"(cleaned|raw) vs none on libero_goal: ", line)]


def test_bench_sequential_skips_a_decided_comparisons_cases_serially_and_under_xdist(tmp_path):
    serial = _bench(tmp_path, "serial", "--sequential")
    assert serial.returncode == 0, serial.stdout[-3000:] + serial.stderr[-3000:]
    # cleaned breaks every pair: decided after 8 of 30; raw never differs: played to the cap, so none's cases too
    assert "68 passed, 22 skipped" in serial.stdout
    assert serial.stdout.count("sequential: cleaned vs none on libero_goal decided 'differs (B worse)' after 8 pairs") >= 1
    verdicts = _verdicts(serial.stdout)
    assert verdicts == [("cleaned vs none on libero_goal: differs (B worse): stopped after 8 pairs (0 fixes, 8 breaks); "
                         "8 of 30 pairs played"),
                        ("raw vs none on libero_goal: undecided: stopped after 30 pairs (0 fixes, 0 breaks); "
                         "30 of 30 pairs played")]
    records = (tmp_path / "reports" / "serial" / "episodes.jsonl").read_text().splitlines()
    assert len(records) == 68  # a skipped case is never recorded, never passed
    parallel = _bench(tmp_path, "xdist", "--sequential", "-n", "2")
    assert parallel.returncode == 0, parallel.stdout[-3000:] + parallel.stderr[-3000:]
    skipped = int(re.search(r"(\d+) skipped", parallel.stdout).group(1))
    passed = int(re.search(r"(\d+) passed", parallel.stdout).group(1))
    assert passed + skipped == 90 and 1 <= skipped <= 22  # it may stop later than serially, never earlier
    assert [v.split(";")[0] for v in _verdicts(parallel.stdout)] == [v.split(";")[0] for v in verdicts]
    assert "torn last line" not in parallel.stderr


def test_bench_sequential_refuses_bad_options_at_configure_time(tmp_path):
    out = _bench(tmp_path, "bad", "--sequential", "--sequential-alpha", "1.5", "--collect-only")
    assert out.returncode == 4 and "--sequential-alpha 1.5: expected a false-positive rate in (0, 1)" in out.stderr
    out = _bench(tmp_path, "bad2", "--sequential", "--sequential-effect", "0", "--collect-only")
    assert out.returncode == 4 and "--sequential-effect 0.0: expected a difference in success rate" in out.stderr
    out = _bench(tmp_path, "bad3", "--sequential", "--modes", "none", "--collect-only")
    assert out.returncode == 4 and "--modes must hold none and at least one other mode" in out.stderr
    out = _bench(tmp_path, "bad4", "--sequential", "--shard", "0/2", "--collect-only")
    assert out.returncode == 4 and "cannot be combined with --shard" in out.stderr
