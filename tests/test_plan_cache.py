"""The plan cache around a stand-in planner (StubPlanner: canned text, counts its calls)."""

import multiprocessing as mp

import numpy as np
import pytest

from bridgelang.core.store import append_record
from bridgelang.planners import PlannerInfo
from bridgelang.planners.cache import PlanCache, PlanCacheError
from bridgelang.planners.frames import FrameCache, frame_key
from bridgelang.planners.result import config_hash, result_from_text
from bridgelang.runner.planning import PlanItem, plan_agreement
from tests.factories import record

TEXT = ("<objects> bowl:black:1 </objects> <relations> </relations> "
        "<subgoals> 1:grasp bowl 2:place bowl on plate </subgoals>")


class StubPlanner:
    """A stand-in planner: returns canned text, no model."""

    info = PlannerInfo("stub", "stand-in", needs_image=True)

    def __init__(self, text=TEXT, temperature=0.0):
        self.text, self.calls = text, 0
        self.config_hash = config_hash({"text": text, "temperature": temperature})

    def plan(self, image, task, scene=None):
        self.calls += 1
        return result_from_text(self.text, planner_id=self.info.name, config_hash=self.config_hash, latency_s=0.01)


IMAGE = np.zeros((8, 8, 3), np.uint8)


def test_miss_then_hit(tmp_path):
    cache = PlanCache(StubPlanner(), tmp_path / "plans.sqlite")
    first = cache.plan(IMAGE, "put the bowl on the plate")
    second = cache.plan(IMAGE, "put the bowl on the plate")
    assert (cache.calls, cache.hits) == (1, 1) and not first.cached and second.cached
    assert second.plan == first.plan and second.status == "ok"
    other = IMAGE.copy()
    other[0, 0, 0] = 1
    cache.plan(other, "put the bowl on the plate")  # another first frame: another key
    assert cache.calls == 2 and len(cache) == 2


def test_a_changed_config_misses(tmp_path):
    path = tmp_path / "plans.sqlite"
    PlanCache(StubPlanner(), path).plan(IMAGE, "t")
    again = PlanCache(StubPlanner(temperature=0.7), path)
    again.plan(IMAGE, "t")
    assert again.calls == 1 and again.hits == 0


def test_degenerate_plans_are_cached_with_their_status(tmp_path):
    cache = PlanCache(StubPlanner(text="<objects> " + "bean : black : 1 " * 40), tmp_path / "p.sqlite")
    assert cache.plan(IMAGE, "t").status == "degenerate"
    hit = cache.plan(IMAGE, "t")
    assert hit.cached and hit.status == "degenerate" and hit.degenerate == "repetition"


def test_a_corrupt_store_is_named_and_left_alone(tmp_path):
    path = tmp_path / "plans.sqlite"
    path.write_bytes(b"this is not a database" * 100)
    with pytest.raises(PlanCacheError, match=r"plans.sqlite is not a usable plan cache .* left untouched"):
        PlanCache(StubPlanner(), path)
    assert path.read_bytes().startswith(b"this is not a database")


def test_workers_opening_a_new_store_together_all_open_it(tmp_path):
    """xdist workers open the bench's store at once: switching a new file to WAL can fail at once
    with "database is locked" (a fresh clone's `make bench` lost 88 of 100 episodes to it)."""
    import threading

    failures = []

    def open_store(path):
        try:
            PlanCache(StubPlanner(), path).close()
        except PlanCacheError as exc:
            failures.append(str(exc))

    for trial in range(60):  # unretried, about 2 opens in 120 failed here
        path = tmp_path / f"plans-{trial}.sqlite"
        threads = [threading.Thread(target=open_store, args=(path,)) for _ in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(60)
    assert failures == []


def test_a_store_locked_past_the_wait_is_named(tmp_path, monkeypatch):
    import sqlite3

    from bridgelang.planners import cache as cache_module

    path = tmp_path / "plans.sqlite"
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("CREATE TABLE x (y)")
    holder.execute("BEGIN EXCLUSIVE")  # another process holding the file
    monkeypatch.setattr(cache_module, "OPEN_TIMEOUT_S", 0.3)
    try:
        with pytest.raises(PlanCacheError, match=r"plans.sqlite is not a usable plan cache \(database is locked\)"):
            PlanCache(StubPlanner(), path)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    PlanCache(StubPlanner(), path).close()  # released: it opens


def _write(path, start):
    cache = PlanCache(StubPlanner(), path)
    for i in range(start, start + 25):
        cache.plan(IMAGE, f"task {i}")


def test_two_processes_write_one_store(tmp_path):
    path = tmp_path / "plans.sqlite"
    PlanCache(StubPlanner(), path).close()
    procs = [mp.get_context("spawn").Process(target=_write, args=(path, s)) for s in (0, 10)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert all(p.exitcode == 0 for p in procs)
    cache = PlanCache(StubPlanner(), path)
    assert len(cache) == 35  # tasks 0..34, the overlap 10..24 stored once
    cache.plan(IMAGE, "task 20")
    assert cache.hits == 1 and cache.calls == 0


def test_kept_first_frames_come_back_by_their_case_and_only_by_it(tmp_path):
    """``bridgelang plan --frames``: a second image planner on the same cases renders nothing."""
    frame = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    key = frame_key("libero_goal", 3, 0, 7, "openvla", "fast", 256)
    assert FrameCache(tmp_path).get(key) is None
    FrameCache(tmp_path / "frames").put(key, frame)
    assert np.array_equal(FrameCache(tmp_path / "frames").get(key), frame)
    other_seed = frame_key("libero_goal", 3, 0, 8, "openvla", "fast", 256)
    assert FrameCache(tmp_path / "frames").get(other_seed) is None  # another seed: another scene


def test_plan_agreement_counts_strict_plans_cleaning_to_the_reference_runs_subgoals(tmp_path):
    run = tmp_path / "teacher-run"
    for task_id, cleaned in ((0, "grasp bowl; place bowl on plate"), (1, "open drawer")):
        append_record(run / "episodes.jsonl", record(task_id=task_id, mode="cleaned", plan_cleaned=cleaned))
        append_record(run / "episodes.jsonl", record(task_id=task_id, mode="none"))
    append_record(run / "episodes.jsonl", record(task_id=2, mode="cleaned", seed=8, plan_cleaned="open drawer"))
    tagged = "<objects> bowl:black:1 plate:white:1 </objects> <relations> </relations> <subgoals> {} </subgoals>"
    results = [result_from_text(text, planner_id="t", config_hash="h", latency_s=0) for text in (
        tagged.format("1:grasp bowl 2:place bowl on plate"),  # the reference's subgoals
        "1: open drawer",  # the same subgoals, but not strict-parseable: not counted
        tagged.format("1:open drawer"))]  # task 2: the reference has it only under another seed
    items = [PlanItem(None, "t", None, task_id, 0) for task_id in (0, 1, 2)]
    assert plan_agreement(results, items, "libero_goal", 7, run) == (1, 2)
    with pytest.raises(ValueError, match="no cleaned episodes of libero_10 with seed 7"):
        plan_agreement(results, items[:1], "libero_10", 7, run)
