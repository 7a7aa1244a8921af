"""``baselines/sequential/summary.json``: the sequential test against the fixed design, from the
committed runs and by simulation (``bridgelang sequential summary`` writes it; a test
regenerates it and compares).

The comparisons, each on its shared cases in the seeded stratified order (arm A first):

- the learned-state six-mode runs (``baselines/recorded/learned-state__...__d2e2d4e7bbad.json``,
  4 suites x 10 tasks x init states 0-9): every mode against ``none``;
- the learned-state ``recovery`` checkpoint (``...__none__...__3ad2c2f271ea.json``, init states
  0-49) against the shipped checkpoint's ``none`` (the six-mode runs): the shared init states 0-9.
  The tables ``baselines/learned-state*-none-4suites-i00-49.json`` keep per-task counts only, no
  per-case outcome, so they cannot be paired;
- the language runs (``baselines/language/runs/*.json``): every arm against ``none`` under the
  arms' seed, and the null flip pairs (``none`` against ``none`` under another seed);
- the simulator paths (``baselines/sim_paths/*.json``): ``fast`` and the replayed ``stock``
  (``noise``) against ``stock``.
"""

from __future__ import annotations

import glob
import json
from dataclasses import dataclass
from pathlib import Path

from bridgelang.analysis.baselines import baseline_records, read_baseline
from bridgelang.analysis.language import main_arms, null_replay, read_language_runs
from bridgelang.analysis.pairs import Paired, outcomes, pair
from bridgelang.analysis.sequential import DIFFERS, Design, run_pairs
from bridgelang.analysis.sequential_sim import fixed_power, null_comparisons, planted, split
from bridgelang.analysis.stats import Rate
from bridgelang.core.case import mode_order

ROOT = Path("baselines")
SUMMARY = ROOT / "sequential" / "summary.json"
SIX_MODES = "recorded/learned-state__scene__none+cleaned+raw+full+random+common_action__*__d2e2d4e7bbad.json"
RECOVERY = "recorded/learned-state__scene__none__*__3ad2c2f271ea.json"
SEED = 0  # the order seed and the simulations' seed
NULL_SIMS = 10_000
POWER_SIMS = 2_000
POWER_DISCORDANCE = (0.10, 0.20, 0.30)
NULL_ORDERS = 200  # the recorded null pairs are replayed in this many seeded orders
MAX_PAIRS = 400  # the simulations' cap: the committed comparisons' fixed n


@dataclass(frozen=True)
class Comparison:
    name: str
    reference: dict  # arm A: case -> success
    other: dict  # arm B
    null: bool = False  # nothing changed but the seed or the simulator path: a recorded null pair


def fixed_decision(p: Paired, alpha: float) -> str:
    """The fixed design's verdict on two arms' paired outcomes (``analysis.pairs.pair``)."""
    if p.p_value < alpha:
        return "differs (B better)" if p.fixes > p.breaks else "differs (B worse)"
    return "not significant"


def _records(root: Path, pattern: str) -> list:
    return [r for path in sorted(glob.glob(str(root / pattern))) for r in baseline_records(read_baseline(Path(path)))]


def learned_state(root: Path) -> list[Comparison]:
    records = _records(root, SIX_MODES)
    none = outcomes(records, "none")
    out = [Comparison(f"learned-state {m} vs none", none, outcomes(records, m))
           for m in mode_order({r.mode for r in records}) if m != "none"]
    recovery = outcomes(_records(root, RECOVERY), "none")
    if recovery:
        out.append(Comparison("learned-state recovery vs shipped checkpoint (none)", none, recovery))
    return out


def language(root: Path) -> list[Comparison]:
    out = []
    for label, (_, records) in read_language_runs(root / "language" / "runs").items():
        arms = main_arms(records)
        none = outcomes(arms, "none")
        out += [Comparison(f"language {label} {m} vs none", none, outcomes(arms, m))
                for m in mode_order({r.mode for r in arms}) if m != "none"]
        replay = null_replay(records)
        by_case = {k[:3]: v for k, v in none.items()}
        other = {(r.suite, r.task_id, r.init_state): r.succeeded for r in replay}
        if other:  # a null pair: the same case under another seed
            out.append(Comparison(f"language {label} none vs none (seed {sorted({r.seed for r in replay})})",
                                  {k: by_case[k] for k in other if k in by_case}, other, null=True))
    return out


def sim_paths(root: Path) -> list[Comparison]:
    out = []
    for path in sorted((root / "sim_paths").glob("*.json")):
        results = json.loads(path.read_text())["results"]
        arms = {name for r in results for name in r["arms"]}
        stock = {_case(r): r["arms"]["stock"]["success"] for r in results if "stock" in r["arms"]}
        for arm in sorted(arms - {"stock"}):
            other = {_case(r): r["arms"][arm]["success"] for r in results if arm in r["arms"]}
            out.append(Comparison(f"sim paths {arm} vs stock ({path.stem})", stock, other, null=True))
    return out


def _case(result: dict) -> tuple:
    return (result["suite"], result["task_id"], result["init_state"])


def comparisons(root: Path = ROOT) -> list[Comparison]:
    return learned_state(root) + language(root) + sim_paths(root)


