"""``bridgelang report reports/<run-id>``: the run as markdown and one self-contained HTML file.

Tables follow the paper's layouts: T1 overall by suite (none vs cleaned), T2 semantic controls
(cleaned, random, common_action), T3 composition (cleaned, full, raw), T4 planner variants
(when several planners ran). Each of our cells is rate, 95% Wilson interval and n; the paper's
numbers sit in their own column group, labelled published, and are never mixed with ours.
Then the asymmetry check, its noise floor, plan executability against fixes and breaks, failure modes,
partial credit (mean progress beside the rate, where the records have it), per-task rates, replay videos, one
section per gated run (its verdict, every flipped episode linked to its record and video), the plots, and the runs'
commits, config hashes and versions (the full config behind a collapsed element). The page opens with a table of
contents (``report_page``).
"""

from __future__ import annotations

import base64
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from tabulate import tabulate

from bridgelang.analysis import baselines as bl
from bridgelang.analysis import delivery
from bridgelang.analysis import language as lang
from bridgelang.analysis import report_plots, summary
from bridgelang.analysis.executability import executability_rows
from bridgelang.analysis.failure_modes import (
    DEFAULT_THRESHOLDS,
    FAILURE_MODES,
    failure_counts,
)
from bridgelang.analysis.pairs import (
    ALL,
    asymmetry,
    null_floor,
    ratio_text,
    split_null,
    success_rate,
)
from bridgelang.analysis.report_gate import flipped_records, gate_section, read_gate, records_section
from bridgelang.analysis.report_page import Section, collapsible, esc, html_page, html_table, markdown_page, written_by
from bridgelang.analysis.report_provenance import provenance_section, report_commit
from bridgelang.analysis.stats import Mean
from bridgelang.analysis.summary import modes_of, suites_of
from bridgelang.core.run import RunMeta
from bridgelang.core.store import read_run

LAYOUTS = {  # table -> (title, our modes in row order); T2 and T3 need one of their own arms beyond cleaned
    "T1": ("Overall performance by suite", ("none", "cleaned")),
    "T2": ("Semantic controls: cleaned subgoals vs length-matched strings", ("cleaned", "random", "common_action")),
    "T3": ("Composition: cleaned vs full three-part text vs raw subgoals", ("cleaned", "full", "raw")),
}
SHARED_ROW = {"T2": "cleaned", "T3": "cleaned"}  # a row T1 shows already: alone it is no table of its own
POOLED = "all (pooled)"


@dataclass
class Table:
    key: str
    title: str
    headers: list[str]
    rows: list[list[str]]
    note: str = ""

    def section(self) -> Section:
        note = f"<p class='note'>{esc(self.note)}</p>" if self.note else ""
        md = tabulate(self.rows, headers=self.headers, tablefmt="github") + (f"\n\n{self.note}" if self.note else "")
        return Section(self.key, f"{self.key}. {self.title}", html_table(self.headers, self.rows) + note, md)

    def markdown(self) -> str:
        section = self.section()
        return f"### {section.title}\n\n{section.markdown}"


def _cell(records: list) -> str:
    return success_rate(records).percent() if records else "-"


def paper_table(key: str, records: list, published: dict, planners: list[str] | None = None) -> Table | None:
    """One of T1-T3 (rows = modes) or T4 (rows = planners, mode cleaned), ours then published."""
    suites = suites_of(records)
    if key == "T4":
        title, rows_by = "Planner variants (mode cleaned)", [("planner", p) for p in planners or []]
        chosen = [r for r in records if r.mode == "cleaned"]
    else:
        title, modes = LAYOUTS[key]
        rows_by = [("mode", m) for m in modes if any(r.mode == m for r in records)]
        chosen = records
    if not [v for _, v in rows_by if v != SHARED_ROW.get(key)]:
        return None
    paper_suites = [s for s in suites if s in published["suites"]]
    pooled = len(suites) > 1
    headers = ([rows_by[0][0]] + [f"ours: {s}" for s in suites] + ([f"ours: {POOLED}"] if pooled else [])
               + [f"published: {s}" for s in paper_suites] + ["published: avg of 4 suites"])
    rows = []
    for field_name, value in rows_by:
        mine = [r for r in chosen if getattr(r, field_name) == value]
        row = [value] + [_cell([r for r in mine if r.suite == s]) for s in suites] + ([_cell(mine)] if pooled else [])
        paper_row = bl.published_row(published, key, field_name, value)
        if paper_row:
            row += [f"{paper_row['rates'][published['suites'].index(s)]:.1f}%" for s in paper_suites]
            row.append(f"{paper_row['avg']:.2f}%")
        else:
            row += ["-"] * (len(paper_suites) + 1)
        rows.append(row)
    note = (f"Ours: rate [95% Wilson] n = episodes. Published: {published['source']}; "
            f"{published['episodes_per_suite']} episodes per suite, OpenVLA policy - not the same policy or planner as ours.")
    return Table(key, title, headers, rows, note)


