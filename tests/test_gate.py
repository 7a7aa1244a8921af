"""The regression gate and baseline regeneration on recorded runs (synthetic records, no MuJoCo)."""

import dataclasses
import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from bridgelang.analysis import baselines as bl
from bridgelang.analysis.gate import GateSettings, compare, gate_run
from tests.factories import CONFIG, record, run_config, write_run

ROOT = Path(__file__).resolve().parents[1]
def baseline_file(baselines: Path, config=CONFIG) -> Path:
    name = f"{config['policy']}__{config['planner']}__{'+'.join(config['modes'])}__libero_goal"
    return baselines / "recorded" / f"{name}__{run_config(config).hash}.json"


def usual(t, i, mode):  # what the unchanged policy does: task 3 never works, the rest always
    return t != 3


def test_missing_baseline_is_written_and_fails_then_the_rerun_passes(tmp_path):
    baselines = tmp_path / "baselines"
    first = gate_run(write_run(tmp_path, "first", usual), baselines)
    path = baseline_file(baselines)
    assert first.failed and path.exists() and any(str(path) in m for m in first.missing)
    assert "MISSING BASELINE" in "\n".join(first.lines())
    again = gate_run(write_run(tmp_path, "again", usual), baselines)
    assert not again.failed and not again.regressions and again.comparisons
    assert {c.test for c in again.comparisons} == {"mcnemar"}
    assert again.lines()[-1] == "gate: passed"


def test_a_planted_regression_is_flagged_with_scope_size_and_p(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual), baselines)
    # the planted change: the skill behind task 5 is gone
    result = gate_run(write_run(tmp_path, "planted", lambda t, i, m: usual(t, i, m) and t != 5), baselines)
    text = "\n".join(result.lines())
    assert result.failed, text
    scopes = {c.scope for c in result.regressions}
    assert "libero_goal [none]" in scopes and "libero_goal t05 [cleaned]" in scopes
    t5 = next(c for c in result.regressions if c.scope == "libero_goal t05 [none]")
    assert t5.breaks == 10 and t5.fixes == 0 and t5.p == pytest.approx(1 / 1024) and t5.drop == pytest.approx(1.0)
    assert "REGRESSION libero_goal t05 [none]: 100.0% -> 0.0% (-100.0 points" in text
    assert "Holm-adjusted p=" in text and "gate: FAILED" in text
    assert f"{len(result.comparisons)} comparisons" in result.lines()[0]


def test_noise_below_significance_passes_but_strict_fails_on_a_flip(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual), baselines)
    def noisy(t, i, m):  # two flips, one each way
        return usual(t, i, m) != ((t, i, m) in {(0, 1, "none"), (3, 4, "cleaned")})

    lenient = gate_run(write_run(tmp_path, "noisy", noisy), baselines)
    assert not lenient.failed and len(lenient.flipped) == 2
    strict = gate_run(tmp_path / "noisy", baselines, GateSettings(strict=True))
    assert strict.failed and "libero_goal t00 i01 s7 [none] success->failure" in "\n".join(strict.lines())


def test_a_drop_smaller_than_the_minimum_effect_is_not_a_regression():
    rng = random.Random(0)
    base = [record(task_id=t, init_state=i, success=True) for t in range(10) for i in range(50)]
    run = [dataclasses.replace(r, success=not (r.task_id == 0 and r.init_state < 20)) for r in base]  # -4 points on 500
    rng.shuffle(run)
    suite = next(c for c in compare(base, run, GateSettings()) if c.task_id is None)
    assert suite.breaks == 20 and suite.p < 1e-5 and not suite.regressed  # significant, but under 5 points
    suite = next(c for c in compare(base, run, GateSettings(min_effect=0.03)) if c.task_id is None)
    assert suite.regressed


def test_unpaired_cases_use_a_one_sided_fisher_test(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual, inits=range(10)), baselines)
    worse = write_run(tmp_path, "other-inits", lambda t, i, m: t not in (3, 4, 5, 6), inits=range(10, 20))
    result = gate_run(worse, baselines)
    suite = next(c for c in result.comparisons if c.scope == "libero_goal [none]")
    assert suite.test == "fisher" and suite.fixes is None and suite.regressed and result.failed


