"""Sequenced delivery without a simulator: the arms and their ids, the stall rule on synthetic
traces, the oracle's predicates on the recorded first frames (fixtures/scenes/, moved by hand),
the sequencer's instruction changes and replans with stand-in env, policy and planner, the
record, and the report's delivery table."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bridgelang.core.case import Arm, Case, arms, mode_order
from bridgelang.core.record import EpisodeRecord, SequencedLog
from bridgelang.envs.snapshot import SnapshotScene
from bridgelang.grounding.predicates import PredicateError, Watch, clause_predicates, holds
from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import error_result, result_from_text
from bridgelang.policies import PolicyInfo
from bridgelang.runner.config import BenchConfig, RunConfig
from bridgelang.runner.instruct import Instruction, Instructor
from bridgelang.runner.sequencing import sequencing_options
from bridgelang.runner.stall import StallRule, StallWatch
from tests.factories import play, record
from tests.fakes import FakeEnv, FakePolicy

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "fixtures" / "scenes"
BENCH = dict(suites="libero_10", modes="none,cleaned", episodes=2, init_states="", seeds="7", policy="scripted",
             planner="scene", protocol="openvla")


# -- arms, case ids, configuration -------------------------------------------------------------
def test_a_sequenced_arm_is_an_arm_of_its_own_and_none_is_played_once():
    assert arms(("none", "cleaned"), ("append", "sequenced"), ("oracle", "stall")) == (
        "none", "cleaned", "cleaned-sequenced_oracle", "cleaned-sequenced_stall")
    assert arms(("none", "cleaned"), ("sequenced_task",)) == ("none", "cleaned-sequenced_task_oracle")
    case = Case("libero_10", 3, 7, 7, "cleaned-sequenced_task_stall")
    assert case.id == "libero_10-t03-i07-s7-cleaned-sequenced_task_stall" and Case.parse(case.id) == case
    assert case.arm == Arm("cleaned", "sequenced_task", "stall") and case.pair_key == ("libero_10", 3, 7, 7)
    assert Case.parse("libero_goal-t03-i07-s7-common_action").arm == Arm("common_action")  # ids from before
    assert mode_order({"none", "raw", "cleaned-sequenced_stall", "cleaned", "cleaned-sequenced_oracle"}) == [
        "none", "cleaned", "cleaned-sequenced_oracle", "cleaned-sequenced_stall", "raw"]


@pytest.mark.parametrize("name, message", [
    ("cleaned-sequenced", "expected MODE or MODE-DELIVERY_DETECTOR"),
    ("cleaned-sequenced_llm", "DETECTOR one of oracle, stall"),
    ("raw-sequenced_oracle", "applies to mode cleaned, not 'raw'"),
    ("nothing", "unknown fusion mode 'nothing'"),
])
def test_a_bad_arm_is_refused_naming_it(name, message):
    with pytest.raises(ValueError, match=message):
        Arm.parse(name)


def test_the_bench_crosses_modes_with_deliveries_and_refuses_what_cannot_be_sequenced():
    b = BenchConfig.from_options(**BENCH, delivery="append,sequenced", detector="oracle,stall")
    assert b.modes == ("none", "cleaned", "cleaned-sequenced_oracle", "cleaned-sequenced_stall")
    assert b.selection().modes == b.modes  # run.json's modes, which baselines are keyed by
    with pytest.raises(ValueError, match="applies to mode cleaned, not 'raw'"):
        BenchConfig.from_options(**{**BENCH, "modes": "none,raw"}, delivery="sequenced")
    with pytest.raises(ValueError, match="unknown delivery 'steps'"):
        BenchConfig.from_options(**BENCH, delivery="append,steps")
    with pytest.raises(ValueError, match="need a plan"):
        BenchConfig.from_options(**{**BENCH, "planner": "none"}, delivery="sequenced")


def test_the_config_hash_of_todays_default_is_unchanged_and_sequencing_options_count_only_off_default():
    default = RunConfig()
    assert default.hash == "bdb541f7d602"  # the committed baselines' (baselines/recorded/scripted__scene__*)
    assert RunConfig(sequencing={"stall_window": "20", "replan_after": "150"}).hash == default.hash
    changed = RunConfig(sequencing={"replan_after": "60"})
    assert changed.hash != default.hash
    assert changed.differences(default.as_record()) == ["sequencing option replan_after: 150 -> 60"]
    old_record = {k: v for k, v in default.as_record().items() if k != "sequencing"}  # a run.json from before
    assert RunConfig.from_record(old_record).hash == default.hash and default.differences(old_record) == []


def test_bad_sequencing_options_are_refused_naming_the_value():
    with pytest.raises(ValueError, match="on_stall must be one of advance, replan, got 'wait'"):
        sequencing_options({"on_stall": "wait"})
    with pytest.raises(ValueError, match="stall window must be at least 2 steps, got 1"):
        sequencing_options({"stall_window": "1"})
    with pytest.raises(ValueError, match="max_plans must be >= 1"):
        sequencing_options({"max_plans": "0"})
    with pytest.raises(ValueError, match="unknown sequencing option 'window'"):
        sequencing_options({"window": "3"})


# -- the stall rule ------------------------------------------------------------------------------
QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def _trace(n, step=(0.0, 0.0, 0.0), start=(0.1, 0.2, 1.0)):
    return [np.asarray(start) + i * np.asarray(step) for i in range(n)]


def test_a_hand_that_holds_still_for_the_window_is_stalled_and_not_a_step_sooner():
    rule = StallRule(window=20, distance=0.01)
    assert rule.stalled(_trace(20)) and not rule.stalled(_trace(19))
    assert rule.stalled(_trace(20), [QUAT] * 20, [np.array([0.04, -0.04])] * 20)


def test_moving_turning_or_closing_the_fingers_is_progress():
    rule = StallRule(window=20, distance=0.01, angle=0.05, gripper=0.002)
    assert not rule.stalled(_trace(20, step=(0.001, 0.0, 0.0)))  # 19 mm over the window
    assert rule.stalled(_trace(20, step=(0.0004, 0.0, 0.0)))  # 7.6 mm: no progress
    turn = [np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)]) for a in np.linspace(0.0, 0.3, 20)]  # a knob
    assert not rule.stalled(_trace(20), turn)
    closing = [np.array([0.04 - 0.002 * i, -0.04 + 0.002 * i]) for i in range(20)]
    assert not rule.stalled(_trace(20), [QUAT] * 20, closing)


def test_jitter_in_place_is_no_progress_and_the_rule_is_deterministic():
    rng = np.random.default_rng(0)
    jitter = [np.array([0.1, 0.2, 1.0]) + rng.uniform(-0.004, 0.004, 3) for _ in range(30)]
    rule = StallRule(window=20, distance=0.01)
    assert rule.stalled(jitter) and rule.stalled(jitter) == rule.stalled(list(jitter))
    watch = StallWatch(rule)
    for p in jitter[:25]:
        watch.add(p, QUAT)
    assert watch.stalled()
    watch.clear()
    assert not watch.stalled()  # a new subgoal: a full window again


# -- the oracle's predicates on the recorded first frames ---------------------------------------
def _scene(key: str) -> dict:
    return json.loads((SCENES / f"{key}.json").read_text())


def _moved(data: dict, name: str, to_xy=None, lift: float = 0.0, bottom_z: float | None = None) -> dict:
    """The snapshot with body ``name`` translated (its pose and its box): over ``to_xy``, raised by
    ``lift``, or with its bottom at ``bottom_z``. A stand-in for a later frame."""
    out = copy.deepcopy(data)
    body = out["bodies"][name]
    lo, hi = np.array(body["box"][0]), np.array(body["box"][1])
    delta = np.zeros(3)
    if to_xy is not None:
        delta[:2] = np.asarray(to_xy) - np.array(body["pos"][:2])
    delta[2] = lift if bottom_z is None else bottom_z - lo[2]
    body["pos"] = (np.array(body["pos"]) + delta).tolist()
    body["box"] = [(lo + delta).tolist(), (hi + delta).tolist()]
    return out


def _holds(data: dict, clause: str, watch=None, clauses=None) -> bool:
    scene = SnapshotScene(data)
    preds = clause_predicates(scene, clauses or [clause])
    mine = preds[(clauses or [clause]).index(clause)]
    assert not isinstance(mine, PredicateError), mine
    return holds(scene, mine, watch)


def test_a_placement_holds_once_the_object_rests_in_the_basket_and_not_while_held():
    data = _scene("libero_10-t00")
    clause = "place alphabet_soup in basket"
    assert not _holds(data, clause)
    site = data["sites"]["basket_1_contain_region"]["pos"]
    inside = _moved(data, "alphabet_soup_1", to_xy=site[:2], bottom_z=site[2] - 0.03)
    assert _holds(inside, clause)
    held = copy.deepcopy(inside)
    held["gripper_contacts"] = ["alphabet_soup_1"]
    assert not _holds(held, clause)  # still in the hand: not placed yet


def test_a_bowl_on_the_plate_holds_within_libero_s_3_cm_and_not_beside_it():
    data = _scene("libero_goal-t08")
    plate = data["bodies"]["plate_1"]
    top = plate["box"][1][2]
    on = _moved(data, "akita_black_bowl_1", to_xy=np.array(plate["pos"][:2]) + [0.02, 0.0], bottom_z=top - 0.01)
    off = _moved(data, "akita_black_bowl_1", to_xy=np.array(plate["pos"][:2]) + [0.05, 0.0], bottom_z=top - 0.01)
    assert not _holds(data, "place bowl on plate") and _holds(on, "place bowl on plate")
    assert not _holds(off, "place bowl on plate")


def test_a_grasp_holds_when_closed_on_the_object_and_lifted_off_its_lowest_point():
    data = _scene("libero_10-t05")
    watch = Watch()
    assert not _holds(data, "grasp book", watch)  # resting on the table: the watch sees its bottom
    lifted = _moved(data, "black_book_1", lift=0.05)
    lifted["gripper_contacts"] = ["black_book_1"]
    lifted["robot"]["gripper_qpos"] = [0.012, -0.012]
    assert _holds(lifted, "grasp book", watch)
    assert not _holds(lifted, "grasp book", Watch())  # no lower point seen: not lifted yet
    empty = copy.deepcopy(lifted)
    empty["robot"]["gripper_qpos"] = [0.0007, -0.0007]  # closed on nothing
    assert not _holds(empty, "grasp book", watch)


def test_drawers_doors_and_the_stove_read_libero_s_thresholds():
    goal = _scene("libero_goal-t03")
    assert not _holds(goal, "open top_drawer")
    opened = copy.deepcopy(goal)
    opened["joints"]["wooden_cabinet_1_top_level"]["qpos"] = -0.15
    assert _holds(opened, "open top_drawer") and not _holds(opened, "close top_drawer")
    assert not _holds(goal, "turn on stove")
    on = copy.deepcopy(goal)
    on["joints"]["flat_stove_1_button"]["qpos"] = 0.6
    assert _holds(on, "turn on stove")
    # libero_10-t03 starts with the bottom drawer open (q -0.146): closing it is not yet done
    assert not _holds(_scene("libero_10-t03"), "close bottom_drawer_of_cabinet")
    assert not _holds(_scene("libero_10-t09"), "close microwave")  # its door starts open (q -1.58)


def test_it_refers_to_the_clause_before_and_a_clause_that_does_not_ground_says_why():
    scene = SnapshotScene(_scene("libero_10-t05"))
    preds = clause_predicates(scene, ["grasp book", "place it in back_compartment_of_caddy", "place sponge on plate"])
    assert preds[1][0].objects == ("black_book_1",) and preds[1][0].verb == "place"
    assert isinstance(preds[2], PredicateError) and "sponge" in str(preds[2])


def test_every_scene_plan_of_libero_10_and_goal_is_readable_and_not_yet_done_at_the_first_frame():
    from bridgelang.planners.scene import ScenePlanner
    from bridgelang.text.clean import clean_plan

    planner = ScenePlanner()
    already = []
    for key in [f"libero_10-t{i:02d}" for i in range(10)] + [f"libero_goal-t{i:02d}" for i in range(10)]:
        data = _scene(key)
        scene = SnapshotScene(data)
        clauses = clean_plan(planner.plan(None, data["language"], scene).plan).split("; ")
        preds = clause_predicates(scene, clauses)
        assert not [p for p in preds if isinstance(p, PredicateError)], key
        already += [(key, c) for c, p in zip(clauses, preds) if holds(scene, p)]
    assert already == []


# -- the sequencer, with stand-ins --------------------------------------------------------------
PLAN = "<objects> bowl:black:1 plate:plain:1 </objects> <relations> </relations> <subgoals> 1:grasp bowl 2:place bowl on plate </subgoals>"
REPLAN = "<objects> bowl:black:1 plate:plain:1 </objects> <relations> </relations> <subgoals> 1:place bowl on plate </subgoals>"


class StandinPlanner:
    """A stand-in planner (not a model): the first plan, then ``REPLAN`` (or an error) for
    every later call; it reads no image and no scene."""

    info = PlannerInfo("standin-planner", "stand-in", needs_image=False)
    config_hash = "standin"

    def __init__(self, later_fails: bool = False):
        self.calls, self.later_fails = [], later_fails

    def plan(self, image, task, scene=None):
        self.calls.append(task)
        if len(self.calls) > 1 and self.later_fails:
            return error_result("stand-in planner: server gone", planner_id="standin-planner", config_hash="standin",
                                latency_s=0.5)
        text = PLAN if len(self.calls) == 1 else REPLAN
        return result_from_text(text, planner_id="standin-planner", config_hash="standin", latency_s=0.25 * len(self.calls))


class HandEnv(FakeEnv):
    """A stand-in env with a stand-in hand: each step moves the hand by 1 cm times the action's
    first three numbers (no physics); observations carry its pose and still fingers."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.hand = np.array([0.0, 0.0, 1.0])

    def reset(self, init_state, scene_seed):
        super().reset(init_state, scene_seed)
        self.hand = np.array([0.0, 0.0, 1.0])

    def step(self, action):
        super().step(action)
        self.hand = self.hand + 0.01 * np.asarray(action[:3], dtype=float)

    def observation(self, instruction, *, privileged):
        return SimpleNamespace(instruction=instruction, eef_pos=self.hand.copy(), eef_quat=QUAT.copy(),
                               gripper_qpos=np.array([0.04, -0.04]), images={}, scene=None)