NOT_MEASURED = "not measured"
NULL_HOW = ("play `none` again under another seed (`--modes none --seeds 8`, same init states) and report both runs "
            "together")


def published_asymmetry(published: dict) -> str:
    """What the paper says about breaks: no pair counts, only the claim and T1's net change."""
    none = bl.published_row(published, "T1", "mode", "none")
    cleaned = bl.published_row(published, "T1", "mode", "cleaned")
    if not (none and cleaned):
        return ""
    net = ", ".join(f"{s} {c - n:+.1f}" for s, n, c in zip(published["suites"], none["rates"], cleaned["rates"]))
    return (f" Published ({published['source']}): no fix or break counts are given; the paper states that a cleaned "
            f"plan frequently converts failures into successes and that it 'rarely' observes the opposite (its Fig. 4). "
            f"Its net change, cleaned minus none (T1, points of success rate): {net}.")


def asymmetry_table(records: list, null: dict | None = None, published: dict | None = None) -> Table | None:
    """Each mode against ``none``, with the noise floor beside it: the pairs a seed change
    alone flips (``null``, per suite) against the pairs the text flipped (fixes + breaks)."""
    null = null or {}
    rows = []
    for a in asymmetry(records):
        p = a.paired
        floor = null.get(a.suite)
        rows.append([a.mode, a.suite, p.n, str(p.reference_rate), str(p.other_rate), p.fixes, p.breaks,
                     ratio_text(p.break_fix_ratio), f"{p.p_value:.3g}",
                     f"{p.fixes + p.breaks}/{p.n} ({100 * (p.fixes + p.breaks) / p.n:.1f}%)",
                     floor.text() if floor else NOT_MEASURED])
    if not rows:
        return None
    if null:
        any_row = next(iter(null.values()))
        seeds = f"seed {_seeds(any_row.reference_seeds)} vs {_seeds(any_row.other_seeds)}"
        note = (f"Null flips: `none` against `none` replayed under another seed ({seeds}) on the same (task, init "
                "state): no text changed, so these pairs flipped by the seed alone (LIBERO re-samples the fixtures' "
                "placement, ~1 cm, from the seed). A mode's fixes + breaks are the text's effect only above that floor.")
    else:
        note = f"Null flips not measured: {NULL_HOW}."
    note += published_asymmetry(published) if published else ""
    return Table("A", "Asymmetry: each mode against none on identical (task, init state, seed) cases",
                 ["mode", "suite", "pairs", "none", "mode", "fixes (fail->success)", "breaks (success->fail)",
                  "break/fix", "exact McNemar p (two-sided)", "discordant (fixes + breaks)",
                  "null flips (none vs none, another seed)"], rows, note)


def null_table(rows: list) -> Table:
    body = [[r.suite, _seeds(r.reference_seeds), _seeds(r.other_seeds), r.paired.n, str(r.paired.reference_rate),
             str(r.paired.other_rate), r.paired.fixes, r.paired.breaks, str(r.flip_rate)] for r in rows]
    return Table("N", "Noise floor: none against none under another seed, same (task, init state)",
                 ["suite", "seed", "replayed under seed", "pairs", "none", "none (replay)", "fail->success",
                  "success->fail", "flipped [95% Wilson]"], body,
                 note="Published measurements on other harnesses show 21-29% of paired episodes flipping under a "
                      "seed change; a break or fix count is read against this floor.")


def delivery_table(records: list, null: dict) -> Table | None:
    """The plan appended against delivered subgoal by subgoal (``analysis.delivery``)."""
    rows = delivery.table_rows(delivery.delivery_rows(records), null)
    if not rows:
        return None
    return Table("S", "Delivery: the plan appended once against one subgoal at a time, on identical cases",
                 delivery.HEADERS, rows, delivery.NOTE)


def executability_table(records: list) -> Table | None:
    rows = []
    for row in executability_rows(records):
        p = row.paired
        if not p.n:
            continue
        mean = "n/a" if row.mean is None else f"{row.mean:.3f}"
        rows.append([row.mode, mean, row.bin, p.n, str(p.reference_rate), str(p.other_rate), p.fixes, p.breaks,
                     ratio_text(p.break_fix_ratio), "; ".join(row.reasons)])
    if not rows:
        return None
    return Table("X", "Plan executability: fixes and breaks by whether the plan grounds in the scene (all suites)",
                 ["mode", "mean plan_executable", "plans", "pairs", "none", "mode", "fixes", "breaks", "break/fix",
                  "commonest reasons a clause does not ground"], rows,
                 note="plan_executable: the share of a plan's cleaned clauses the shared instruction grammar grounds in "
                      "the episode's first frame (a known action, objects present, a place that exists). Computed on "
                      "the harness side for every planner; the planner never sees the scene through it.")


