"""The language table from language runs: arms, contrasts, the probe, the noise floor, the summary."""

import json

import pytest

from bridgelang.analysis import language as lang
from bridgelang.analysis.language_report import write_language_report
from bridgelang.core.store import append_record
from bridgelang.runner.config import RunConfig
from tests.factories import CONFIG, record


def _run(root, run_id, rows):
    """A bench-like run directory of one configuration with the given (suite, task, init, seed, mode, success[, shortcut])."""
    rc = RunConfig(policy="learned-state")
    (root / run_id).mkdir(parents=True)
    (root / run_id / "run.json").write_text(json.dumps({"run_id": run_id, "commit": "abc1234", "config_hash": rc.hash,
                                                        "run_config": rc.as_record()}))
    for suite, task, init, seed, mode, ok, *short in rows:
        append_record(root / run_id / "episodes.jsonl", record(
            run_id=run_id, suite=suite, task_id=task, init_state=init, seed=seed, mode=mode, success=ok,
            policy="learned-state", policy_kind="learned (privileged state, not vision)", planner="scene",
            planner_kind="oracle-perception", config_hash=rc.hash,
            shortcut_task=short[0] if short else None, shortcut_step=short[1] if short else None))
    return root / run_id


def _runs(tmp_path):
    # 10 cases of libero_goal: none succeeds on 0-5; cleaned on 0-3 and 8 (1 fix, 2 breaks);
    # other_plan on 0-1 (4 breaks against cleaned's 0-3, and 8); the none replay under seed 8 flips case 5
    arms = [("libero_goal", t, 0, 7, "none", t < 6) for t in range(10)]
    arms += [("libero_goal", t, 0, 7, "cleaned", t < 4 or t == 8) for t in range(10)]
    arms += [("libero_goal", t, 0, 7, "other_plan", t < 2) for t in range(10)]
    replay = [("libero_goal", t, 0, 8, "none", t < 5) for t in range(10)]
    probe = [("libero_goal_other_task", t, 0, 7, "none", t < 3, f"libero_goal-t{t:02d}", 50 if t >= 6 else None)
             for t in range(10)]
    return [_run(tmp_path, "arms", arms), _run(tmp_path, "replay", replay), _run(tmp_path, "probe", probe)]


def test_the_summary_counts_what_the_runs_hold(tmp_path):
    path = lang.record_runs(_runs(tmp_path), "learned-state", positive_control=False, out_dir=tmp_path / "runs")
    head, records = lang.read_language_runs(tmp_path / "runs")["learned-state"]
    assert head["config_hash"] == RunConfig(policy="learned-state").hash and len(records) == 50
    s = lang.summary(lang.read_language_runs(tmp_path / "runs"))
    entry = s["policies"]["learned-state"]
    assert entry["none"] == {"n": 10, "rate": 0.6}
    assert entry["arms"]["cleaned"] == {"pairs": 10, "rate": 0.5, "reference_rate": 0.6, "fixes": 1, "breaks": 2, "p": 1.0}
    content = entry["contrasts"]["content"]
    assert (content["a"], content["b"], content["fixes"], content["breaks"]) == ("cleaned", "other_plan", 3, 0)
    assert entry["following"]["rate"] == 0.3 and entry["shortcut"]["successes"] == 4 and entry["shortcut"]["n"] == 10
    assert s["null_flips"]["learned-state"] == {"flips": 1, "pairs": 10, "seeds": [[7], [8]]}
    assert s["config_hashes"] == [head["config_hash"]] and s["commit"] == "abc1234"
    assert json.loads(path.read_text())["episodes"][0]["suite"] == "libero_goal"
    written = lang.write_summary(tmp_path / "runs", tmp_path / "summary.json")
    assert json.loads(written.read_text()) == json.loads(json.dumps(s))  # the file is the figures, nothing else
    md, page = write_language_report(tmp_path / "runs", tmp_path / "language")
    text = md.read_text()
    assert "learned-state (learned (privileged state, not vision))" in text and "cleaned vs other_plan" in text
    assert "1/10 (10.0%)" in text and "<table>" in page.read_text()