class StillPolicy(FakePolicy):
    """A stand-in policy that does not move, and takes a new instruction without a reset; it
    notes the step (the env's, settle included) of each instruction it gets."""

    info = PolicyInfo("still", "stand-in", needs_cameras=False, privileged=False, deterministic=True)

    def __init__(self, env, move=0.0):
        super().__init__()
        self.env, self.move, self.told = env, move, []

    def set_instruction(self, instruction):
        self.told.append((self.env.t - 10, instruction))

    def act(self, obs):
        return np.array([self.move, 0, 0, 0, 0, 0, -1.0])


def _sequenced(arm: str, policy_of=StillPolicy, planner=None, max_steps=40, **options):
    env = HandEnv()
    policy = policy_of(env)
    planner = planner or StandinPlanner()
    rec = play(env, policy, max_steps=max_steps, mode=arm, task="put the bowl on the plate", planner="standin-planner",
               instruct=Instructor(planner, arm), planner_backend=planner, sequencing=sequencing_options(options))
    return rec, policy, planner


def test_the_stall_detector_advances_and_each_instruction_change_is_recorded_with_its_step():
    rec, policy, planner = _sequenced("cleaned-sequenced_stall", stall_window=5, replan_after=0)
    log = rec.sequenced
    assert rec.instruction == "grasp bowl." and rec.status == "ok"
    assert [(i["step"], i["text"], i["reason"], i["via"]) for i in log.instructions] == [
        (0, "grasp bowl.", "start", "reset"), (5, "place bowl on plate.", "stall", "set_instruction")]
    assert [(d["step"], d["subgoal"], d["by"]) for d in log.done] == [(5, 0, "stall"), (10, 1, "stall")]
    assert policy.told == [(5, "place bowl on plate.")] and len(planner.calls) == 1
    assert log.detector == "stall" and log.detector_kind == "non-privileged" and log.delivery == "sequenced"


