"""run.json as a typed RunMeta: written and read by one pair of functions, refusing what it does
not know, and read back from every run.json the repository holds."""

import dataclasses
import json
from pathlib import Path

import pytest

from bridgelang.core.record import EpisodeRecord, TrajectoryFeatures
from bridgelang.core.run import CaseSelection, Resumed, RunMeta, RunMetaError
from bridgelang.core.store import append_record, read_meta, read_run, write_meta
from bridgelang.runner.config import BenchConfig, resumed
from tests.factories import record

ROOT = Path(__file__).resolve().parents[1]


def test_a_new_runs_meta_round_trips_through_run_json(tmp_path):
    bench = BenchConfig(suites=("libero_goal",), modes=("none",), init_states=(0, 1))
    meta = bench.run_meta("r1", shard="0/2", args=("bench", "-k", "x"), failure_mode_thresholds={"tail_steps": 50})
    write_meta(tmp_path, meta)
    back = read_meta(tmp_path)
    assert back == meta and back.config == CaseSelection(("libero_goal",), ("none",), (0, 1), (7,), "scripted", "scene",
                                                         "openvla", {"disabled_skills": [], "resume": False},
                                                         {"neighbours": 2}, "fast")
    assert back.config_hash == bench.run.hash and back.run_config == bench.run.as_record()
    again = resumed(back, ("bench", "--resume", "r1"))
    assert again.resumed[0].args == ("bench", "--resume", "r1") and isinstance(again.resumed[0], Resumed)
    write_meta(tmp_path, again)
    assert read_meta(tmp_path).resumed == again.resumed


def test_an_unknown_or_missing_field_is_refused_with_its_name(tmp_path):
    (tmp_path / "run.json").write_text(json.dumps({"run_id": "r", "colour": "blue"}))
    with pytest.raises(RunMetaError, match=r"unknown fields \['colour'\]; expected fields of RunMeta"):
        read_meta(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"run_id": "r", "config": {"suites": ["libero_goal"]}}))
    with pytest.raises(RunMetaError, match=r"config: missing fields \['modes', 'init_states'"):
        read_meta(tmp_path)
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match="run.json: not JSON"):
        read_meta(tmp_path)
    with pytest.raises(RunMetaError, match="has no config_hash or config"):
        RunMeta(run_id="r").require_config()


def test_every_committed_run_json_reads_as_a_run_meta():
    paths = sorted(ROOT.glob("fixtures/runs/*/run.json"))
    assert len(paths) == 2
    for path in paths:
        meta, records = read_run(path.parent)
        assert meta.config_hash and meta.config.policy == "scripted" and records
        assert all(r.config_hash == meta.config_hash for r in records)


def test_trajectory_features_are_typed_and_the_record_line_is_unchanged(tmp_path):
    features = TrajectoryFeatures(window=50, steps_seen=3, path_m=0.1, tail_path_m=0.1, tail_net_m=0.05,
                                  tail_reversal_rate=0.0, tail_gripper_toggles=1)
    rec = record(trajectory=features)
    line = json.loads(rec.to_json())
    assert line["trajectory"] == dataclasses.asdict(features)  # the JSON form every recorded run has
    append_record(tmp_path / "episodes.jsonl", rec)
    back = EpisodeRecord.from_dict(json.loads((tmp_path / "episodes.jsonl").read_text()))
    assert back.trajectory == features
    with pytest.raises(ValueError, match=r"trajectory features with unknown fields \['speed'\]"):
        record(trajectory={**line["trajectory"], "speed": 1})