def compare(comparison: Comparison, alpha: float, effect: float, seed: int) -> dict:
    shared = comparison.reference.keys() & comparison.other.keys()
    design = Design(alpha=alpha, effect=effect, max_pairs=len(shared))
    decision = run_pairs(comparison.reference, comparison.other, design, seed)
    p = pair(comparison.reference, comparison.other)
    return {"name": comparison.name, "fixed_pairs": len(shared), "sequential_pairs": decision.pairs,
            "fixed_decision": fixed_decision(p, alpha),
            "sequential_decision": decision.label, "fixes": p.fixes, "breaks": p.breaks,
            "mcnemar_p": float(f"{p.p_value:.4g}")}


def agrees(row: dict) -> bool:
    """The sequential rule agrees where the fixed design decides (a difference, same direction)."""
    return row["fixed_decision"] == "not significant" or row["fixed_decision"] == row["sequential_decision"]


def _rate(rate: Rate) -> dict:
    lo, hi = rate.interval
    return {"rate": round(rate.value, 5), "trials": rate.trials, "successes": rate.successes,
            "wilson95": [round(lo, 5), round(hi, 5)]}


def recorded_null(alpha: float, effect: float, seed: int, orders: int, root: Path = ROOT) -> dict:
    """The recorded null pairs played in ``orders`` seeded orders: how often each said "differs"."""
    out = {}
    for c in comparisons(root):
        if c.null:
            design = Design(alpha=alpha, effect=effect, max_pairs=len(c.reference.keys() & c.other.keys()))
            said = sum(run_pairs(c.reference, c.other, design, seed + k).verdict == DIFFERS for k in range(orders))
            out[c.name] = _rate(Rate(said, orders))
    return out


def simulated(alpha: float, effect: float, seed: int, null_sims: int, power_sims: int) -> dict:
    design = Design(alpha=alpha, effect=effect, max_pairs=MAX_PAIRS)
    null = null_comparisons(design, null_sims, seed)
    power = []
    for d in POWER_DISCORDANCE:
        got = planted(design, effect, d, power_sims, seed)
        power.append({"discordance": d, "effect": effect, "max_pairs": MAX_PAIRS, "power": _rate(got.right_direction),
                      "mean_pairs": round(got.mean_pairs, 1), "false_no_difference": _rate(got.no_difference),
                      "fixed_power": round(fixed_power(MAX_PAIRS, *split(effect, d), alpha), 4)})
    return {"null_simulations": null_sims, "null_discordance": [0.05, 0.30], "null_max_pairs": MAX_PAIRS,
            "false_positive_rate": round(null.differs.value, 5), "false_positive_upper": round(null.differs.interval[1], 5),
            "false_positive": _rate(null.differs), "null_mean_pairs": round(null.mean_pairs, 1), "power": power}


def summary(root: Path = ROOT, alpha: float = 0.05, effect: float = 0.10, seed: int = SEED,
            null_sims: int = NULL_SIMS, power_sims: int = POWER_SIMS, null_orders: int = NULL_ORDERS) -> dict:
    rows = [compare(c, alpha, effect, seed) for c in comparisons(root)]
    fixed, sequential = sum(r["fixed_pairs"] for r in rows), sum(r["sequential_pairs"] for r in rows)
    return {"alpha": alpha, "effect": effect, "seed": seed, "unit": "pairs (each pair is two episodes)",
            **simulated(alpha, effect, seed, null_sims, power_sims),
            "recorded_null_orders": recorded_null(alpha, effect, seed, null_orders, root),
            "comparisons": rows, "fixed_total": fixed, "sequential_total": sequential,
            "saving": round(1 - sequential / fixed, 4) if fixed else None,
            "same_decisions": all(agrees(r) for r in rows)}


def text(doc: dict) -> list[str]:
    """The figures as lines: the simulation, then each comparison, then the totals."""
    fp = doc["false_positive"]
    lines = [(f"null: {fp['successes']}/{fp['trials']} simulated comparisons decided 'differs' = "
              f"{100 * fp['rate']:.2f}% (95% upper {100 * doc['false_positive_upper']:.2f}%) at alpha {doc['alpha']}")]
    for p in doc["power"]:
        lines.append(f"power at effect {p['effect']:g}, discordance {p['discordance']:g}, cap {p['max_pairs']}: "
                     f"{100 * p['power']['rate']:.1f}% {p['power']['wilson95']} (fixed McNemar {100 * p['fixed_power']:.1f}%), "
                     f"mean {p['mean_pairs']} pairs")
    for name, r in doc["recorded_null_orders"].items():
        lines.append(f"recorded null {name}: 'differs' in {r['successes']}/{r['trials']} seeded orders "
                     f"(95% upper {100 * r['wilson95'][1]:.2f}%)")
    for r in doc["comparisons"]:
        saved = 1 - r["sequential_pairs"] / r["fixed_pairs"]
        lines.append(f"{r['name']}: fixed {r['fixed_pairs']} pairs -> {r['fixed_decision']} (p = {r['mcnemar_p']:.3g}); "
                     f"sequential {r['sequential_pairs']} pairs -> {r['sequential_decision']} (saves {100 * saved:.0f}%)")
    lines.append(f"total: fixed {doc['fixed_total']} pairs, sequential {doc['sequential_total']} "
                 f"({100 * doc['saving']:.1f}% fewer); same decision wherever the fixed design decides: {doc['same_decisions']}")
    return lines


def write_summary(out: Path = SUMMARY, root: Path = ROOT, **kw) -> dict:
    doc = summary(root, **kw)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return doc