def test_a_stall_triggers_a_second_plan_recorded_with_its_step_text_and_latency():
    rec, policy, planner = _sequenced("cleaned-sequenced_task_stall", stall_window=5, on_stall="replan", max_plans=2,
                                      replan_after=0)
    log = rec.sequenced
    assert len(planner.calls) == 2 and log.planner_calls == 2 and log.replans == 1 and rec.planner_calls == 2
    first, second = log.plans
    assert first["step"] == 0 and first["trigger"] == "first frame" and first["subgoals"] == ["grasp bowl",
                                                                                              "place bowl on plate"]
    assert second["step"] == 5 and second["trigger"].startswith("stall") and second["raw"] == REPLAN
    assert second["cleaned"] == "place bowl on plate" and second["latency_s"] == 0.5 and second["wall_s"] >= 0
    assert (log.instructions[1]["step"], log.instructions[1]["reason"], log.instructions[1]["plan"]) == (5, "replan", 1)
    assert log.instructions[1]["text"] == "put the bowl on the plate? place bowl on plate."
    assert [(d["step"], d["plan"], d["by"]) for d in log.done] == [(10, 1, "stall")]  # the budget spent: it advances


def test_no_subgoal_done_for_n_steps_replans_and_a_failed_replan_keeps_the_instruction():
    moving = lambda env: StillPolicy(env, move=1.0)  # noqa: E731 - 1 cm a step: never stalls
    rec, policy, planner = _sequenced("cleaned-sequenced_stall", policy_of=moving, planner=StandinPlanner(True),
                                      replan_after=8, max_plans=3)
    plans = rec.sequenced.plans
    assert [(p["step"], p["status"]) for p in plans] == [(0, "ok"), (8, "error"), (16, "error")]
    assert plans[1]["trigger"] == "no subgoal done for 8 steps" and "server gone" in plans[1]["error"]
    assert len(rec.sequenced.instructions) == 1 and policy.told == []  # nothing usable came back


