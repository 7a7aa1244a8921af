"""The sequential paired test: it finds a planted effect, rarely rejects a pure null, decides the
same under the same seed, its committed figures regenerate exactly, the docs' `bridgelang power`
examples are what the command prints, and bad input is one line naming the bad value."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from bridgelang.analysis.sequential import (
    DIFFERS,
    NO_DIFFERENCE,
    Design,
    SequentialPairedTest,
    final_thresholds,
    run_pairs,
    stratified_order,
)
from bridgelang.analysis.sequential_sim import fixed_pairs, fixed_power, null_comparisons, planted, split
from bridgelang.analysis.sequential_summary import SUMMARY, summary
from bridgelang.analysis.stats import mcnemar_exact
from bridgelang.cli import main
from tests.factories import write_run

ROOT = Path(__file__).resolve().parents[1]


def test_a_planted_effect_is_found_early_in_its_direction():
    test = SequentialPairedTest(Design(max_pairs=400))
    rng = np.random.default_rng(1)
    for _ in range(400):  # B fixes 30% of pairs and breaks 5%
        u = rng.random()
        decision = test.update(u < 0.05, 0.05 <= u < 0.35)
        if decision.stopped:
            break
    assert decision.verdict == DIFFERS and decision.direction == "B better" and decision.pairs < 150
    with pytest.raises(ValueError, match="already stopped"):
        test.update(True, False)


def test_no_discordance_stops_for_no_difference():
    cases = [("libero_goal", t, i, 7) for t in range(10) for i in range(10)]
    decision = run_pairs(dict.fromkeys(cases, True), dict.fromkeys(cases, True), Design(max_pairs=100), 0)
    assert decision.verdict == NO_DIFFERENCE and decision.stopped and decision.pairs < 50


def test_the_null_rarely_rejects_and_the_final_look_keeps_alpha():
    got = null_comparisons(Design(max_pairs=200), sims=2000, seed=3)
    assert got.differs.interval[1] <= 0.05  # the upper end of its 95% interval
    # the final look never asks less than the fixed exact McNemar test at the same D
    t = final_thresholds(0.05, 200)
    for d in (10, 50, 200):
        gap = t[d] + (t[d] + d) % 2  # |F - B| has D's parity
        if gap <= d:
            assert mcnemar_exact((d + gap) // 2, (d - gap) // 2) <= 0.05


def test_power_at_the_effect_is_near_the_fixed_designs():
    got = planted(Design(max_pairs=400, effect=0.1), 0.1, 0.2, sims=1000, seed=2)
    fixed = fixed_power(400, *split(0.1, 0.2), 0.05)
    assert got.right_direction.value >= fixed - 0.03 and got.mean_pairs < 250
    n = fixed_pairs(*split(0.1, 0.2), 0.05, 0.8)
    assert fixed_power(n, *split(0.1, 0.2), 0.05) >= 0.8 > fixed_power(n - 1, *split(0.1, 0.2), 0.05) - 0.02


def test_the_order_is_seeded_and_stratified_over_tasks():
    keys = [(s, t, i, 7) for s in ("a", "b") for t in range(3) for i in range(4)]
    order = stratified_order(keys, 5)
    assert order == stratified_order(list(reversed(keys)), 5) != stratified_order(keys, 6)
    assert len({k[:2] for k in order[:6]}) == 6  # the first round holds every task once
    rng = np.random.default_rng(0)
    a, b = ({k: bool(x) for k, x in zip(keys, rng.random(len(keys)) < 0.5)} for _ in range(2))
    assert run_pairs(a, b, Design(max_pairs=24), 5) == run_pairs(a, b, Design(max_pairs=24), 5)


def test_the_committed_summary_regenerates_exactly(monkeypatch):
    monkeypatch.chdir(ROOT)  # the summary names its inputs relative to the repository
    doc = summary()
    assert doc == json.loads((ROOT / SUMMARY).read_text()), "run `bridgelang sequential summary`"
    assert doc["null_simulations"] >= 10_000 and doc["false_positive_upper"] <= doc["alpha"]
    assert doc["same_decisions"] and doc["sequential_total"] <= 0.6 * doc["fixed_total"]


def _docs_examples() -> list[tuple[list[str], str]]:
    text = (ROOT / "docs" / "sequential.md").read_text()
    blocks = re.findall(r"```text\n\$ bridgelang (power[^\n]*)\n(.*?)```", text, flags=re.DOTALL)
    return [(command.split(), output) for command, output in blocks]


@pytest.mark.parametrize("argv, expected", _docs_examples())
def test_the_docs_power_examples_are_what_it_prints(argv, expected, capsys):
    assert main(argv) == 0
    assert capsys.readouterr().out == expected


def test_the_docs_hold_power_examples():
    assert len(_docs_examples()) >= 2


@pytest.mark.parametrize("argv, message", [
    (["power", "--rate-a", "0.5", "--rate-b", "0.6", "--alpha", "1.5"], "alpha must be in (0, 1), got 1.5"),
    (["power", "--rate-a", "0.5", "--rate-b", "0.6", "--discordance", "0.05"], "got 0.05"),
    (["power", "--rate-a", "1.2", "--rate-b", "0.6"], "--rate-a must be a rate in [0, 1], got 1.2"),
    (["compare", "RUNS/a", "RUNS/missing", "--sequential"], "missing/episodes.jsonl not found"),
    (["compare", "RUNS/a", "RUNS/b", "--sequential", "--alpha", "0"], "alpha must be in (0, 1), got 0.0"),
    (["compare", "RUNS/a", "RUNS/b", "--sequential", "--effect", "2"], "effect must be in (0, 1)"),
    (["compare", "RUNS/a", "RUNS/c", "--sequential"], "no shared cases"),
], ids=["power-alpha", "power-discordance", "power-rate", "unknown-run", "compare-alpha", "compare-effect", "no-shared"])
def test_bad_input_is_one_line_naming_the_value(argv, message, tmp_path, capsys):
    _runs(tmp_path)
    argv = [a.replace("RUNS", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def _runs(root: Path) -> None:
    write_run(root, "a", lambda t, i, m: (t + i) % 3 != 0)
    write_run(root, "b", lambda t, i, m: (t + i) % 3 != 0 and m == "none")
    write_run(root, "c", lambda t, i, m: True, tasks=range(20, 22))


def test_compare_sequential_prints_the_stop_beside_mcnemar(tmp_path, capsys):
    _runs(tmp_path)
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--sequential", "--order-seed", "3"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.match(r"sequential \(alpha 0.05, effect 0.1, order seed 3\): differs \(B worse\): stopped after \d+ pairs", line)
    assert "fixed design (200 pairs, exact McNemar): differs (B worse)" in line