def test_an_error_rate_above_the_threshold_fails(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual), baselines)
    errs = write_run(tmp_path, "errs", usual, status=lambda t, i, m: "error" if (t, i) in {(0, 0), (1, 0), (2, 0)} else "ok")
    result = gate_run(errs, baselines)
    assert result.failed and any("libero_goal: 6/200 episodes ended in an error (3.0% > 2%)" in m for m in result.error_failures)
    assert not gate_run(errs, baselines, GateSettings(max_error_rate=0.05)).error_failures


def test_force_regen_rewrites_one_episode_per_line_and_reports_the_flips(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual), baselines)
    path = baseline_file(baselines)
    before = path.read_text()
    assert before.count('{"init_state"') == 200 and len(before.splitlines()) > 200  # one episode per line
    fixed = write_run(tmp_path, "fixed", lambda t, i, m: True)
    regen = gate_run(fixed, baselines, force_regen=True)
    assert regen.failed and "0 episodes added, 0 removed, 20 flipped" in regen.regenerated[0]  # a regen is never green
    assert "BASELINE REGENERATED" in "\n".join(regen.lines())
    assert path.read_text() != before and bl.read_baseline(path)["source"]["run_id"] == "fixed"
    assert not gate_run(fixed, baselines).failed  # now the baseline


