import json

import pytest

from bridgelang.analysis.stats import Rate, wilson
from bridgelang.analysis.summary import labels, rates_by, suite_mode_table
from bridgelang.core.record import EpisodeRecord, versions
from bridgelang.core.store import append_record, read_records
from tests.factories import record


def test_wilson_matches_known_values():
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson(0, 10)[0] == 0.0 and wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson(10, 10)[1] == pytest.approx(1.0) and wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="11/10"):
        wilson(11, 10)


def test_rate_prints_trials_and_interval():
    assert str(Rate(8, 10)) == "8/10 = 80.0% [49.0, 94.3]"


def test_records_carry_the_schema_and_versions(tmp_path):
    path = tmp_path / "run" / "episodes.jsonl"
    append_record(path, record(success=True, steps=12))
    append_record(path, record(init_state=1))
    rows = read_records(path)
    need = {"run_id", "case_id", "config_hash", "suite", "task_id", "task", "init_state", "seed", "mode", "policy",
            "planner", "instruction", "success", "steps", "status", "error", "trajectory_hash", "scene_seed", "plan_s",
            "policy_s", "sim_s", "wall_s", "versions", "started_at"}
    written = json.loads(path.read_text().splitlines()[0])
    assert need <= set(written) and "video" not in written  # a video link is added when read, not recorded
    assert isinstance(rows[0], EpisodeRecord) and rows[0] == record(success=True, steps=12)  # read back as written
    assert rows[0].succeeded and rows[1].init_state == 1 and rows[1].case_id == "libero_goal-t00-i01-s7-none"
    assert {"bridgelang", "mujoco", "robosuite", "libero", "python"} <= set(versions())


def test_the_record_is_the_one_definition_of_success_error_and_refusal():
    ok, failed = record(success=True), record(success=False)
    error, refused = record(success=True, status="error", error="boom"), record(status="refused", error="no verb 'stack'")
    assert [r.succeeded for r in (ok, failed, error, refused)] == [True, False, False, False]
    assert (error.is_error, refused.is_error, refused.is_refused) == (True, False, True)
    with pytest.raises(ValueError, match="episode status 'crashed'"):
        record(status="crashed")
    with pytest.raises(ValueError, match=r"unknown fields \['sucess'\]"):
        EpisodeRecord.from_dict({**json.loads(ok.to_json()), "sucess": True})


def test_a_torn_last_line_is_skipped_and_cut_off_before_the_next_append(tmp_path, capsys):
    from bridgelang.core.store import repair_torn_tail

    path = tmp_path / "episodes.jsonl"
    append_record(path, record(init_state=0))
    with open(path, "a") as fh:
        fh.write(record(init_state=1).to_json()[:40])  # a kill in the middle of a write
    assert [r.init_state for r in read_records(path)] == [0] and "torn last line" in capsys.readouterr().err
    assert repair_torn_tail(path) and not repair_torn_tail(path)
    append_record(path, record(init_state=2))
    assert [r.init_state for r in read_records(path)] == [0, 2]


def test_a_torn_line_is_named(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_text(record().to_json() + "\n{not json\n" + record(init_state=1).to_json() + "\n")
    with pytest.raises(ValueError, match=r"episodes.jsonl:2: not a JSON record"):
        read_records(path)


def test_summary_table_counts_and_labels_reference_policies():
    rows = [record(success=s, init_state=i) for i, s in enumerate([True, True, False])]
    rows.append(record(status="error", error="boom", init_state=3))
    assert rates_by(rows, ("suite", "mode"))[("libero_goal", "none")] == Rate(2, 4)
    table = suite_mode_table(rows)
    assert "2/4" in table and "50.0%" in table and "[15.0, 85.0]" in table
    assert "reference policy, not a VLA" in labels(rows)


def test_table_joins_runs_of_different_cases_and_refuses_a_case_twice(tmp_path, capsys):
    from bridgelang.cli import main

    def run(name, suite, n, ok):
        path = tmp_path / name / "episodes.jsonl"
        for i in range(n):
            append_record(path, record(suite=suite, init_state=i, success=i < ok, steps=10))
        return str(path.parent)

    goal, spatial = run("goal", "libero_goal", 4, 3), run("spatial", "libero_spatial", 2, 2)
    out = tmp_path / "table"
    assert main(["table", goal, spatial, "--out", str(out), "--commit", "abc1234"]) == 0
    body = json.loads(out.with_suffix(".json").read_text())
    assert body["source_run"] == "goal + spatial" and [s["episodes"] for s in body["sources"]] == [4, 2]
    assert "3/4" in body["suites"] and "2/2" in body["suites"]
    assert main(["table", goal, goal, "--out", str(out)]) == 2
    assert "4 cases are in more than one run" in capsys.readouterr().err
    assert main(["table", goal, "--modes", "cleaned", "--out", str(tmp_path / "empty")]) == 0
