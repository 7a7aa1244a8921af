"""baselines/sequenced/summary.json from compact delivery runs: stand-in runs (no simulator)."""

import json
from pathlib import Path

import pytest

from bridgelang.analysis import delivery_summary as ds
from bridgelang.core.record import SequencedLog
from bridgelang.core.store import append_record
from bridgelang.runner.config import RunConfig
from tests.factories import record

ROOT = Path(__file__).resolve().parents[1]
ORACLE, STALL = "cleaned-sequenced_oracle", "cleaned-sequenced_stall"


def _log(detector, calls):
    kind = "oracle" if detector == "oracle" else "non-privileged"
    return SequencedLog("sequenced", detector, kind, plans=[{"step": 60 * i, "latency_s": 0.01} for i in range(calls)],
                        instructions=[{"step": 0, "text": "grasp bowl."}])


def _run(root, run_id, rows):
    """(task, seed, mode, success[, planner calls]) on libero_10 init state 0."""
    rc = RunConfig(policy="learned-state", policy_options={"checkpoint": "subgoal-segments"})
    (root / run_id).mkdir(parents=True)
    (root / run_id / "run.json").write_text(json.dumps({"run_id": run_id, "commit": "abc1234", "config_hash": rc.hash,
                                                        "run_config": rc.as_record(), "versions": {"cpu_class": "x"}}))
    for task, seed, mode, ok, *calls in rows:
        detector = mode.rpartition("_")[2] if "sequenced" in mode else None
        append_record(root / run_id / "episodes.jsonl", record(
            run_id=run_id, suite="libero_10", task_id=task, init_state=0, seed=seed, mode=mode, success=ok,
            policy="learned-state", policy_kind="learned (privileged state, not vision)", planner="scene",
            planner_kind="oracle-perception", config_hash=rc.hash, trajectory_hash=f"{task}{mode}{seed}",
            plan_status=None if mode == "none" else "ok",
            sequenced=_log(detector, calls[0]) if detector else None))
    return root / run_id


def _runs(tmp_path):
    # 10 tasks: none succeeds on 0-3; cleaned on 0-1 (2 breaks); oracle-sequenced on 0-6 (3 fixes
    # against none, 5 against cleaned); stall-sequenced on 0-3 and 9, two planner calls on odd tasks
    rows = [(t, 7, "none", t < 4) for t in range(10)] + [(t, 7, "cleaned", t < 2) for t in range(10)]
    rows += [(t, 7, ORACLE, t < 7, 1) for t in range(10)] + [(t, 7, STALL, t < 4 or t == 9, 1 + t % 2) for t in range(10)]
    replay = [(t, 8, "none", t < 3) for t in range(10)]
    return [_run(tmp_path, "arms", rows), _run(tmp_path, "replay", replay)]


def test_the_summary_holds_each_detectors_pairs_rates_tests_and_planner_calls(tmp_path):
    ds.record_delivery_runs(_runs(tmp_path), "learned-state-subgoal-segments", tmp_path / "runs")
    s = ds.summary(ds.read_delivery_runs(tmp_path / "runs"))
    entry = s["policies"]["learned-state-subgoal-segments"]
    assert entry["none"]["rate"] == 0.4 and entry["append"]["cleaned"]["rate"] == 0.2
    oracle, stall = entry["oracle"], entry["stall"]
    assert (oracle["pairs"], oracle["rate"], oracle["detector_kind"]) == (10, 0.7, "oracle")
    assert oracle["vs_none"] == {"pairs": 10, "fixes": 3, "breaks": 0, "p": 0.25}
    assert (oracle["vs_append"]["fixes"], oracle["vs_append"]["breaks"]) == (5, 0)
    assert stall["detector_kind"] == "non-privileged" and stall["planner_calls_per_episode"] == 1.5
    assert stall["episodes_replanned"] == 5 and (stall["vs_none"]["fixes"], stall["vs_none"]["breaks"]) == (1, 0)
    assert entry["null_flips"] == {"flips": 1, "pairs": 10} and s["commit"] == "abc1234"
    written = ds.write_summary(tmp_path / "runs", tmp_path / "summary.json")
    assert json.loads(written.read_text()) == json.loads(json.dumps(s))


def test_a_delivery_run_keeps_each_episodes_sequenced_log(tmp_path):
    path = ds.record_delivery_runs(_runs(tmp_path), "x", tmp_path / "runs")
    episodes = json.loads(path.read_text())["episodes"]
    stalled = [e for e in episodes if e["mode"] == STALL and e["task_id"] == 1]
    assert stalled[0]["sequenced"]["detector"] == "stall" and len(stalled[0]["sequenced"]["plans"]) == 2
    _, records = ds.read_delivery_runs(tmp_path / "runs")["x"]
    assert sum(r.planner_calls for r in records if r.mode == STALL) == 15


def test_the_committed_summary_is_what_its_command_makes_from_the_committed_runs():
    runs = ROOT / ds.RUNS_DIR
    if not (ROOT / ds.SUMMARY).exists():
        pytest.fail(f"{ds.SUMMARY} is not committed: write it with `bridgelang delivery summary`")
    assert json.loads((ROOT / ds.SUMMARY).read_text()) == json.loads(json.dumps(ds.summary(ds.read_delivery_runs(runs))))
