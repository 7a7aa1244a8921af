"""``pytest bench --gate --sequential``: the gate's comparisons of a run with its recorded baseline
played in the sequential order, on stand-in outcomes (no simulator). The baselines are recorded
by the stand-in session of ``tests/test_sequential_bench.py`` (named as one there), the run
plays the same stand-in with a regression planted or not."""

import json
import re
from types import SimpleNamespace

from bridgelang.analysis import sequential_bench as sb
from bridgelang.analysis.gate import sequential_gate
from bridgelang.analysis.settings import GateSettings
from bridgelang.cli.gating import run_gate
from bridgelang.core.case import Case
from bridgelang.core.record import EpisodeRecord
from tests.test_sequential_bench import _bench


def _cases(modes=("none", "cleaned"), inits=range(5)):
    return [Case("libero_goal", t, i, 7, m) for t in range(10) for i in inits for m in modes]


def _record(case: Case, success: bool) -> EpisodeRecord:
    return EpisodeRecord(case.suite, case.task_id, case.init_state, case.seed, case.mode, run_id="standin",
                         config_hash="standin", success=success)


def test_the_gate_plan_pairs_each_mode_with_its_baseline_on_the_cases_the_baseline_holds():
    cases = _cases()
    lacking = Case("libero_goal", 3, 2, 7, "cleaned")
    baseline = {c.id: True for c in cases if c != lacking}
    plan = sb.make_plan(cases, 0.05, 0.10, seed=0, baseline=baseline)
    assert [c.name for c in plan.comparisons] == ["cleaned vs none on libero_goal", "none vs the baseline on libero_goal",
                                                  "cleaned vs the baseline on libero_goal"]
    cleaned_gate = plan.comparisons[2]
    assert lacking.pair_key not in cleaned_gate.order and len(cleaned_gate.order) == 49  # not a pair
    suite_order = plan.comparisons[1].order  # none's baseline holds every case: the suite's whole order
    assert [k for k in suite_order if k in cleaned_gate.order] == list(cleaned_gate.order)
    assert plan.design(cleaned_gate).alpha == 0.025 and plan.design(plan.comparisons[0]).alpha == 0.05  # Bonferroni
    assert plan.baseline == dict(sorted(baseline.items()))
    assert sb.SequentialPlan.from_dict(json.loads(json.dumps(plan.to_dict()))) == plan


def test_a_case_is_skipped_only_once_every_comparison_that_needs_it_is_decided():
    cases = _cases()
    plan = sb.make_plan(cases, 0.05, 0.10, seed=0, baseline={c.id: True for c in cases})
    order = plan.comparisons[0].order
    played = {c.id: c.mode != "cleaned" for c in cases if c.pair_key in order[:8]}  # cleaned breaks every pair
    decided = sb.decisions(plan, played)
    against_none, none_gate, cleaned_gate = plan.comparisons
    assert decided[against_none].label == "differs (B worse)" and not decided[cleaned_gate].stopped
    late = order[30]
    assert sb.skip_reason(Case(*late, "cleaned"), plan, decided) is None  # its baseline comparison still needs it
    played.update({c.id: c.mode != "cleaned" for c in cases if c.pair_key == order[8]})
    decided = sb.decisions(plan, played)
    assert decided[cleaned_gate].label == "differs (B worse)" and decided[cleaned_gate].pairs == 9  # alpha 0.025
    assert sb.skip_reason(Case(*late, "cleaned"), plan, decided) == (
        "sequential: cleaned vs none on libero_goal decided 'differs (B worse)' after 8 pairs; "
        "sequential: cleaned vs the baseline on libero_goal decided 'differs (B worse)' after 9 pairs")
    assert sb.skip_reason(Case(*late, "none"), plan, decided) is None  # none's own baseline comparison runs on
    assert not decided[none_gate].stopped


