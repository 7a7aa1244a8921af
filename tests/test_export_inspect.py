"""``bridgelang export RUN --format inspect``: a run as Inspect AI eval logs, read back with
inspect_ai's own reader, one log per suite and mode and one sample per episode, nothing lost;
and the command's refusals (not a run, an unknown format, inspect_ai missing) in one line, exit 2."""

import json
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest

from bridgelang.analysis.failure_modes import failure_mode
from bridgelang.analysis.inspect_logs import export_run
from bridgelang.cli import main
from bridgelang.core.record import EpisodeRecord, TrajectoryFeatures
from bridgelang.core.store import append_line, append_record
from bridgelang.runner.config import RunConfig
from tests.factories import record

ROOT = Path(__file__).resolve().parents[1]
CONFIG = RunConfig(policy="scripted", planner="scene")
PLAN_RAW = "<subgoals> 1:grasp black_bowl 2:place black_bowl on plate </subgoals>"
PLAN_CLEANED = "grasp the black bowl; place the black bowl on the plate"
FROZEN = TrajectoryFeatures(window=50, steps_seen=300, path_m=0.4, tail_path_m=0.001, tail_net_m=0.0005,
                            tail_reversal_rate=0.0, tail_gripper_toggles=0)
# (suite, task, mode, fields): two suites x two modes, a success, a frozen failure, a timeout,
# an error (after the environment's success: still a failure), a refusal, a planned instruction
EPISODES = [
    ("libero_goal", 0, "none", dict(success=True, steps=120)),
    ("libero_goal", 1, "none", dict(success=False, steps=300, trajectory=FROZEN)),
    ("libero_goal", 0, "cleaned", dict(success=True, steps=140, plan_status="ok", plan_raw=PLAN_RAW,
                                       plan_cleaned=PLAN_CLEANED, instruction=f"t. {PLAN_CLEANED}")),
    ("libero_goal", 1, "cleaned", dict(success=True, steps=17, status="error", error="policy server closed")),
    ("libero_spatial", 0, "none", dict(success=True, steps=90)),
    ("libero_spatial", 2, "none", dict(success=False, steps=0, status="refused", error="instruction declined")),
    ("libero_spatial", 0, "cleaned", dict(success=False, steps=300, plan_status="ok", plan_raw=PLAN_RAW,
                                          plan_cleaned=PLAN_CLEANED, instruction=f"t. {PLAN_CLEANED}")),
]
FILMED = "libero_goal-t00-i00-s7-cleaned"


def write_run(root: Path, episodes=EPISODES) -> Path:
    """A run directory as the bench writes it, with one episode filmed (videos.jsonl)."""
    run = root / "run-a"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"run_id": "run-a", "commit": "abc1234+dirty", "config_hash": CONFIG.hash,
                                              "run_config": CONFIG.as_record(), "versions": {"mujoco": "3.3.2"}}))
    for suite, task, mode, fields in episodes:
        append_record(run / "episodes.jsonl", record(
            run_id="run-a", suite=suite, task_id=task, mode=mode, config_hash=CONFIG.hash, planner="scene",
            planner_kind="oracle-perception", started_at=f"2026-01-0{task + 1}T10:00:00.000+00:00", **fields))
    (run / "videos").mkdir()
    (run / "videos" / f"{FILMED}.mp4").write_bytes(b"stand-in, not an mp4")
    append_line(run / "videos.jsonl", json.dumps({"case_id": FILMED, "video": f"videos/{FILMED}.mp4", "live": True}))
    return run


def recorded(run: Path) -> list[EpisodeRecord]:
    """The records as the file holds them, read without the exporter's reader."""
    return [EpisodeRecord.from_dict(json.loads(line)) for line in (run / "episodes.jsonl").read_text().splitlines()]


