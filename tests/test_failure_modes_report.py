"""Failure-mode labels from trajectory features, and the report on a recorded run."""

import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np

from bridgelang.analysis.failure_modes import DEFAULT_THRESHOLDS, failure_counts, failure_line, failure_mode
from bridgelang.analysis.report import write_report
from bridgelang.runner.trajectory import trajectory_features
from tests.factories import CONFIG, record, write_run

ROOT = Path(__file__).resolve().parents[1]


def _line(n, step):
    return [np.array([0.1, 0.0, 1.0]) + k * np.asarray(step) for k in range(n)]


def test_frozen_jitter_and_timeout_are_told_apart():
    still = trajectory_features(_line(300, [0, 0, 0.00001]), [np.zeros(7)] * 300)
    moving = trajectory_features(_line(300, [0.002, 0, 0]), [np.array([0.5, 0, 0, 0, 0, 0, -1])] * 300)
    wobble_pos = [np.array([0.1 + 0.004 * (k % 2), 0.0, 1.0]) for k in range(300)]
    wobble_act = [np.array([(-1) ** k * 0.5, 0, 0, 0, 0, 0, (-1) ** (k // 5)]) for k in range(300)]
    wobble = trajectory_features(wobble_pos, wobble_act)
    assert still.tail_path_m < 0.001 and moving.tail_net_m > 0.09 and wobble.tail_reversal_rate == 1.0
    assert wobble.tail_gripper_toggles == 9 and wobble.window == 50
    def fail(**kw):
        return record(**{"success": False, "status": "ok", **kw})
    assert failure_mode(fail(trajectory=still)) == "frozen"
    assert failure_mode(fail(trajectory=wobble)) == "jitter"
    assert failure_mode(fail(trajectory=moving)) == "timeout"
    assert failure_mode(fail(status="error", trajectory=None)) == "error"
    assert failure_mode(fail(status="refused", error="no known verb 'stack'")) == "refused"
    assert failure_mode(record(success=True, status="ok", trajectory=still)) is None
    assert failure_mode(fail(trajectory=None)) == "timeout"  # records from before trajectories
    counts = failure_counts([fail(trajectory=still)] * 2 + [fail(trajectory=wobble)])
    assert counts == {"frozen": 2, "jitter": 1}
    line = failure_line([fail(trajectory=still)])
    assert "frozen 1, jitter 0, timeout 0, refused 0, error 0" in line and f"< {DEFAULT_THRESHOLDS.frozen_path_m} m" in line


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids, self.images, self.cells = set(), [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.images.append(a.get("src", ""))

    def handle_data(self, data):
        self.cells.append(data)


def _six_mode_run(tmp_path):
    config = {"suites": ["libero_goal"], "modes": ["none", "cleaned", "raw", "full", "random", "common_action"],
              "init_states": list(range(5)), "seeds": [7], "policy": "scripted", "planner": "scene", "protocol": "openvla",
              "planner_options": {}, "policy_options": {}}
    def outcome(t, i, m):
        return t not in (3, 4) if m != "random" else t < 5  # random breaks tasks 5-9 and fixes task 3, 4
    return write_run(tmp_path, "six", outcome, config=config, inits=range(5))


def test_report_holds_every_table_the_plots_and_the_published_numbers(tmp_path):
    run = _six_mode_run(tmp_path)
    md_path, html_path = write_report([run], baselines_dir=ROOT / "baselines")
    md, page = md_path.read_text(), html_path.read_text()
    for heading in ("T1. Overall", "T2. Semantic controls", "T3. Composition", "A. Asymmetry", "F. Failure modes", "P. Per task"):
        assert heading in md
    assert "published: libero_goal" in md and "81.6%" in md and "76.4%" in md and "25.8%" in md  # paper's T1-T3 cells
    assert "80.0% [67.0, 88.8] n=50" in md  # ours: 40/50 for none on libero_goal
    assert "T4" not in md  # one planner only
    parser = _Collect()
    parser.feed(page)
    assert {"T1", "T2", "T3", "A", "F", "P", "versions", "plot-suite_rates", "plot-fix_break", "plot-failure_modes"} <= parser.ids
    assert len(parser.images) == 3 and all(src.startswith("data:image/png;base64,") for src in parser.images)
    assert "src='http" not in page and 'src="http' not in page  # self-contained
    assert (run / "suite_rates.png").stat().st_size > 1000
    text = "".join(parser.cells)
    assert "random" in text and "libero_goal" in text and "abc1234" in text  # the run's commit in versions/config


def test_report_t4_appears_when_several_planners_ran(tmp_path):
    a = _six_mode_run(tmp_path)
    b = write_run(tmp_path, "b", lambda t, i, m: True, inits=range(5))
    lines = [json.loads(x) for x in (b / "episodes.jsonl").read_text().splitlines()]
    (b / "episodes.jsonl").write_text("".join(json.dumps({**r, "planner": "hf"}) + "\n" for r in lines))
    md_path, _ = write_report([a, b], out_dir=tmp_path / "both", baselines_dir=ROOT / "baselines")
    md = md_path.read_text()
    assert "T4. Planner variants" in md and "| hf " in md and "| scene " in md


def test_report_of_a_recorded_run_labels_its_failures_and_links_its_videos(tmp_path):
    """fixtures/runs/goal-planted: real episodes of the scripted policy without its place skill."""
    import shutil

    run = tmp_path / "goal-planted"
    shutil.copytree(ROOT / "fixtures" / "runs" / "goal-planted", run)
    failed = [json.loads(x)["case_id"] for x in (run / "episodes.jsonl").read_text().splitlines()]
    (run / "videos.jsonl").write_text(json.dumps({"case_id": failed[0], "video": f"videos/{failed[0]}.mp4"}) + "\n")
    md_path, html_path = write_report([run], out_dir=tmp_path / "report", baselines_dir=ROOT / "baselines")
    md, page = md_path.read_text(), html_path.read_text()
    assert "| libero_goal | none   |          8 |        8 |        8 |" in md  # 8 failed, 8 frozen
    assert "| libero_goal | t01    | 0.0% [0.0, 49.0] n=4 |" in md  # 0/4 per task, with its interval
    assert f"[{failed[0]}](../goal-planted/videos/{failed[0]}.mp4) (failure)" in md
    assert f"href='../goal-planted/videos/{failed[0]}.mp4'" in page


def _replay_run(tmp_path, outcome, seed=8):
    """`none` played again under another seed, as `--modes none --seeds 8` writes it."""
    run = tmp_path / "replay"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"run_id": "replay", "commit": "abc1234", "config": CONFIG, "versions": {}}))
    lines = [record(run_id="replay", task_id=t, init_state=i, seed=seed, mode="none", success=outcome(t, i),
                    steps=100, planner="scene").to_json() for t in range(10) for i in range(5)]
    (run / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return run


def test_the_noise_floor_is_a_none_replay_under_another_seed_beside_every_mode(tmp_path):
    from bridgelang.analysis.pairs import null_floor, split_null
    from bridgelang.analysis.summary import asymmetry_lines
    from bridgelang.core.store import read_records

    six = _six_mode_run(tmp_path)  # none fails tasks 3 and 4 at seed 7
    replay = _replay_run(tmp_path, lambda t, i: t not in (3, 4) and (t, i) != (0, 0) or (t, i) == (3, 1))
    records = read_records(six / "episodes.jsonl") + read_records(replay / "episodes.jsonl")
    arms, extra = split_null(records)
    assert {r.seed for r in arms} == {7} and len(extra) == 50 and all(r.mode == "none" for r in extra)
    (row,) = null_floor(arms, extra)
    assert (row.paired.n, row.paired.breaks, row.paired.fixes, row.flips) == (50, 1, 1, 2)
    assert (row.reference_seeds, row.other_seeds) == ((7,), (8,)) and row.text() == "2/50 (4.0%)"

    md = write_report([six, replay], out_dir=tmp_path / "both", baselines_dir=ROOT / "baselines")[0].read_text()
    assert "N. Noise floor" in md and "seed 7 vs 8" in md
    assert "80.0% [67.0, 88.8] n=50" in md  # T1's none is the arm's 50 episodes: the replay is not pooled into it
    section = md[md.index("### A. Asymmetry"):md.index("### N. Noise floor")]
    asym = [line for line in section.splitlines() if "| libero_goal " in line]
    assert len(asym) == 5 and all(line.rstrip(" |").endswith("2/50 (4.0%)") for line in asym)  # beside every mode
    assert "+5.2" in md  # the paper's net change cleaned - none on libero_goal, beside our counts
    short = "\n".join(asymmetry_lines(records))
    assert "null flips" in short and "2/50 (4.0%)" in short

    alone = write_report([six], out_dir=tmp_path / "alone", baselines_dir=ROOT / "baselines")[0].read_text()
    assert "N. Noise floor" not in alone and "Null flips not measured" in alone and "--seeds 8" in alone


def test_a_none_only_run_under_two_seeds_reports_its_flips():
    from bridgelang.analysis.pairs import null_by_suite
    from bridgelang.analysis.summary import asymmetry_lines

    records = [record(task_id=t, seed=s, success=(t, s) != (1, 9)) for t in range(4) for s in (7, 9)]
    floor = null_by_suite(records)
    assert floor["libero_goal"].text() == "1/4 (25.0%)" and floor["libero_goal"].paired.breaks == 1
    assert asymmetry_lines(records) == ["null flips, none against none under another seed: libero_goal 1/4 (25.0%)"]
    assert null_by_suite([record(task_id=t) for t in range(4)]) == {}  # one seed: nothing to compare


def _progress_run(tmp_path):
    """A stand-in run of a two-conjunct task whose records carry partial credit."""
    run = tmp_path / "partial"
    run.mkdir()
    credit = [(True, 1.0, 1.0, [40, 90]), (False, 0.5, 0.5, [60, None]), (False, 0.0, 0.5, [70, None]),
              (False, 0.5, 1.0, [30, 80])]  # the last held both once, then undid one
    lines = [record(init_state=i, success=ok, steps=90 if ok else 300, progress=p, progress_max=pm,
                    goal_first_steps=first).to_json() for i, (ok, p, pm, first) in enumerate(credit)]
    (run / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return run


def test_partial_credit_labels_the_failures_and_sits_beside_the_rate(tmp_path):
    from bridgelang.analysis.failure_modes import failure_label, partial_credit_line
    from bridgelang.analysis.stats import Mean, wilson
    from bridgelang.analysis.summary import short_form
    from bridgelang.core.store import read_records

    records = read_records(_progress_run(tmp_path) / "episodes.jsonl")
    assert [failure_label(r) for r in records] == [None, "timeout, reached 1 of 2 goals", "timeout, reached 0 of 2 goals (1 at best)",
                                                   "timeout, reached 1 of 2 goals (2 at best)"]
    assert partial_credit_line(records).startswith("partial credit of 3 failed episodes with a watched goal: 2 reached 1 of 2")
    mean = Mean.of(r.progress for r in records)
    assert mean.value == 0.5 and mean.interval == wilson(2, 4)  # on a 0/1-like total it is the rate's interval
    table = short_form(records)[1]
    assert "progress [95%]" in table and "50.0% [15.0, 85.0] n=4" in table
    md_path, _ = write_report([tmp_path / "partial"], baselines_dir=ROOT / "baselines")
    md = md_path.read_text()
    assert "G. Partial credit" in md and "| 50.0% [15.0, 85.0] n=4 " in md and "| 75.0% [" in md  # most at once: 3/4


def test_runs_without_partial_credit_keep_their_tables_as_they_were(tmp_path):
    from bridgelang.analysis.failure_modes import partial_credit_line
    from bridgelang.analysis.summary import short_form
    from bridgelang.core.store import read_records

    run = _six_mode_run(tmp_path)
    records = read_records(run / "episodes.jsonl")
    assert partial_credit_line(records) is None and "progress" not in short_form(records)[1]
    md_path, _ = write_report([run], baselines_dir=ROOT / "baselines")
    assert "Partial credit" not in md_path.read_text()