def test_a_policy_without_set_instruction_is_reset_with_the_case_seed_and_the_record_says_so():
    class ResetOnly(FakePolicy):
        def __init__(self, env):
            super().__init__()

    rec, policy, _ = _sequenced("cleaned-sequenced_stall", policy_of=ResetOnly, stall_window=5, replan_after=0)
    assert rec.sequenced.instructions[1]["via"] == "reset"
    assert policy.instructions[1] == ("place bowl on plate.", rec.scene_seed)


def test_an_appended_arm_is_untouched_by_sequencing():
    rec, policy, _ = _sequenced("cleaned", stall_window=5)
    assert rec.sequenced is None and policy.told == [] and rec.planner_calls == 1
    assert rec.instruction == "put the bowl on the plate? grasp bowl; place bowl on plate."


class SceneEnv(HandEnv):
    """The stand-in hand over a recorded scene that ``later(t)`` swaps for another at step t: the
    oracle's view of a frame in which something was done."""

    def __init__(self, frames):
        super().__init__()
        self.frames = frames  # [(from step, snapshot dict)], in order

    @property
    def scene(self):
        data = [d for start, d in self.frames if self.t - 10 >= start][-1]
        return SnapshotScene(data)


def _oracle_episode(frames, hold_steps):
    env = SceneEnv(frames)
    policy = StillPolicy(env)

    class OnTheScene(StandinPlanner):
        def plan(self, image, task, scene=None):
            self.calls.append(task)
            text = PLAN.replace("2:place bowl on plate", "2:place bowl on plate 3:turn on stove")
            return result_from_text(text, planner_id="standin-planner", config_hash="standin", latency_s=0.1)

    planner = OnTheScene()
    rec = play(env, policy, max_steps=16, mode="cleaned-sequenced_oracle", task="put the bowl on the plate",
               instruct=Instructor(planner, "cleaned-sequenced_oracle"), planner_backend=planner,
               sequencing=sequencing_options({"replan_after": "0", "hold_steps": str(hold_steps)}))
    return rec.sequenced