def _seeds(seeds: tuple) -> str:
    return ",".join(map(str, seeds))


def failure_table(records: list) -> Table:
    rows = []
    suites = suites_of(records)
    for suite in suites + ([ALL] if len(suites) > 1 else []):
        for mode in modes_of(records):
            rs = [r for r in records if r.mode == mode and (suite == ALL or r.suite == suite)]
            if not rs:
                continue
            counts = failure_counts(rs)
            rows.append([suite, mode, len(rs), sum(counts.values())] + [counts.get(m, 0) for m in FAILURE_MODES])
    t = DEFAULT_THRESHOLDS.as_record()
    return Table("F", "Failure modes of failed episodes", ["suite", "mode", "episodes", "failed", *FAILURE_MODES], rows,
                 note="Thresholds: " + ", ".join(f"{k} = {v}" for k, v in t.items()))


def progress_table(records: list) -> Table | None:
    """Partial credit beside the success rate, per suite and mode; None when no record has it
    (every run from before the evaluator watched the goal's conjuncts)."""
    if not any(r.progress is not None for r in records):
        return None
    rows = []
    suites = suites_of(records)
    for suite in suites + ([ALL] if len(suites) > 1 else []):
        for mode in modes_of(records):
            rs = [r for r in records if r.mode == mode and (suite == ALL or r.suite == suite)]
            watched = [r for r in rs if r.progress is not None]
            if not watched:
                continue
            partial = sum(1 for r in watched if not r.succeeded and (r.goals_reached or (0, 0))[0] > 0)
            rows.append([suite, mode, _cell(rs), Mean.of(r.progress for r in watched).percent(),
                         Mean.of(r.progress_max for r in watched).percent(), partial])
    return Table("G", "Partial credit: the goal's conjuncts held", ["suite", "mode", "success", "progress (at the end)",
                                                                     "progress (most at once)", "failed, some goals reached"],
                 rows, "Progress: the share of the task's BDDL goal conjuncts that held, as the evaluator checked "
                       "after every step (the policy reads no goal); mean [95% Wilson on the mean] n = episodes with it.")


def per_task_table(records: list) -> Table:
    rows = []
    tasks = sorted({(r.suite, r.task_id) for r in records}, key=lambda k: (suites_of(records).index(k[0]), k[1]))
    modes = modes_of(records)
    language = {(r.suite, r.task_id): r.task for r in records}
    for suite, task in tasks:
        rs = [r for r in records if (r.suite, r.task_id) == (suite, task)]
        rows.append([suite, f"t{task:02d}"] + [_cell([r for r in rs if r.mode == m]) for m in modes] + [language[(suite, task)]])
    return Table("P", "Per task", ["suite", "task", *modes, "instruction"], rows)


def contrast_table(records: list) -> Table | None:
    """The language instrument's contrasts, where the run played both arms of one."""
    rows = [[c.name, f"{c.a} vs {c.b}", c.scope, c.paired.n, c.paired.other_rate.percent(), c.paired.reference_rate.percent(),
             c.paired.fixes, c.paired.breaks, f"{c.paired.p_value:.3g}"] for c in lang.contrast_rows(records)]
    if not rows:
        return None
    return Table("C", "Contrasts: what moved the rate", ["contrast", "pair", "scope", "pairs", "first arm", "second arm",
                                                          "first only", "second only", "McNemar p (exact, two-sided)"],
                 rows, "; ".join(f"{n}: {a} against {b} ({why})" for n, a, b, why in lang.CONTRASTS))


def probe_table(records: list) -> Table | None:
    """Following and shortcut on the probe suites (a scene made for another task)."""
    found = lang.probe(records)
    if found is None:
        return None
    rows = [[suite, found_rate.following.percent(), found_rate.shortcut.percent()]
            for suite in found.suites for found_rate in [lang.probe([r for r in records if r.suite == suite])]]
    rows.append(["all probe suites", found.following.percent(), found.shortcut.percent()])
    return Table("L", "The language-following probe", ["suite", "following (instructed goal reached)",
                                                        "shortcut (the scene's own task's goal reached)"], rows,
                 "The evaluator checks both BDDL goals after every step; the policy reads neither.")


def build_tables(records: list, published: dict) -> list[Table]:
    """The paper's tables and the asymmetry check on the arms' seeds; a ``none`` replay under
    another seed is kept out of them and measures the noise floor."""
    records, replay = split_null(records)
    floor = null_floor(records, replay)
    planners = sorted({r.planner for r in records})
    tables = [paper_table(k, records, published) for k in ("T1", "T2", "T3")]
    if len(planners) > 1:
        tables.append(paper_table("T4", records, published, planners))
    tables += [asymmetry_table(records, {row.suite: row for row in floor}, published), null_table(floor) if floor else None,
               delivery_table(records, {row.suite: row for row in floor}),
               contrast_table(records), probe_table(records), executability_table(records), failure_table(records),
               progress_table(records), per_task_table(records)]
    return [t for t in tables if t is not None]


