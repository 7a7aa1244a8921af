"""The report as a reader meets it, read from its HTML (no browser; tests/test_report_browser.py
renders it): sections only for the arms a run has, one gate section per gated run, every flipped
episode linked to its record and video, the provenance table, the contents, legends that hide no bar."""

import json
from html.parser import HTMLParser
from pathlib import Path

import pytest
from matplotlib.patches import Rectangle

from bridgelang.analysis import report_plots
from bridgelang.analysis.report import write_report
from bridgelang.analysis.report_gate import parse_flip, record_anchor
from bridgelang.core.store import git_commit, read_records
from tests.factories import CONFIG, FLIPPED_VIDEO, gated_runs, write_run

ROOT = Path(__file__).resolve().parents[1]


class _Page(HTMLParser):
    """Ids, links, headings, and which elements each text sits in."""

    def __init__(self):
        super().__init__()
        self.ids, self.links, self.h3, self.details, self.stack = set(), [], [], [], []
        self.texts = []  # (text, enclosing tags)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.ids.add(a.get("id")) if "id" in a else None
        if tag == "a":
            self.links.append(a.get("href", ""))
        if tag == "details":
            self.details.append({"open": "open" in a, "id": a.get("id"), "text": ""})
        self.stack.append((tag, a))

    def handle_endtag(self, tag):
        while self.stack and self.stack.pop()[0] != tag:
            pass

    def handle_data(self, data):
        tags = [t for t, _ in self.stack]
        self.texts.append((data, tags))
        if tags and tags[-1] == "h3":
            self.h3.append(data)
        if "details" in tags and self.details:
            self.details[-1]["text"] += data


def _page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text())
    return page


def test_t2_and_t3_appear_only_for_the_arms_a_run_has(tmp_path):
    md, html = write_report([write_run(tmp_path, "two", lambda t, i, m: t != 3)], baselines_dir=ROOT / "baselines")
    assert "T1. Overall" in md.read_text() and "T2." not in md.read_text() and "T3." not in md.read_text()
    assert {"T1", "A"} <= _page(html).ids and not {"T2", "T3"} & _page(html).ids
    composition = {**CONFIG, "modes": ["none", "cleaned", "raw"]}
    md, _ = write_report([write_run(tmp_path, "raw", lambda t, i, m: True, config=composition)], baselines_dir=ROOT / "baselines")
    assert "T3. Composition" in md.read_text() and "T2." not in md.read_text()


@pytest.fixture(scope="module")
def gated(tmp_path_factory):
    """(runs, report.md, report.html) of gated_runs reported together."""
    root = tmp_path_factory.mktemp("gated")
    runs = gated_runs(root)
    return (runs, *write_report(runs, out_dir=root / "report", baselines_dir=ROOT / "baselines"))


def test_each_gated_run_has_its_own_gate_section_and_every_flip_is_listed(gated):
    runs, md, html = gated
    page, text = _page(html), html.read_text()
    gates = [h for h in page.h3 if h.startswith("Gate")]
    assert gates == ["Gate: run flips (modes cleaned, none) against the recorded baseline of its configuration: FAILED",
                     "Gate: run replay-s8 (mode none) against the recorded baseline of its configuration: passed"]
    flipped = [parse_flip(t) for t in json.loads((runs[0] / "gate.json").read_text())["flipped"]]
    assert len(flipped) == 21 and all(f.case_id for f in flipped)
    assert " ..." not in text and " ..." not in md.read_text()  # nothing shortened
    flip_list = next(d for d in page.details if d["text"].startswith("21 paired episodes flipped"))
    assert not flip_list["open"]  # long: collapsed
    for f in flipped:  # each listed, its record on the page and linked
        anchor = record_anchor("flips", f.case_id)
        assert f.case_id in flip_list["text"] and anchor in page.ids and f"#{anchor}" in page.links
        assert f.case_id in md.read_text()
    assert f"../flips/videos/{FLIPPED_VIDEO}.mp4" in page.links
    assert text.count("none recorded") == 20  # the others have no video, and say so
    records = {d["id"]: d for d in page.details if d["id"] and d["id"].startswith("record-")}
    assert len(records) == 21 and all('"trajectory_hash"' in d["text"] for d in records.values())


def test_provenance_is_a_table_with_the_full_json_collapsed(gated):
    runs, _, html = gated
    page = _page(html)
    cells = [t for t, tags in page.texts if "td" in tags and "details" not in tags]
    config_hash = json.loads((runs[0] / "run.json").read_text())["config_hash"]
    assert "abc1234" in cells and config_hash in cells and "0-9" in cells  # commit, config hash, init states 0-9
    json_block = next(d for d in page.details if d["text"].startswith("Full config and command lines"))
    assert not json_block["open"] and '"run_id": "flips"' in json_block["text"]
    assert not any('"run_id"' in t for t, tags in page.texts if "details" not in tags)  # no raw JSON outside it