def _spread_breaks(every: int, effect: float, count: int = 400):
    """A plan of ``count`` pairs against a baseline that succeeds everywhere, and a run that breaks
    one pair in ``every`` (in the played order): a small drop, decided late (one comparison: alpha 0.05)."""
    cases = [Case("libero_goal", t, i, 7, "none") for t in range(10) for i in range(count // 10)]
    plan = sb.make_plan(cases, 0.05, effect, seed=0, baseline={c.id: True for c in cases})
    order = plan.gate_comparisons[0].order
    run = [_record(Case(*k, "none"), n % every != every - 1) for n, k in enumerate(order)]
    return plan, run


def test_a_regression_is_differs_b_worse_with_a_drop_of_at_least_the_minimum_effect_over_the_pairs_used():
    plan, run = _spread_breaks(every=20, effect=0.01)
    (verdict,) = sequential_gate(plan, run, GateSettings(min_effect=0.05)).verdicts
    assert verdict.decision.label == "differs (B worse)" and verdict.decision.breaks == 8
    assert verdict.decision.pairs == 160 and abs(verdict.drop - 0.05) < 1e-12 and verdict.regressed
    (verdict,) = sequential_gate(plan, run, GateSettings(min_effect=0.10)).verdicts
    assert verdict.decision.label == "differs (B worse)" and not verdict.regressed  # significant, but too small
    gate = sequential_gate(plan, run[:100], GateSettings())  # stopped playing early: needs more pairs
    assert not gate.verdicts[0].decided and not gate.regressions and gate.pairs_used == 100


def _gate_json(tmp_path, run_id) -> dict:
    return json.loads((tmp_path / "reports" / run_id / "gate.json").read_text())


def _played_and_skipped(out: str) -> tuple[int, int]:
    """From pytest's last line ("53 passed, 47 skipped in 7.1s"; a count it leaves out is 0)."""
    last = out.strip().splitlines()[-1]
    return tuple(int(m.group(1)) if (m := re.search(rf"(\d+) {word}", last)) else 0 for word in ("passed", "skipped"))


GATED = ("--modes", "none,cleaned", "--episodes", "5", "--gate")


def _record_standin_baseline(tmp_path):
    """The stand-in baseline: every case succeeds; a gated run without one writes it and fails."""
    out = _bench(tmp_path, "baseline", *GATED, "--baselines-dir", str(tmp_path / "baselines"), failing_modes="")
    assert out.returncode == 1 and "MISSING BASELINE" in out.stdout, out.stdout[-3000:]
    (path,) = (tmp_path / "baselines" / "recorded").glob("scripted__scene__none+cleaned__libero_goal__*.json")
    return path


def test_gate_sequential_fails_a_planted_regression_and_passes_a_replay_with_cases_skipped(tmp_path):
    _record_standin_baseline(tmp_path)
    args = (*GATED, "--sequential", "--baselines-dir", str(tmp_path / "baselines"))
    regressed = _bench(tmp_path, "regressed", *args, failing_modes="cleaned")  # cleaned breaks every case
    assert regressed.returncode == 1, regressed.stdout[-3000:] + regressed.stderr[-3000:]
    # none: 'no difference above 0.1' after 44 of 50 pairs; cleaned 'differs (B worse)' after 9 (alpha 0.05/2)
    assert _played_and_skipped(regressed.stdout) == (53, 47)
    assert ("REGRESSION cleaned vs the baseline on libero_goal: differs (B worse) after 9 of 50 pairs "
            "(9 breaks vs 0 fixes, -100.0 points over them)") in regressed.stdout
    assert "decided 'differs (B worse)' after 9 pairs" in regressed.stdout  # the skipped cases' reason (-rs)
    assert "[cleaned]: 100.0% -> 0.0% (-100.0 points, n=9/9" in regressed.stdout  # the fixed test, for information:
    assert "[decided sequentially]" in regressed.stdout  # it does not gate a decided suite and mode
    record = _gate_json(tmp_path, "regressed")
    seq = record["sequential"]
    assert record["failed"] and seq["procedure"] == "sequential" and (seq["alpha"], seq["alpha_each"]) == (0.05, 0.025)
    assert (seq["effect"], seq["pairs_used"], seq["pairs_total"]) == (0.1, 53, 100)
    assert [(c["mode"], c["decision"], c["pairs"], c["regressed"]) for c in seq["comparisons"]] == [
        ("none", "no difference above 0.1", 44, False), ("cleaned", "differs (B worse)", 9, True)]
    assert any(line.startswith("gate: sequential paired test against the recorded baseline") for line in record["lines"])
    after = SimpleNamespace(run=str(tmp_path / "reports" / "regressed"), baselines=str(tmp_path / "baselines"),
                            strict=False, against=None, alpha=0.05, min_effect=0.05, max_error_rate=0.02)
    assert run_gate(after) == 1 and _gate_json(tmp_path, "regressed")["lines"] == record["lines"]  # `bridgelang gate`

    replay = _bench(tmp_path, "replay", *args, "--strict", failing_modes="")  # the baseline's own outcomes
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    assert _played_and_skipped(replay.stdout) == (88, 12)  # both modes 'no difference above 0.1' after 44 of 50
    seq = _gate_json(tmp_path, "replay")["sequential"]
    assert [(c["decision"], c["pairs"]) for c in seq["comparisons"]] == [("no difference above 0.1", 44)] * 2
    assert "gate: passed" in replay.stdout and "FLIPPED" not in replay.stdout


def test_gate_sequential_gives_the_same_verdicts_under_xdist(tmp_path):
    _record_standin_baseline(tmp_path)
    args = (*GATED, "--sequential", "--strict", "--baselines-dir", str(tmp_path / "baselines"), "-n", "2")
    regressed = _bench(tmp_path, "regressed", *args, failing_modes="cleaned")
    assert regressed.returncode == 1, regressed.stdout[-3000:] + regressed.stderr[-3000:]
    played, skipped = _played_and_skipped(regressed.stdout)
    assert played + skipped == 100 and 1 <= skipped <= 47  # it may stop later than serially, never earlier
    record = _gate_json(tmp_path, "regressed")
    assert [(c["mode"], c["decision"], c["pairs"], c["regressed"]) for c in record["sequential"]["comparisons"]] == [
        ("none", "no difference above 0.1", 44, False), ("cleaned", "differs (B worse)", 9, True)]
    cleaned_played = sum('"mode": "cleaned"' in line for line in
                         (tmp_path / "reports" / "regressed" / "episodes.jsonl").read_text().splitlines())
    assert len(record["flipped"]) == cleaned_played >= 9  # --strict: every flip among the cases played
    replay = _bench(tmp_path, "replay", *args, failing_modes="")
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    played, skipped = _played_and_skipped(replay.stdout)
    # a replay stops only 6 pairs before the cap, within what xdist's lag can play (measured 0-10 skipped)
    assert played + skipped == 100 and skipped <= 12
    seq = _gate_json(tmp_path, "replay")["sequential"]
    assert [(c["decision"], c["pairs"]) for c in seq["comparisons"]] == [("no difference above 0.1", 44)] * 2


def test_gate_sequential_never_writes_a_missing_baseline_and_refuses_force_regen(tmp_path):
    missing = _bench(tmp_path, "missing", *GATED, "--sequential", "--baselines-dir", str(tmp_path / "none-here"))
    assert missing.returncode == 1 and "not written from a --sequential run" in missing.stdout, missing.stdout[-3000:]
    assert not (tmp_path / "none-here" / "recorded").exists()
    out = _bench(tmp_path, "regen", *GATED, "--sequential", "--force-regen", "--collect-only")
    assert out.returncode == 4 and "--force-regen writes the baseline from every case" in out.stderr
    out = _bench(tmp_path, "only-none", "--modes", "none", "--sequential", "--collect-only")
    assert out.returncode == 4 and "(or add --gate: each mode against its recorded baseline)" in out.stderr
    out = _bench(tmp_path, "gated-none", "--modes", "none", "--gate", "--sequential", "--collect-only")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