def _placed_frames():
    data = _scene("libero_goal-t08")
    plate = data["bodies"]["plate_1"]
    placed = _moved(data, "akita_black_bowl_1", to_xy=plate["pos"][:2], bottom_z=plate["box"][1][2] - 0.01)
    return data, placed


def test_the_oracle_advances_the_step_the_placement_holds_and_skips_the_grasp_it_was_for():
    data, placed = _placed_frames()
    log = _oracle_episode([(0, data), (7, placed)], hold_steps=1)
    assert [(d["step"], d["text"], d["by"]) for d in log.done] == [(7, "grasp bowl", "oracle"),
                                                                   (7, "place bowl on plate", "oracle")]
    assert [(i["step"], i["text"]) for i in log.instructions] == [(0, "grasp bowl."), (7, "turn on stove.")]
    assert log.detector_kind == "oracle"


def test_the_oracle_counts_a_subgoal_done_once_it_held_for_hold_steps_in_a_row():
    data, placed = _placed_frames()
    log = _oracle_episode([(0, data), (3, placed), (5, data), (7, placed)], hold_steps=4)  # placed at 3-4: a flicker
    assert [(d["step"], d["text"]) for d in log.done] == [(10, "grasp bowl"), (10, "place bowl on plate")]
    assert [i["step"] for i in log.instructions] == [0, 10]


