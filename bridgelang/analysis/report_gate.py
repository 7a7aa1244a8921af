"""The report's gate sections: one per gated run, headed with the run, its modes and what it was
compared with, and every episode whose outcome flipped against the baseline, each linked to its
record (on the page) and its replay video (when the run has one)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from bridgelang.analysis.failure_modes import failure_label
from bridgelang.analysis.report_page import Section, collapsible, esc, html_table, md_collapsible
from bridgelang.core.case import Case

# gate.lines() shortens these two lists; the report lists them whole from gate.json's own fields
_SHORTENED = ("flipped (not gated without --strict):", "FLIPPED:")
_RETRACED = re.compile(r"^note: \d+ paired episodes kept their outcome on another trajectory")
_FLIP = re.compile(r"^(?P<suite>\S+) t(?P<task>\d+) i(?P<init>\d+) s(?P<seed>-?\d+) \[(?P<mode>[a-z_]+)\] "
                   r"(?P<was>success|failure)->(?P<now>success|failure)$")


@dataclass
class Flip:
    case_id: str
    was: str
    now: str
    text: str  # the gate's own words, shown where the entry does not parse


def read_gate(run_dir: Path) -> dict | None:
    path = Path(run_dir) / "gate.json"
    return json.loads(path.read_text()) if path.exists() else None


def parse_flip(text: str) -> Flip:
    m = _FLIP.match(text.strip())
    if not m:
        return Flip("", "", "", text)
    case = Case(m["suite"], int(m["task"]), int(m["init"]), int(m["seed"]), m["mode"])
    return Flip(case.id, m["was"], m["now"], text)


def record_anchor(run_id: str, case_id: str) -> str:
    return f"record-{run_id}-{case_id}"


def gate_title(run_id: str, gate: dict) -> str:
    modes = sorted({c["mode"] for c in gate.get("comparisons", [])})
    other = any("compared with" in n and "another configuration" in n for n in gate.get("notes", []))
    against = "another configuration's recorded baseline" if other else "the recorded baseline of its configuration"
    verdict = "FAILED" if gate.get("failed") else "passed"
    scope = f" (mode{'s' if len(modes) > 1 else ''} {', '.join(modes)})" if modes else ""
    return f"Gate: run {run_id}{scope} against {against}: {verdict}"


def _kept_lines(gate: dict) -> list[str]:
    """The gate's lines without the two lists it shortens (they follow in full)."""
    lines = gate.get("lines", [])
    whole = "flipped" in gate
    return [x for x in lines if not (whole and x.startswith(_SHORTENED))
            and not ("retraced" in gate and _RETRACED.match(x))]


def gate_section(run_id: str, gate: dict, records: dict, video_href: Callable) -> Section:
    """``records``: this run's records by case id; ``video_href(record)``: the video's link or None."""
    lines = _kept_lines(gate)
    flips = [parse_flip(t) for t in gate.get("flipped", [])]
    retraced = list(gate.get("retraced", []))
    html_parts = ["<ul>" + "".join(f"<li>{esc(x)}</li>" for x in lines) + "</ul>"]
    md_parts = ["\n".join(f"- {x}" for x in lines)]
    if flips:
        label = f"{len(flips)} paired episodes flipped against the baseline" + (
            "" if gate.get("settings", {}).get("strict") else " (not gated without --strict)")
        rows = [_flip_row(run_id, f, records.get(f.case_id), video_href) for f in flips]
        table = html_table(["case", "baseline", "this run", "how it ended", "steps", "record", "video"], rows, raw=True)
        html_parts.append(collapsible(label, table, len(flips)))
        md_parts.append(md_collapsible(label, "\n".join(f"- {f.case_id or f.text}: {f.was} -> {f.now}" if f.case_id
                                                         else f"- {f.text}" for f in flips)))
    if retraced:
        label = f"{len(retraced)} paired episodes kept their outcome on another trajectory"
        html_parts.append(collapsible(label, "<p>" + ", ".join(esc(c) for c in retraced) + "</p>", len(retraced)))
        md_parts.append(md_collapsible(label, ", ".join(retraced)))
    return Section(f"gate-{run_id}", gate_title(run_id, gate), "".join(html_parts), "\n\n".join(md_parts))


def _flip_row(run_id: str, flip: Flip, record, video_href: Callable) -> list[str]:
    if not flip.case_id:
        return [esc(flip.text), "", "", "", "", "-", "-"]
    if record is None:
        return [esc(flip.case_id), esc(flip.was), esc(flip.now), "not in this report's records", "", "-", "-"]
    href = video_href(record)
    video = f"<a href='{esc(href)}'>video</a>" if href else "none recorded"
    return [esc(flip.case_id), esc(flip.was), esc(flip.now), esc(_ending(record)), record.steps,
            f"<a href='#{esc(record_anchor(run_id, flip.case_id))}'>record</a>", video]


def _ending(record) -> str:
    return "success" if record.succeeded else (failure_label(record) or record.status)


def records_section(flipped: list[tuple[str, object]]) -> Section | None:
    """Every flipped episode's record, each collapsed, as the gate sections link to them."""
    if not flipped:
        return None
    items = "".join(f"<details id='{esc(record_anchor(run_id, r.case_id))}'><summary>{esc(r.case_id)} "
                    f"({esc(run_id)})</summary><pre>{esc(json.dumps(r.to_dict(), indent=1, sort_keys=True, default=str))}"
                    f"</pre></details>" for run_id, r in flipped)
    note = ("<p class='note'>Each episode's record as the run stored it (episodes.jsonl); the gate sections link "
            "here. Replay one with <code>bridgelang replay reports/&lt;run-id&gt; CASE_ID --video FILE.mp4</code>.</p>")
    md = "\n".join(f"- {r.case_id} ({run_id}): {r.status}, {r.steps} steps" for run_id, r in flipped)
    return Section("records", "Records of the flipped episodes", note + f"<div class='records'>{items}</div>",
                   md_collapsible(f"{len(flipped)} records", md))


def flipped_records(gated: list[tuple[str, dict, dict]]) -> list[tuple[str, object]]:
    """(run id, record) of each flipped episode found in its run's records, in the gate's order."""
    out = []
    for run_id, gate, records in gated:
        for flip in map(parse_flip, gate.get("flipped", [])):
            if flip.case_id in records:
                out.append((run_id, records[flip.case_id]))
    return out