def bridgelang(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridgelang", *args], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The run, exported by the command: (run dir, its records, {(suite, mode): log read back}, stdout)."""
    from inspect_ai.log import read_eval_log

    run = write_run(tmp_path_factory.mktemp("export"))
    out = bridgelang("export", str(run), "--format", "inspect")
    assert out.returncode == 0, out.stdout + out.stderr
    logs = {}
    for path in sorted((run / "inspect").iterdir()):
        log = read_eval_log(str(path))
        logs[(log.eval.metadata["suite"], log.eval.metadata["mode"])] = log
    return run, recorded(run), logs, out.stdout


def test_one_log_per_suite_and_mode_each_printed_with_its_samples(exported):
    run, records, logs, stdout = exported
    groups = {(r.suite, r.mode) for r in records}
    assert set(logs) == groups and len(logs) == 4 and len(stdout.strip().splitlines()) == 4
    assert sorted(p.name for p in (run / "inspect").iterdir()) == sorted(f"{s}-{m}.eval" for s, m in groups)
    for (suite, mode), log in logs.items():
        n = sum((r.suite, r.mode) == (suite, mode) for r in records)
        assert f"{run / 'inspect' / f'{suite}-{mode}.eval'} ({n} sample{'' if n == 1 else 's'})" in stdout
        assert log.status == "success" and log.eval.task == f"{suite}/{mode}"
        first = min(datetime.fromisoformat(r.started_at) for r in records if (r.suite, r.mode) == (suite, mode))
        assert datetime.fromisoformat(log.eval.created) == datetime.fromisoformat(log.stats.started_at) == first


def test_no_episode_is_dropped(exported):
    """Every line of episodes.jsonl is one sample, whose id is its case id, in the log of its suite and mode."""
    _, records, logs, _ = exported
    assert sum(len(log.samples) for log in logs.values()) == len(records)
    for (suite, mode), log in logs.items():
        ids = [s.id for s in log.samples]
        assert sorted(ids) == sorted(r.case_id for r in records if (r.suite, r.mode) == (suite, mode))
        assert log.eval.dataset.samples == len(ids) and log.results.total_samples == len(ids)


def test_each_sample_carries_its_records_instruction_plan_outcome_and_label(exported):
    run, records, logs, _ = exported
    for r in records:
        s = next(s for s in logs[(r.suite, r.mode)].samples if s.id == r.case_id)
        assert s.input == r.instruction and s.target == r.task
        assert {k: s.metadata[k] for k in r.to_dict()} == r.to_dict()  # the whole record, as recorded
        assert (s.metadata["plan_raw"], s.metadata["plan_cleaned"]) == (r.plan_raw, r.plan_cleaned)
        said = [m.text for m in s.messages]
        assert said == [r.instruction] + ([r.plan_raw] if r.plan_raw else [])
        score = s.scores["success"]
        assert score.value == ("C" if r.succeeded else "I") and score.answer == r.status
        assert score.metadata == {"success": r.succeeded, "status": r.status, "steps": r.steps, "error": r.error,
                                  "failure_mode": failure_mode(r)}
        assert s.metadata["failure_mode"] == failure_mode(r)
        assert (r.error or "") in s.output.completion
    by_id = {s.id: s for log in logs.values() for s in log.samples}
    labels = {by_id[r.case_id].metadata["failure_mode"] for r in records}
    assert labels == {None, "frozen", "error", "refused", "timeout"}  # the run holds one of each


def test_the_filmed_episode_links_its_video_from_the_logs_folder(exported):
    run, records, logs, _ = exported
    links = {s.id: s.metadata["video"] for log in logs.values() for s in log.samples}
    assert (run / "inspect" / links.pop(FILMED)).resolve() == (run / "videos" / f"{FILMED}.mp4").resolve()
    assert set(links.values()) == {None}


def test_the_results_hold_each_modes_rate_with_its_trials(exported):
    _, records, logs, _ = exported
    for (suite, mode), log in logs.items():
        group = [r for r in records if (r.suite, r.mode) == (suite, mode)]
        wins = sum(r.succeeded for r in group)
        (score,) = log.results.scores
        accuracy = score.metrics["accuracy"]
        assert accuracy.value == pytest.approx(wins / len(group))
        assert accuracy.metadata["successes"] == wins and accuracy.metadata["n"] == len(group)
        assert score.metrics["n"].value == len(group) and score.scored_samples == len(group)
        lo, hi = accuracy.metadata["wilson_95"]
        assert lo <= accuracy.value <= hi


def test_the_spec_names_the_policy_planner_config_and_commit(exported):
    run, records, logs, _ = exported
    meta = json.loads((run / "run.json").read_text())
    for log in logs.values():
        spec = log.eval
        assert spec.model == f"bridgelang/{records[0].policy}" and spec.run_id == meta["run_id"]
        assert spec.metadata["config_hash"] == meta["config_hash"] == CONFIG.hash
        assert {k: spec.metadata[k] for k in ("policy", "policy_kind", "planner", "commit")} == {
            "policy": records[0].policy, "policy_kind": records[0].policy_kind, "planner": "scene",
            "commit": meta["commit"]}
        assert spec.metadata["run_config"] == meta["run_config"] and spec.packages["mujoco"] == "3.3.2"
        assert (spec.revision.commit, spec.revision.dirty) == ("abc1234", True)


def test_a_case_recorded_twice_is_refused_not_collapsed(tmp_path):
    """Inspect keeps one sample per id: a repeated case would vanish from the logs without a word."""
    run = write_run(tmp_path, EPISODES + [EPISODES[1]])
    with pytest.raises(ValueError, match="libero_goal-t01-i00-s7-none"):
        export_run(run, tmp_path / "logs")
    assert not (tmp_path / "logs").exists()


def test_export_writes_where_out_says(tmp_path):
    from inspect_ai.log import read_eval_log

    run = write_run(tmp_path)
    written = export_run(run, tmp_path / "elsewhere")
    assert {p.parent for p, _ in written} == {tmp_path / "elsewhere"} and not (run / "inspect").exists()
    assert [len(read_eval_log(str(p)).samples) for p, _ in written] == [n for _, n in written]


@pytest.mark.parametrize("args, message", [
    (["export", "{tmp}", "--format", "inspect"], "'{tmp}' is not a run: expected a run directory"),
    (["export", "{tmp}/missing", "--format", "inspect"], "'{tmp}/missing' is not a run: expected a run directory"),
    (["export", "{run}", "--format", "csv"], "unknown export format 'csv'; expected one of: inspect"),
], ids=["not-a-run", "no-such-folder", "unknown-format"])
def test_bad_input_is_one_line_and_exit_status_2(tmp_path, args, message):
    run = write_run(tmp_path)
    fill = {"tmp": str(tmp_path), "run": str(run)}
    out = bridgelang(*(a.format(**fill) for a in args))
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.startswith("bridgelang: error: ") and message.format(**fill) in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (run / "inspect").exists()


def test_without_inspect_ai_the_command_names_the_extra(tmp_path, monkeypatch, capsys):
    run = write_run(tmp_path)
    monkeypatch.setitem(sys.modules, "inspect_ai.log", None)  # what an import sees where the package is absent
    assert main(["export", str(run), "--format", "inspect"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bridgelang: error: ") and "pip install -e '.[inspect]'" in err
    assert not (run / "inspect").exists()