# -- the record and the report ------------------------------------------------------------------
def test_a_sequenced_record_round_trips_and_records_from_before_still_load():
    log = SequencedLog("sequenced", "oracle", "oracle", plans=[{"step": 0, "latency_s": 0.1}],
                       instructions=[{"step": 0, "text": "grasp bowl."}])
    rec = record(mode="cleaned-sequenced_oracle", sequenced=log, plan_latency_s=0.1)
    back = EpisodeRecord.from_dict(json.loads(rec.to_json()))
    assert back == rec and back.sequenced.planner_calls == 1 and back.case_id.endswith("-cleaned-sequenced_oracle")
    old = {k: v for k, v in json.loads(record().to_json()).items() if k not in ("sequenced", "plan_latency_s")}
    assert EpisodeRecord.from_dict(old).sequenced is None
    with pytest.raises(ValueError, match="unknown fields"):
        SequencedLog.from_dict({"delivery": "sequenced", "detector": "oracle", "detector_kind": "oracle", "steps": 3})


def _records(outcome):
    """Stand-in records of libero_10 and libero_goal, 10 cases each, three arms; ``outcome(arm, i)``."""
    out = []
    for suite in ("libero_10", "libero_goal"):
        for i in range(10):
            for arm in ("none", "cleaned", "cleaned-sequenced_oracle"):
                calls = [{"step": 0, "latency_s": 0.2}] + ([{"step": 90, "latency_s": 0.4}] if i < 2 else [])
                log = SequencedLog("sequenced", "oracle", "oracle", plans=calls,
                                   instructions=[{"step": 0}, {"step": 40}]) if "-" in arm else None
                out.append(record(suite=suite, init_state=i, mode=arm, success=outcome(arm, i), sequenced=log,
                                  plan_status=None if arm == "none" else "ok",
                                  plan_latency_s=None if arm == "none" else 0.2))
    return out