def test_the_contents_link_every_section_and_the_report_names_its_own_commit(gated):
    _, md, html = gated
    page, text = _page(html), html.read_text()
    nav = text[text.index("<nav id='contents'>"):text.index("</nav>")]
    sections = [s.split("'")[0] for s in text.split("<section id='")[1:]]
    assert sections[:2] == ["T1", "A"] and {"plots", "records", "versions", "gate-flips", "gate-replay-s8"} <= set(sections)
    assert [link.split("'")[0] for link in nav.split("<a href='#")[1:]] == sections
    assert all(link[1:] in page.ids for link in page.links if link.startswith("#"))  # every in-page link lands
    written = f"at commit {git_commit()}"
    assert written in text and written in md.read_text()


def _legend_cover(fig) -> list[tuple[str, int, int]]:
    """(title, bars under the legend, bars) for each axes of ``fig`` with a legend."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []
    for ax in (a for a in fig.axes if a.get_legend() is not None):
        box = ax.get_legend().get_window_extent(renderer)
        bars = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_height() > 0]
        out.append((ax.get_title(), sum(box.overlaps(p.get_window_extent(renderer)) for p in bars), len(bars)))
    return out


def test_no_legend_covers_a_bar(tmp_path, monkeypatch):
    """Both arms fail the same 10 of 100 episodes: their failure-mode bars reach the top of the axes
    (autoscaled), and the success bars 90% of it; a legend inside either would sit on a bar."""
    found, save = [], report_plots._save
    def measured(plt, fig, path):  # laid out as saved, before _save closes the figure
        fig.tight_layout()
        found.extend(_legend_cover(fig))
        return save(plt, fig, path)
    monkeypatch.setattr(report_plots, "_save", measured)
    report_plots.make_plots(read_records(write_run(tmp_path, "same", lambda t, i, m: t != 3) / "episodes.jsonl"), tmp_path)
    assert [title for title, _, _ in found] == ["Success by suite and mode", "Failure modes by fusion mode"]
    assert all(bars > 0 and covered == 0 for _, covered, bars in found), found


# Committed reports whose runs are no longer on disk: the recorded baselines keep each episode's
# outcome, status, steps and trajectory hash, not the trajectory features, plans, partial credit or
# instructions these reports show, so they cannot be regenerated; they keep the layout they were written in.
NOT_REGENERABLE = {
    "learned-state-recovery-scene-none-cleaned-i00-09.html", "learned-state-scene-six-modes-i00-09.html",
    "learned-state-tinyplanner-kept-before-recheck-goal-none-cleaned-i00-04.html",
    "learned-state-tinyplanner-kept-goal-none-cleaned-i00-04.html",
    "learned-state-tinyplanner-qcdrops-goal-none-cleaned-i00-04.html", "scripted-none-null-floor-i00-04-fast.html",
    "scripted-scene-goal-none-cleaned-i00-49-fast.html", "scripted-scene-goal-none-cleaned-i00-49.html",
    "scripted-scene-lan-none-cleaned-i00-09.html", "scripted-scene-six-modes-i00-04-fast.html",
    "scripted-scene-six-modes-i00-04.html",
}


def test_every_other_committed_report_has_contents_and_was_written_from_a_clean_tree():
    written = {}
    for path in sorted((ROOT / "baselines" / "reports").glob("*.html")):
        if path.name in NOT_REGENERABLE:
            continue
        text = path.read_text()
        assert "<nav id='contents'>" in text, f"{path.name}: written before the contents; regenerate it"
        written[path.name] = text.split("Written by <code>", 1)[1].split("</p>", 1)[0]
    assert len(written) >= 3 and not [n for n, line in written.items() if "+dirty" in line], written


def test_the_failure_plots_arm_names_do_not_run_into_each_other(tmp_path, monkeypatch):
    """Long arm names (here the control arms'; a sequenced arm's are longer) stay apart on the axis."""
    labels, save = [], report_plots._save
    def measured(plt, fig, path):
        fig.tight_layout()
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            if ax.get_title() == "Failure modes by fusion mode":
                labels.extend((t.get_text(), t.get_window_extent(renderer)) for t in ax.get_xticklabels())
        return save(plt, fig, path)
    monkeypatch.setattr(report_plots, "_save", measured)
    config = {**CONFIG, "modes": ["none", "common_action", "subgoals_only", "shuffled", "other_plan"]}
    run = write_run(tmp_path, "long", lambda t, i, m: t != 3, config=config)
    report_plots.make_plots(read_records(run / "episodes.jsonl"), tmp_path)
    assert sorted(text for text, _ in labels) == sorted(config["modes"])
    overlapping = [(a, b) for (a, box_a), (b, box_b) in zip(labels, labels[1:]) if box_a.overlaps(box_b)]
    assert overlapping == []