def test_a_positive_control_says_whether_it_shows_a_benefit_and_that_content_matters(tmp_path):
    # the fixture's cleaned arm has 1 fix and 2 breaks against none: no benefit; against other_plan
    # 3 successes to 0 but p = 0.25: content not shown either. Flip 5 more cases to fixes: benefit holds.
    lang.record_runs(_runs(tmp_path), "control", positive_control=True, out_dir=tmp_path / "runs")
    entry = lang.summary(lang.read_language_runs(tmp_path / "runs"))["policies"]["control"]
    checks = entry["positive_control_checks"]
    assert (checks["benefit"]["holds"], checks["benefit"]["fixes"], checks["benefit"]["breaks"]) == (False, 1, 2)
    assert (checks["content"]["holds"], checks["content"]["fixes"], checks["content"]["p"]) == (False, 3, 0.25)
    md, _ = write_language_report(tmp_path / "runs", tmp_path / "language")
    assert "What a positive control must show" in md.read_text() and "does not hold" in md.read_text()

    arms = [("libero_goal", t, i, 7, "none", t < 2) for t in range(10) for i in range(2)]
    arms += [("libero_goal", t, i, 7, "cleaned", True) for t in range(10) for i in range(2)]
    helped = _run(tmp_path / "helped", "arms", arms)
    lang.record_runs([helped], "helped", positive_control=True, out_dir=tmp_path / "helped-runs")
    checks = lang.summary(lang.read_language_runs(tmp_path / "helped-runs"))["policies"]["helped"]["positive_control_checks"]
    assert checks["benefit"]["holds"] is True and checks["benefit"]["fixes"] == 16
    assert checks["content"]["holds"] is None  # no other_plan arm: not measured, never counted as holding
    assert "positive_control_checks" not in entry["arms"] and "positive_control_checks" not in lang.summary(
        {"plain": (dict(lang.read_language_runs(tmp_path / "runs")["control"][0], positive_control=False),
                   lang.read_language_runs(tmp_path / "runs")["control"][1])})["policies"]["plain"]


def test_one_label_is_one_configuration(tmp_path):
    runs = _runs(tmp_path)
    other = RunConfig(policy="learned-state", policy_options={"replan": "3"})
    meta = json.loads((runs[1] / "run.json").read_text())
    (runs[1] / "run.json").write_text(json.dumps({**meta, "config_hash": other.hash}))
    with pytest.raises(lang.LanguageError, match="must share a config hash"):
        lang.record_runs(runs, "x", positive_control=False, out_dir=tmp_path / "runs")


def test_a_language_run_is_extended_by_later_runs_and_a_disagreeing_case_is_refused(tmp_path):
    arms, replay, probe = _runs(tmp_path)
    first = lang.record_runs([arms], "learned-state", positive_control=False, out_dir=tmp_path / "first")
    both = lang.record_runs([first, replay, probe, arms], "learned-state", positive_control=False, out_dir=tmp_path / "both")
    whole = lang.record_runs([arms, replay, probe], "learned-state", positive_control=False, out_dir=tmp_path / "whole")
    extended, at_once = json.loads(both.read_text()), json.loads(whole.read_text())
    assert extended["episodes"] == at_once["episodes"] and len(extended["episodes"]) == 50
    assert [s["run_id"] for s in extended["sources"]] == ["arms", "replay", "probe"]  # the first's source kept once

    lines = (arms / "episodes.jsonl").read_text().splitlines()
    flipped = json.loads(lines[0])
    flipped["success"] = not flipped["success"]
    (arms / "episodes.jsonl").write_text("\n".join([json.dumps(flipped)] + lines[1:]) + "\n")
    with pytest.raises(lang.LanguageError, match=r"recorded twice with different outcomes"):
        lang.record_runs([first, arms], "learned-state", positive_control=False, out_dir=tmp_path / "bad")
    (tmp_path / "other.json").write_text(json.dumps({"kind": "recorded-baseline"}))
    with pytest.raises(lang.LanguageError, match="expected a run directory or a compact run of kind .language-runs."):
        lang.record_runs([tmp_path / "other.json"], "x", positive_control=False, out_dir=tmp_path / "bad")


