"""Where a report's numbers come from, compactly: one row per run (its commit, config hash, who
played what), the package versions, and the full config and command lines behind a collapsed
element."""

from __future__ import annotations

import json

from tabulate import tabulate

from bridgelang.analysis.report_page import Section, esc, html_table, md_collapsible
from bridgelang.core.store import git_commit

DIRTY_NOTE = ("A commit ending in +dirty: the run was played on a checkout with uncommitted changes to tracked files, "
              "so its code is that commit plus changes it did not record.")
META_KEYS = ("run_id", "commit", "config", "config_hash", "seeding", "sim", "failure_mode_thresholds", "args")


def span(values) -> str:
    """``0-9`` for a run of consecutive integers, else the values comma-separated."""
    values = list(values or ())
    if len(values) > 2 and all(isinstance(v, int) for v in values) and values == list(range(values[0], values[-1] + 1)):
        return f"{values[0]}-{values[-1]}"
    return ", ".join(map(str, values))


def _options(name: str, options: dict) -> str:
    return name + (" (" + ", ".join(f"{k}={v}" for k, v in sorted(options.items())) + ")" if options else "")


def run_rows(runs: list) -> list[list]:
    rows = []
    for run in runs:
        m, c = run.meta, run.meta.config
        played = ([_options(c.policy, c.policy_options), _options(c.planner, c.planner_options), ", ".join(c.suites),
                   ", ".join(c.modes), span(c.init_states), span(c.seeds), m.sim or c.sim] if c else ["-"] * 7)
        rows.append([m.run_id, m.commit or "not recorded", m.config_hash or "-", *played, len(run.records)])
    return rows


RUN_HEADERS = ["run", "played at commit", "config hash", "policy", "planner", "suites", "modes", "init states", "seeds",
               "simulator path", "episodes here"]


def version_rows(runs: list) -> tuple[list[str], list[list]]:
    """One row per distinct set of package versions (the runs that played under it), one column per package."""
    sets: dict[str, list[str]] = {}
    for run in runs:
        for versions in sorted({json.dumps(r.versions, sort_keys=True) for r in run.records}):
            sets.setdefault(versions, []).append(run.meta.run_id)
    parsed = [(json.loads(v), ids) for v, ids in sets.items()]
    packages = sorted({p for v, _ in parsed for p in v})
    if not packages:
        return ["versions of runs", "packages"], [[", ".join(ids), "not recorded"] for _, ids in parsed]
    return ["versions of runs", *packages], [[", ".join(ids), *(v.get(p, "-") for p in packages)] for v, ids in parsed]


def meta_json(runs: list) -> str:
    versions = sorted({json.dumps(r.versions, sort_keys=True) for run in runs for r in run.records})
    return json.dumps({"runs": [{k: run.meta.to_dict()[k] for k in META_KEYS} for run in runs],
                       "versions": [json.loads(v) for v in versions]}, indent=2, default=str)


def report_commit() -> str:
    """The code that wrote the report (its runs' commits are in the table)."""
    return git_commit() or "not known (not a git checkout)"


def provenance_section(runs: list) -> Section:
    rows = run_rows(runs)
    v_headers, v_rows = version_rows(runs)
    dirty = any("+dirty" in str(r[1]) for r in rows)
    note = f"<p class='note'>{esc(DIRTY_NOTE)}</p>" if dirty else ""
    block = meta_json(runs)
    html = (html_table(RUN_HEADERS, rows) + note + html_table(v_headers, v_rows)
            + f"<details><summary>Full config and command lines (JSON)</summary><pre>{esc(block)}</pre></details>")
    md = "\n\n".join([tabulate(rows, headers=RUN_HEADERS, tablefmt="github")] + ([DIRTY_NOTE] if dirty else [])
                     + [tabulate(v_rows, headers=v_headers, tablefmt="github"),
                        md_collapsible("Full config and command lines (JSON)", f"```json\n{block}\n```")])
    return Section("versions", "Runs, versions and config", html, md)