def test_the_delivery_table_pairs_each_arm_on_identical_cases_with_its_cost():
    from bridgelang.analysis.delivery import delivery_rows

    # none fails cases 0-3, cleaned fixes 0-1, sequenced fixes 0-3 and breaks 9
    rows = delivery_rows(_records(lambda arm, i: i >= {"none": 4, "cleaned": 2, "cleaned-sequenced_oracle": 0}[arm]
                                  and not (arm != "none" and arm != "cleaned" and i == 9)))
    by = {(r.suite, r.arm, r.against): r for r in rows}
    seq = by[("libero_10", "cleaned-sequenced_oracle", "cleaned")]
    assert (seq.paired.n, seq.paired.fixes, seq.paired.breaks) == (10, 2, 1)
    assert by[("libero_10", "cleaned-sequenced_oracle", "none")].paired.fixes == 4
    assert seq.calls_per_episode == 1.2 and seq.replanned == 2 and seq.changes_per_episode == 1.0
    assert seq.latency == pytest.approx((2.8 / 12, 0.2))
    assert by[("libero_10", "cleaned", "none")].calls_per_episode == 1.0
    assert by[("all suites", "cleaned-sequenced_oracle", "cleaned")].paired.n == 20


def test_the_report_shows_the_delivery_table_only_with_a_sequenced_arm():
    from bridgelang.analysis import baselines as bl
    from bridgelang.analysis.report import build_tables

    published = bl.published_tables(ROOT / "baselines")
    keys = [t.key for t in build_tables(_records(lambda arm, i: i % 2 == 0), published)]
    assert "S" in keys
    appended = [r for r in _records(lambda arm, i: True) if "-" not in r.mode]
    assert "S" not in [t.key for t in build_tables(appended, published)]


def test_the_instructor_tells_a_sequenced_arm_the_first_subgoal():
    planner = StandinPlanner()
    env = SimpleNamespace()  # no scene: executability says it was not computed
    case = Case("libero_goal", 8, 0, 7, "cleaned-sequenced_task_oracle")
    out = Instructor(planner, case.mode)(env, case, "put the bowl on the plate")
    assert out.instruction == "put the bowl on the plate? grasp bowl." and out.plan_latency_s == 0.25
    assert isinstance(out, Instruction) and out.plan_cleaned == "grasp bowl; place bowl on plate"


def test_the_scripted_policy_keeps_what_it_holds_across_a_new_instruction():
    from bridgelang.policies.scripted import motion as m
    from bridgelang.policies.scripted import skills as sk
    from bridgelang.policies.scripted.policy import _carry_over

    data = _moved(_scene("libero_goal-t08"), "akita_black_bowl_1", lift=0.05)
    data["gripper_contacts"] = ["akita_black_bowl_1"]
    hand = sk.Hand()
    _carry_over(SnapshotScene(data), hand, m.CLOSE)  # a pick cut short: the fingers closed on the bowl
    assert hand.held == "akita_black_bowl_1"
    _carry_over(SnapshotScene(data), hand, m.OPEN)  # told to open: nothing is held any more
    assert hand.held is None


def test_a_replay_gives_back_each_recorded_plan_in_the_order_the_calls_were_made():
    from bridgelang.runner.replay import RecordedPlanner

    log = SequencedLog("sequenced", "stall", "non-privileged", plans=[
        {"step": 0, "status": "ok", "raw": PLAN, "error": None, "cached": False},
        {"step": 20, "status": "ok", "raw": REPLAN, "error": None, "cached": True}])
    planner = RecordedPlanner(record(mode="cleaned-sequenced_stall", sequenced=log, plan_status="ok", plan_raw=PLAN),
                              StandinPlanner.info)
    first, second = planner.plan(None, "t"), planner.plan(None, "t")
    assert (first.raw, second.raw, second.cached) == (PLAN, REPLAN, True)