def test_cli_gate_and_baseline_update(tmp_path):
    baselines = tmp_path / "baselines"
    run = write_run(tmp_path, "cli", usual)
    cli = [sys.executable, "-m", "bridgelang"]
    out = subprocess.run(cli + ["gate", str(run), "--baselines", str(baselines)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 1 and "MISSING BASELINE" in out.stdout and (run / "gate.json").exists()
    out = subprocess.run(cli + ["gate", str(run), "--baselines", str(baselines)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and "gate: passed" in out.stdout, out.stdout + out.stderr
    planted = write_run(tmp_path, "cli-planted", lambda t, i, m: usual(t, i, m) and t != 7)
    out = subprocess.run(cli + ["gate", str(planted), "--baselines", str(baselines)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 1 and "REGRESSION libero_goal t07 [none]" in out.stdout
    out = subprocess.run(cli + ["baseline", "update", str(planted), "--baselines", str(baselines)],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and "20 flipped" in out.stdout and "git diff" in out.stdout
    out = subprocess.run(cli + ["gate", str(tmp_path / "nope"), "--baselines", str(baselines)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 2 and "expected a run directory" in out.stderr


def test_baselines_are_keyed_by_configuration_and_another_one_is_compared_only_on_request(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(write_run(tmp_path, "base", usual), baselines)
    # two option sets of one policy never share a baseline: the planted run has none of its own
    planted_config = {**CONFIG, "policy_options": {"disabled_skills": "place"}}
    planted = write_run(tmp_path, "planted", lambda t, i, m: t < 2, config=planted_config)
    own = gate_run(planted, tmp_path / "other-baselines")
    assert own.missing and not own.comparisons and baseline_file(tmp_path / "other-baselines", planted_config).exists()
    lerobot = gate_run(write_run(tmp_path, "lerobot", usual, config={**CONFIG, "protocol": "lerobot"}), baselines)
    assert lerobot.missing and run_config({**CONFIG, "protocol": "lerobot"}).hash in lerobot.missing[0]
    # compared with the unplanted configuration by its hash: the regression, and what differs
    against = gate_run(planted, baselines, against=run_config().hash)
    text = "\n".join(against.lines())
    assert against.failed and "REGRESSION libero_goal [none]" in text
    assert "another configuration" in text and "policy option disabled_skills: [] -> ['place']" in text
    with pytest.raises(bl.BaselineError, match="no baseline of configuration 0000"):
        gate_run(planted, baselines, against="0000")


def test_published_tables_are_labelled_and_complete():
    tables = bl.published_tables(ROOT / "baselines")
    assert tables["kind"] == "published" and set(tables["tables"]) == {"T1", "T2", "T3", "T4"}
    assert bl.published_rate(tables, "T1", "libero_goal", mode="cleaned") == 81.6
    assert bl.published_rate(tables, "T2", "libero_10", mode="common_action") == 18.6
    assert bl.published_rate(tables, "T3", "libero_object", mode="full") == 0.0
    assert bl.published_rate(tables, "T4", "libero_spatial", planner="qwen2.5-vl-3b-zero-shot") == 88.8
    for table in tables["tables"].values():  # the averages are the mean of the four suites, as printed
        for row in table["rows"]:
            assert sum(row["rates"]) / 4 == pytest.approx(row["avg"], abs=0.06)


def test_the_nightly_workflow_runs_a_valid_gated_bench_command(tmp_path):
    import shlex

    import yaml

    flow = yaml.safe_load((ROOT / ".github" / "workflows" / "nightly.yml").read_text())
    assert flow[True]["schedule"][0]["cron"]  # yaml reads the key `on` as True
    steps = flow["jobs"]["gate"]["steps"]
    gate = next(s["run"] for s in steps if "--gate" in s.get("run", ""))
    args = shlex.split(gate.replace("${{ github.run_id }}", "1"))
    assert args[:2] == [".venv/bin/pytest", "bench"] and "--gate" in args
    args = [a for a in args[2:] if a not in ("-n", "2")]  # collect only, in this process's interpreter
    out = subprocess.run([sys.executable, "-m", "pytest", "bench", *args, "--collect-only", "-q", "--reports-dir", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "100 tests collected" in out.stdout or "100/" in out.stdout
    default = {**CONFIG, "modes": ["none", "cleaned"]}
    baseline = baseline_file(ROOT / "baselines", default)
    assert baseline.exists(), f"the nightly gate needs the committed baseline of its configuration: {baseline}"


def test_a_baseline_with_more_modes_serves_a_run_of_fewer(tmp_path):
    baselines = tmp_path / "baselines"
    six = {**CONFIG, "modes": ["none", "cleaned", "raw", "full", "random", "common_action"]}
    gate_run(write_run(tmp_path, "six", usual, config=six), baselines)
    result = gate_run(write_run(tmp_path, "two", lambda t, i, m: usual(t, i, m) and t != 2), baselines)
    assert not result.missing and result.failed and "libero_goal t02 [cleaned]" in {c.scope for c in result.regressions}
    assert any("compared with scripted__scene__none+cleaned+raw+full+random+common_action__libero_goal__" in n
               and "(the same configuration" in n for n in result.notes)
    assert {c.mode for c in result.comparisons} == {"none", "cleaned"}


FIXTURE_RUNS = ROOT / "fixtures" / "runs"


def test_a_recorded_run_passes_strict_against_itself_and_a_planted_flip_fails(tmp_path):
    """On real recorded episodes (fixtures/runs): the unchanged run passes --strict against the
    baseline made from it; one outcome flipped in that baseline fails --strict, naming the case."""
    import shutil

    run = tmp_path / "goal-default"
    shutil.copytree(FIXTURE_RUNS / "goal-default", run)
    baselines = tmp_path / "baselines"
    assert gate_run(run, baselines).missing  # the first gate writes the baseline and fails
    assert not gate_run(run, baselines, GateSettings(strict=True)).failed
    (path,) = (baselines / "recorded").glob("*.json")
    doc = bl.read_baseline(path)
    doc["episodes"][0]["success"] = not doc["episodes"][0]["success"]  # the planted flip
    bl.write_baseline(path, doc)
    strict = gate_run(run, baselines, GateSettings(strict=True))
    e = doc["episodes"][0]
    assert strict.failed and len(strict.flipped) == 1
    assert f"libero_goal t{e['task_id']:02d} i{e['init_state']:02d} s7 [{e['mode']}]" in strict.flipped[0]
    assert not gate_run(run, baselines).failed  # one flip is noise to the statistical gate


def test_the_planted_recorded_run_regresses_against_the_default_configuration(tmp_path):
    baselines = tmp_path / "baselines"
    bl.update_from_run(FIXTURE_RUNS / "goal-default", baselines)
    default_hash = json.loads((FIXTURE_RUNS / "goal-default" / "run.json").read_text())["config_hash"]
    result = gate_run(FIXTURE_RUNS / "goal-planted", baselines, against=default_hash)
    text = "\n".join(result.lines())
    assert "REGRESSION libero_goal [none]: 100.0% -> 0.0%" in text and "policy option disabled_skills: [] -> ['place']" in text


def test_the_shards_workflow_plays_valid_shards_and_merges_them():
    import yaml

    flow = yaml.safe_load((ROOT / ".github" / "workflows" / "shards.yml").read_text())
    shard_steps = flow["jobs"]["shard"]["steps"]
    play = next(s["run"] for s in shard_steps if "--shard" in s.get("run", ""))
    assert "--shard ${{ matrix.shard }}/4" in play and flow["jobs"]["shard"]["strategy"]["matrix"]["shard"] == [0, 1, 2, 3]
    merge_steps = [s.get("run", "") for s in flow["jobs"]["merge"]["steps"]]
    assert any(r.startswith(".venv/bin/bridgelang merge shards/shard-*") for r in merge_steps)
    assert any("bridgelang gate reports/merged" in r for r in merge_steps)


def test_the_informational_gate_writes_no_missing_baseline(tmp_path):
    baselines = tmp_path / "baselines"
    result = gate_run(write_run(tmp_path, "first", usual), baselines, write_missing=False)
    assert not result.missing and not (baselines / "recorded").exists()
    assert any("no baseline of this configuration" in n for n in result.notes)


@pytest.mark.parametrize("checkpoint, config_hash", [("recovery", "3ad2c2f271ea"), ("recovery3", "63c84a61f769")])
def test_a_checkpoints_four_suite_table_counts_the_recorded_baselines_episodes(checkpoint, config_hash):
    """The committed table and the recorded baseline of the same 2,000 episodes must agree, task by
    task: a table regenerated from other runs, or a baseline updated without its table, fails here."""
    root = Path(__file__).resolve().parents[1] / "baselines"
    table = json.loads((root / f"learned-state-{checkpoint}-none-4suites-i00-49.json").read_text())
    counted: dict = {}
    for path in sorted((root / "recorded").glob(f"learned-state__scene__none__*__{config_hash}.json")):
        doc = bl.read_baseline(path)
        assert doc["config"]["policy_options"].get("checkpoint") == checkpoint, path.name
        for e in doc["episodes"]:
            key = (doc["config"]["suite"], e["task_id"])
            wins, trials = counted.get(key, (0, 0))
            counted[key] = (wins + bool(e["success"]), trials + 1)
    assert len(counted) == 40
    tabled = {(t["suite"], t["task_id"]): (t["successes"], t["trials"]) for t in table["tasks"]}
    assert tabled == counted
    assert {trials for _, trials in counted.values()} == {50}


def test_a_baseline_of_other_policy_options_is_not_superseded_by_a_new_one(tmp_path):
    """Two checkpoints of one policy share a baseline's readable name: neither supersedes the other,
    so --replace never deletes the other's baseline; a planner or simulator change still does."""
    import shutil

    baselines = tmp_path / "baselines"
    bl.update_from_run(FIXTURE_RUNS / "goal-default", baselines)
    (default,) = (baselines / "recorded").glob("*.json")
    lines = bl.update_from_run(FIXTURE_RUNS / "goal-planted", baselines, replace=True)  # disabled_skills differs
    assert default.exists() and not any("superseded" in line for line in lines), lines
    assert len(list((baselines / "recorded").glob("*.json"))) == 2

    moved = tmp_path / "moved"  # the default's baseline under another hash, same options: a predecessor
    shutil.copytree(baselines, moved)
    planted = next(p for p in (moved / "recorded").glob("*.json") if p.name != default.name)
    planted.unlink()
    renamed = default.name.rsplit("__", 1)[0] + "__000000000000.json"
    (moved / "recorded" / default.name).rename(moved / "recorded" / renamed)
    lines = bl.update_from_run(FIXTURE_RUNS / "goal-default", moved, replace=True)
    assert any(f"removed superseded baseline {moved / 'recorded' / renamed}" in line for line in lines), lines