@dataclass
class ReportedRun:
    dir: Path
    meta: RunMeta
    records: list
    gate: dict | None  # gate.json, when the run was gated

    @property
    def by_case(self) -> dict:
        return {r.case_id: r for r in self.records}


def load_runs(run_dirs: list[Path], suites: list[str] | None = None) -> list[ReportedRun]:
    """The runs' records (only ``suites`` when given), run.json metadata and gate verdicts."""
    runs = []
    for run_dir in map(Path, run_dirs):
        meta, records = read_run(run_dir, need_meta=False)
        for r in records:  # videos are indexed relative to their run: resolve them for any output folder
            r.video = str(run_dir / r.video) if r.video else None
        if suites:
            records = [r for r in records if r.suite in suites]
        runs.append(ReportedRun(run_dir, meta or RunMeta(run_id=run_dir.name), records, read_gate(run_dir)))
    if not any(run.records for run in runs):
        raise ValueError(f"no episodes in {', '.join(map(str, run_dirs))}" + (f" for suites {suites}" if suites else ""))
    return runs


def write_report(run_dirs: list[Path], out_dir: Path | None = None, baselines_dir: Path = bl.DEFAULT_DIR,
                 suites: list[str] | None = None) -> tuple[Path, Path]:
    """Write report.md, report.html and the plots' PNGs; returns the two report paths."""
    run_dirs = [Path(d) for d in run_dirs]
    out_dir = Path(out_dir or run_dirs[0])
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = load_runs(run_dirs, suites)
    records = [r for run in runs for r in run.records]
    tables = build_tables(records, bl.published_tables(baselines_dir))
    plots = report_plots.make_plots(split_null(records)[0], out_dir)  # the tables' arms: a none replay is no arm
    title = f"bridgelang report: {', '.join(run.meta.run_id for run in runs)}"
    gated = [(run.meta.run_id, run.gate, run.by_case) for run in runs if run.gate]
    video = partial(_video_href, out_dir=out_dir)
    sections = ([t.section() for t in tables] + _video_sections(records, video)
                + [gate_section(run_id, gate, by_case, video) for run_id, gate, by_case in gated]
                + [_plot_section(plots), records_section(flipped_records(gated)), provenance_section(runs)])
    sections = [s for s in sections if s is not None]
    label, (written_md, written_html) = f"{summary.labels(records)}. {len(records)} episodes.", written_by(
        "bridgelang report", report_commit())
    md_path, html_path = out_dir / "report.md", out_dir / "report.html"
    md_path.write_text(markdown_page(title, [label, written_md], sections))
    html_path.write_text(html_page(title, [f"<p>{esc(label)}</p>", written_html], sections))
    return md_path, html_path


def _video_href(record, out_dir: Path) -> str | None:
    return os.path.relpath(record.video, out_dir) if record.video else None


def _video_sections(records: list, video_href) -> list[Section]:
    videos = [(r.case_id, video_href(r), r.succeeded) for r in sorted(records, key=lambda r: r.case) if r.video]
    if not videos:
        return []
    items = "".join(f"<li><a href='{esc(path)}'>{esc(case)}</a> ({'success' if ok else 'failure'})</li>"
                    for case, path, ok in videos)
    md = "\n".join(f"- [{case}]({path}) ({'success' if ok else 'failure'})" for case, path, ok in videos)
    summary_line = f"{len(videos)} video{'s' if len(videos) > 1 else ''}"
    return [Section("videos", "Replay videos", collapsible(summary_line, f"<ul>{items}</ul>", len(videos)), md)]


PLOT_CAPTIONS = {"suite_rates": "Success by suite and mode, 95% Wilson whiskers",
                 "fix_break": "Fixes and breaks of each mode against none on identical cases",
                 "failure_modes": "Failure modes of the failed episodes, by mode"}


def _plot_section(plots: dict) -> Section:
    figures = "".join(  # embedded: the file opens anywhere on its own
        f"<figure id='plot-{name}'><img alt='{esc(PLOT_CAPTIONS.get(name, name))}' "
        f"src='data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}'>"
        f"<figcaption>{esc(PLOT_CAPTIONS.get(name, name))}</figcaption></figure>" for name, path in plots.items())
    md = "\n\n".join(f"![{PLOT_CAPTIONS.get(name, name)}]({path.name})" for name, path in plots.items())  # beside report.md
    return Section("plots", "Plots", f"<div class='figures'>{figures}</div>", md)