def _collect(tmp_path, *args):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "pytest", "bench", "--collect-only", "-q", "-p", "no:cacheprovider",
           "--reports-dir", str(tmp_path), "--plan-cache", "off", "--suites", "libero_10", "--init-states", "0", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_the_bench_collects_each_arm_once_per_case_and_refuses_a_bad_delivery_before_any_episode(tmp_path):
    out = _collect(tmp_path, "-k", "libero_10-t03", "--modes", "none,cleaned", "--delivery", "append,sequenced",
                   "--detector", "oracle,stall")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    ids = [line.split("[")[1].rstrip("]") for line in out.stdout.splitlines() if "test_episode[" in line]
    assert ids == [f"libero_10-t03-i00-s7-{arm}" for arm in
                   ("none", "cleaned", "cleaned-sequenced_oracle", "cleaned-sequenced_stall")]
    bad = _collect(tmp_path, "--modes", "none,raw", "--delivery", "sequenced")
    assert bad.returncode == 4 and "delivery sequenced gives the policy the cleaned plan's subgoals" in bad.stderr
    bad = _collect(tmp_path, "--delivery", "append,steps")
    assert bad.returncode == 4 and "unknown delivery 'steps'; available: append, sequenced, sequenced_task" in bad.stderr
    bad = _collect(tmp_path, "--delivery", "sequenced", "--sequencing-option", "on_stall=wait")
    assert bad.returncode == 4 and "on_stall must be one of advance, replan, got 'wait'" in bad.stderr


def test_the_run_summary_counts_the_sequenced_arms_replans():
    from bridgelang.analysis.summary import planner_line

    line = planner_line(_records(lambda arm, i: True))
    assert line.endswith("; sequenced arms: 4 replans in 4 of 20 episodes")  # cases 0-1 of both suites replanned


def test_the_scripted_policy_takes_a_new_instruction_at_the_end_of_the_skill_in_progress():
    from bridgelang.policies.scripted.policy import ScriptedPolicy

    obs = SimpleNamespace(scene=SnapshotScene(_scene("libero_goal-t08")))  # a still frame: no skill ever ends
    busy = ScriptedPolicy()
    busy.reset("pick up the black bowl", 0)
    busy.act(obs)
    busy.set_instruction("turn on the stove")
    for _ in range(5):
        busy.act(obs)
    assert busy.instruction == "pick up the black bowl" and busy.skills[0].verb == "pick"  # still picking
    idle = ScriptedPolicy(disabled_skills="pick")  # its program is done at once: it holds still
    idle.reset("pick up the black bowl", 0)
    assert idle.act(obs)[6] == -1.0 and idle.skills[0].verb == "pick"  # holding still, fingers open
    idle.set_instruction("turn on the stove")
    idle.act(obs)
    assert idle.instruction == "turn on the stove" and [s.verb for s in idle.skills] == ["turn_on"]


def test_a_vla_client_sends_the_new_instruction_in_its_next_request_without_a_reset():
    from bridgelang.policies.standin import StandinImagePolicy
    from tests.fakes import FakeCameraEnv

    obs = FakeCameraEnv().observation("", privileged=False)
    told = StandinImagePolicy()
    told.reset("pick up the black bowl", 0, suite="libero_goal")
    before = told.act(obs)
    told.set_instruction("turn on the stove")
    fresh = StandinImagePolicy()
    fresh.reset("turn on the stove", 0, suite="libero_goal")
    assert np.array_equal(told.act(obs), fresh.act(obs)) and not np.array_equal(before, fresh.act(obs))
