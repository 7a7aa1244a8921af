"""The language table as a report: markdown and one self-contained HTML file, figures only.

``bridgelang language report``: per policy label, every arm against ``none`` (pooled over the
main suites, then per suite), the contrasts that say why, the probe's following and shortcut
rates and the null-flip floor, each from the committed language runs (``analysis.language``).
"""

from __future__ import annotations

import json
from pathlib import Path

from tabulate import tabulate

from bridgelang.analysis import language as lang
from bridgelang.analysis.pairs import Paired
from bridgelang.analysis.report import Table
from bridgelang.analysis.report_page import (
    Section,
    esc,
    html_page,
    html_table,
    markdown_page,
    md_collapsible,
    written_by,
)
from bridgelang.analysis.report_provenance import report_commit
from bridgelang.analysis.stats import Rate
from bridgelang.core.cpu import UNKNOWN

ARM_HEADERS = ["policy", "arm", "scope", "pairs", "none", "arm rate", "fixes", "breaks", "McNemar p (exact, two-sided)"]


def _label(head: dict) -> str:
    control = ", positive control" if head["positive_control"] else ""
    return f"{head['label']} ({head['policy_kind']}{control})"


def _rate(rate: Rate) -> str:
    return rate.percent() if rate.trials else "-"


def _arm_cells(paired: Paired) -> list:
    return [paired.n, _rate(paired.reference_rate), _rate(paired.other_rate), paired.fixes, paired.breaks,
            f"{paired.p_value:.3g}"]


def tables(runs: dict) -> list[Table]:
    arms, by_suite, contrasts, probes = [], [], [], []
    for label, (head, records) in sorted(runs.items()):
        name = _label(head)
        for row in lang.arm_rows(records):
            (arms if row.scope == "pooled" else by_suite).append([name, row.a, row.scope, *_arm_cells(row.paired)])
        for row in lang.contrast_rows(records):
            if row.scope == "pooled":
                p = row.paired
                contrasts.append([name, row.name, f"{row.a} vs {row.b}", p.n, _rate(p.other_rate), _rate(p.reference_rate),
                                  p.fixes, p.breaks, f"{p.p_value:.3g}"])
        found, floor = lang.probe(records), lang.null_flips(records)
        probes.append([name, _rate(found.following) if found else "not measured",
                       _rate(found.shortcut) if found else "not measured", ", ".join(found.suites) if found else "-",
                       floor.text() if floor else "not measured"])
    checks = [[_label(head), name, f"{c['a']} vs {c['b']}", c.get("pairs", "-"), c.get("fixes", "-"), c.get("breaks", "-"),
               f"{c['p']:.3g}" if "p" in c else "-", _holds(c["holds"])]
              for label, (head, records) in sorted(runs.items()) if head["positive_control"]
              for name, c in lang.positive_control_checks(records).items()]
    what = "; ".join(f"{n}: {a} against {b} ({why})" for n, a, b, why in lang.CONTRASTS)
    return [
        Table("L1", "Every arm against none on identical cases, the main suites pooled", ARM_HEADERS, arms,
              "fixes: failed under none, succeeded under the arm; breaks: the reverse. Rates: rate [95% Wilson] n."),
        Table("L2", "Contrasts: what moved the rate", ["policy", "contrast", "pair", "pairs", "first arm", "second arm",
                                                         "first only", "second only", "McNemar p (exact, two-sided)"],
              contrasts, f"first only: succeeded under the first arm, failed under the second. {what}."),
        Table("L3", "The language-following probe and the noise floor",
              ["policy", "following (instructed goal reached)", "shortcut (the scene's own task's goal reached)",
               "probe suites", "null flips (none, another seed)"], probes,
              "Probe: scenes made for another task (libero_goal_other_task, the *_task suites), mode none; the "
              "evaluator checks both goals at every step, the policy reads neither."),
        Table("L4", "Every arm against none, per suite", ARM_HEADERS, by_suite),
        Table("L5", "What a positive control must show", ["policy", "check", "pair", "pairs", "first only",
                                                          "second only", "McNemar p (exact, two-sided)", "verdict"],
              checks, "; ".join(f"{n}: {claim}" for n, _, _, claim in lang.POSITIVE_CONTROL_CHECKS)
              + ". first only: succeeded under the first arm, failed under the second."),
    ]


def _holds(holds: bool | None) -> str:
    return "not measured" if holds is None else ("holds" if holds else "does not hold")


SOURCE_HEADERS = ["policy", "run", "played at commit", "config hash", "CPU class", "episodes"]


def sources_section(runs: dict) -> Section:
    """The language runs each row was recorded from, as a table; the same as JSON behind a collapsed element."""
    sources = {label: [{**{k: s.get(k) for k in ("run_id", "commit", "config_hash", "episodes")},
                        "cpu_class": (s.get("versions") or {}).get("cpu_class", UNKNOWN),
                        **({"baseline": s["baseline"]} if s.get("baseline") else {})} for s in head["sources"]]
               for label, (head, _) in runs.items()}
    rows = [[label, s["run_id"], s["commit"], s["config_hash"], s["cpu_class"], s["episodes"]]
            for label, found in sorted(sources.items()) for s in found]
    block = json.dumps(sources, indent=2)
    html = html_table(SOURCE_HEADERS, rows) + (f"<details><summary>The same as JSON</summary><pre>{esc(block)}</pre>"
                                               "</details>")
    md = tabulate(rows, headers=SOURCE_HEADERS, tablefmt="github") + "\n\n" + md_collapsible(
        "The same as JSON", f"```json\n{block}\n```")
    return Section("runs", "Runs", html, md)


def write_language_report(runs_dir: Path = lang.RUNS_DIR, out: Path = Path("baselines/reports/language")) -> tuple[Path, Path]:
    """``out.md`` and ``out.html`` from the language runs."""
    runs = lang.read_language_runs(runs_dir)
    sections = [t.section() for t in tables(runs) if t.rows] + [sources_section(runs)]
    title = "bridgelang language table: " + ", ".join(sorted(runs))
    written_md, written_html = written_by("bridgelang language report", report_commit())
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    md_path, html_path = out.with_suffix(".md"), out.with_suffix(".html")
    md_path.write_text(markdown_page(title, [written_md], sections))
    html_path.write_text(html_page(title, [written_html], sections))
    return md_path, html_path