def test_a_run_recorded_before_and_after_its_resume_is_one_source(tmp_path):
    arms, _, _ = _runs(tmp_path)
    lines = (arms / "episodes.jsonl").read_text().splitlines()
    (arms / "episodes.jsonl").write_text("\n".join(lines[:12]) + "\n")  # stopped after 12 episodes
    first = lang.record_runs([arms], "ls", positive_control=False, out_dir=tmp_path / "first")
    (arms / "episodes.jsonl").write_text("\n".join(lines) + "\n")  # resumed to the end
    extended = json.loads(lang.record_runs([first, arms], "ls", positive_control=False, out_dir=tmp_path / "e").read_text())
    assert [(s["run_id"], s["episodes"]) for s in extended["sources"]] == [("arms", 30)]
    assert len(extended["episodes"]) == 30


def test_one_label_is_one_cpu_class(tmp_path):
    runs = _runs(tmp_path)
    for run, cpu in zip(runs, ["x86-64-avx512-amd", "x86-64-avx2-intel", "x86-64-avx512-amd"]):
        meta = json.loads((run / "run.json").read_text())
        (run / "run.json").write_text(json.dumps({**meta, "versions": {"cpu_class": cpu}}))
    with pytest.raises(lang.LanguageError, match="one CPU class .*x86-64-avx2-intel, x86-64-avx512-amd"):
        lang.record_runs(runs, "x", positive_control=False, out_dir=tmp_path / "runs")
    lang.record_runs([runs[0], runs[2]], "x", positive_control=False, out_dir=tmp_path / "runs")


def test_recorded_baselines_of_one_run_make_a_language_run_labelled_with_their_classes_kinds(tmp_path):
    from bridgelang.analysis.baselines import BaselineKey, make_baseline, write_baseline
    from bridgelang.core.store import read_run

    arms, replay, _ = _runs(tmp_path)
    written = json.loads((arms / "run.json").read_text())
    config = {**CONFIG, "policy": "learned-state", "modes": ["none", "cleaned", "other_plan"]}
    (arms / "run.json").write_text(json.dumps({**written, "config": config}))
    meta, records = read_run(arms)
    paths = []
    for suite, modes in (("libero_goal", ("none", "cleaned")), ("libero_goal", ("other_plan",))):
        key = BaselineKey("learned-state", "scene", modes, suite, meta.config_hash)
        doc = make_baseline(key, records, meta)
        paths.append(tmp_path / "recorded" / f"{'+'.join(modes)}.json")
        write_baseline(paths[-1], doc)
    from_baselines = lang.record_runs(paths, "b", positive_control=False, out_dir=tmp_path / "b")
    from_run = lang.record_runs([arms], "b", positive_control=False, out_dir=tmp_path / "r")
    got, want = json.loads(from_baselines.read_text()), json.loads(from_run.read_text())
    assert got["episodes"] == want["episodes"] and len(got["episodes"]) == 30
    assert (got["policy_kind"], got["planner_kind"]) == ("learned (privileged state, not vision)", "oracle-perception")
    assert [s["baseline"] for s in got["sources"]] == ["none+cleaned.json", "other_plan.json"]  # one source a file
    extended = lang.record_runs([from_baselines, replay], "b", positive_control=False, out_dir=tmp_path / "e")
    assert len(json.loads(extended.read_text())["episodes"]) == 40


def test_a_runs_report_shows_its_contrasts_and_its_probe(tmp_path):
    from bridgelang.analysis.report import write_report

    runs = _runs(tmp_path)
    md, _ = write_report([runs[0], runs[2]], tmp_path / "report")
    text = md.read_text()
    assert "### C. Contrasts: what moved the rate" in text and "cleaned vs other_plan" in text
    assert "### L. The language-following probe" in text and "libero_goal_other_task" in text


def test_the_committed_summary_is_what_its_command_makes_from_the_committed_runs():
    """baselines/language/summary.json is `bridgelang language summary` over baselines/language/runs."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    runs = lang.read_language_runs(root / lang.RUNS_DIR)
    assert "scripted" in runs, sorted(runs)
    committed = json.loads((root / lang.SUMMARY).read_text())
    assert committed == json.loads(json.dumps(lang.summary(runs)))
    for label, (head, records) in runs.items():
        entry = committed["policies"][label]
        assert entry["arms"] or entry.get("following"), label  # arms, or a label of its probe alone
        assert head["config_hash"] in committed["config_hashes"] and len(records) >= 400, label
