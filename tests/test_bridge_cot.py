"""``bridgelang dataset build`` on a generated BridgeData V2 raw tree: frame sampling, the
teacher, structure and QC drops with their reasons, the card, the review sheet and its verdicts,
resuming after a kill; and a teacher served over loopback (the tiny local model)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bridgelang.cot.build import BuildConfig, check, frame_index, review_sample
from bridgelang.cot.readers import BridgeRawReader, read_instruction
from bridgelang.cot.review import summarise
from bridgelang.planners.result import result_from_text
from tests.factories import GOOD, TASKS, StandinTeacher, build_dataset, make_tree


def test_the_reader_takes_frames_and_instructions_and_never_unpickles(tmp_path):
    tree = make_tree(tmp_path / "bridge")
    episodes = list(BridgeRawReader(tree).episodes())
    assert len(episodes) == 14 and all(len(e.frames) == 5 and e.frames[0].name == "im_0.jpg" for e in episodes)
    assert {e.task for e in episodes} == set(TASKS) | {""}
    assert read_instruction(tree / episodes[0].id / "lang.txt") == episodes[0].task
    assert not (tree / "UNPICKLED").exists()
    with pytest.raises(ValueError, match="camera must be one of"):
        BridgeRawReader(tree, camera="images9")


def test_a_frame_is_sampled_per_episode_with_the_seed():
    picks = [frame_index(f"traj{i}", 30, 0) for i in range(50)]
    assert picks == [frame_index(f"traj{i}", 30, 0) for i in range(50)] and len(set(picks)) > 10
    assert picks != [frame_index(f"traj{i}", 30, 1) for i in range(50)]


def test_build_writes_records_reasons_a_card_and_a_review_sheet(tmp_path):
    tree, out = make_tree(tmp_path / "bridge"), tmp_path / "cot"
    summary = build_dataset(tree, out)
    assert (summary["episodes"], summary["kept"], summary["dropped"]) == (14, 4, 10)
    assert summary["reasons"] == {"structure:TAG_COUNT": 4, "qc:subgoal_names_unlisted_object:sponge_blue": 3,
                                  "degenerate:no_plan": 2, "empty_instruction": 1}
    kept = [json.loads(x) for x in (out / "records.jsonl").read_text().splitlines()]
    assert all(r["text"] == GOOD and r["teacher"].startswith("standin-teacher:") for r in kept)
    assert all(Path(r["image"]).name == f"im_{r['frame_index']}.jpg" for r in kept)
    card = (out / "README.md").read_text()
    assert "| structure:TAG_COUNT | 4 |" in card and "- kept: 4" in card
    sheet = (out / "review.html").read_text()
    assert sheet.count("data-id=") == 1 and "data:image/jpeg;base64," in sheet and "Export verdicts" in sheet
    assert not (tree / "UNPICKLED").exists()


def test_review_verdicts_are_read_back_and_summarised(tmp_path):
    tree, out = make_tree(tmp_path / "bridge", n=40), tmp_path / "cot"
    build_dataset(tree, out)
    sample = [r["id"] for r in review_sample(out, BuildConfig(seed=0, review_fraction=0.2))]
    assert len(sample) == 2 and sample == [r["id"] for r in review_sample(out, BuildConfig(seed=0, review_fraction=0.2))]
    verdicts = tmp_path / "verdicts.json"
    verdicts.write_text(json.dumps({"verdicts": [{"id": sample[0], "verdict": "accept", "note": ""}]}))
    assert summarise(sample, verdicts) == {"sample": 2, "reviewed": 1, "counts": {"accept": 1, "no verdict": 1},
                                           "accept_rate": 1.0}
    verdicts.write_text(json.dumps({"verdicts": [{"id": "nope", "verdict": "accept"}]}))
    with pytest.raises(ValueError, match="not in the review sample: nope"):
        summarise(sample, verdicts)


def test_checks_name_each_reason():
    ok = result_from_text(GOOD, planner_id="t", config_hash="h", latency_s=0)
    assert check("task", ok)[0] == [] and check("  ", ok)[0] == ["empty_instruction"]
    bad_relation = GOOD.replace("black_bowl:near:plate", "black_bowl:near:stove")
    assert check("t", result_from_text(bad_relation, planner_id="t", config_hash="h", latency_s=0))[0] == \
        ["qc:relation_names_unlisted_object:stove"]
    # a listed object's trailing words name it; a part of a listed thing is not an unlisted object
    parts = ("<objects> akita_black_bowl:black:1 wooden_cabinet:brown:1 </objects> <relations> </relations> <subgoals> "
             "1:open top_drawer 2:place black_bowl in middle_drawer_of_wooden_cabinet 3:close drawer_of_stove </subgoals>")
    assert check("t", result_from_text(parts, planner_id="t", config_hash="h", latency_s=0))[0] == \
        ["qc:subgoal_names_unlisted_object:drawer_of_stove"]


@pytest.mark.parametrize("name, named", [
    ("table_center", True),  # the table is the workspace, never listed
    ("left_plate", True), ("right_plate", True),  # one of the two plates, told apart by side
    ("cream_cheese_box", True), ("cookie_box", True),  # by its package (cookie: the listed cookies)
    ("moka_pots", True),  # the plural of the listed moka_pot (2 of them)
    ("yellow_and_white_mug", True),  # the listed white_yellow_mug, its words in another order
    ("white_mug", False),  # another colour word is another thing: listed are porcelain_mug, white_yellow_mug
    ("ketchup_bottle", False), ("left_bowl", False), ("sponge_blue", False),  # nothing of the sort listed
])
def test_qc_accepts_other_wordings_of_a_listed_name_and_nothing_else(name, named):
    text = ("<objects> cookies:plain:1 cream_cheese:plain:1 moka_pot:plain:2 plate:plain:2 porcelain_mug:plain:1 "
            "white_yellow_mug:white:1 </objects> <relations> </relations> <subgoals> 1:grasp plate 2:place "
            f"{name} on plate </subgoals>")
    reasons = check("t", result_from_text(text, planner_id="t", config_hash="h", latency_s=0))[0]
    assert reasons == ([] if named else [f"qc:subgoal_names_unlisted_object:{name}"])


_CHILD = """
import sys
sys.path.insert(0, {root!r})
from tests.factories import StandinTeacher, build_dataset
build_dataset({tree!r}, {out!r}, StandinTeacher(delay_s=0.15), batch=2)
"""


def test_a_build_killed_midway_resumes_to_the_uninterrupted_result(tmp_path):
    tree = make_tree(tmp_path / "bridge", n=16)
    whole = tmp_path / "whole"
    build_dataset(tree, whole)
    part = tmp_path / "part"
    root = str(Path(__file__).resolve().parents[1])
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(root=root, tree=str(tree), out=str(part))],
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 120
    while time.time() < deadline and _done(part) < 6:
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert 6 <= _done(part) < 16  # killed in the middle
    teacher = StandinTeacher()
    summary = build_dataset(tree, part, teacher)
    assert summary["resumed_past"] >= 6 and teacher.calls <= 16 - 6
    assert _rows(part) == _rows(whole)


def _done(out: Path) -> int:
    return sum(len((out / f).read_text().splitlines()) for f in ("records.jsonl", "dropped.jsonl") if (out / f).exists())


def _rows(out: Path) -> dict:
    rows = {}
    for name in ("records.jsonl", "dropped.jsonl"):
        for line in (out / name).read_text().splitlines():
            r = json.loads(line)
            rows[r["id"]] = (name, r["text"], r["frame_index"], tuple(r.get("reasons", ())))
    return rows


def test_a_teacher_served_over_loopback_its_nonsense_dropped_and_counted(tmp_path):
    """The tiny local Qwen2.5-VL (a stand-in model) behind serve-planner, the openai planner as teacher."""
    from bridgelang.planners.openai_chat import OpenAIPlanner
    from tests import tiny_qwen
    from tests.factories import start_server, stop_server

    model = tiny_qwen.build(tmp_path / "tiny")
    proc, url = start_server(model)
    try:
        tree, out = make_tree(tmp_path / "bridge", n=6), tmp_path / "cot"
        summary = build_dataset(tree, out, OpenAIPlanner(base_url=url, model="tiny", max_tokens=24, concurrency=2))
    finally:
        stop_server(proc)
    assert summary["episodes"] == 6 and summary["kept"] == 0
    assert sum(summary["reasons"].values()) == 6 and summary["reasons"].get("empty_instruction") == 1
    assert all(r.startswith(("degenerate:", "structure:", "empty_instruction")) for r in summary["reasons"])


def test_recheck_applies_the_current_checks_to_a_finished_build_without_the_teacher(tmp_path, capsys, monkeypatch):
    from bridgelang.cli import main
    from bridgelang.cot import build

    tree, out = make_tree(tmp_path / "bridge"), tmp_path / "cot"
    build_dataset(tree, out)  # 4 kept; sponge_blue dropped by QC 3 times, and other drops
    monkeypatch.setattr(build, "PACKAGING", build.PACKAGING + ("blue",))  # a QC that now accepts sponge_blue ...
    monkeypatch.setattr(build, "listed_forms", lambda plan: {o.name for o in plan.objects} | {"sponge"})  # ... as a sponge
    assert main(["dataset", "recheck", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "kept 7" in said and "'dropped -> kept': 3" in said and "'kept -> kept': 4" in said
    kept = [json.loads(x) for x in (out / "records.jsonl").read_text().splitlines()]
    dropped = [json.loads(x) for x in (out / "dropped.jsonl").read_text().splitlines()]
    assert len(kept) == 7 and all(r["checks"]["qc"] == "ok" and "reasons" not in r for r in kept)
    assert sorted(r["reasons"][0] for r in dropped) == sorted(  # the others' reasons are untouched
        ["structure:TAG_COUNT"] * 4 + ["degenerate:no_plan"] * 2 + ["empty_instruction"])
    card = (out / "README.md").read_text()
    assert "- kept: 7" in card and card.count("Source: `bridge_raw`") == 1 and "re-applied by `dataset recheck`" in card
    monkeypatch.undo()  # the QC as it is: the three go back, and rechecking twice changes nothing more
    main(["dataset", "recheck", "--out", str(out)])
    main(["dataset", "recheck", "--out", str(out)])
    assert "kept 4" in capsys.readouterr().out.splitlines()[-1]
    assert (out / "README.md").read_text().count("re-applied") == 1
