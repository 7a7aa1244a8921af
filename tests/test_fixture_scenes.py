"""The scene planner, grounding, place targets and the scripted policy's planning on the recorded
first frames of all 40 tasks (fixtures/scenes/, ``SnapshotScene``): real LIBERO layouts, no
simulator, no LIBERO or MuJoCo import. Only ``test_snapshot_answers_what_the_live_scene_answers``
(marked ``sim``) builds an env: it checks the recording against the live SceneView.

Regenerate the fixtures with ``.venv/bin/python fixtures/make_scenes.py``.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bridgelang.envs.snapshot import SnapshotError, SnapshotScene, load_snapshot
from bridgelang.grounding.phrases import GroundingError, candidates, ground_object
from bridgelang.grounding.places import open_direction, resolve_place
from bridgelang.planners.scene import ScenePlanner, relation_items
from bridgelang.policies.scripted.policy import ScriptedPolicy, check_grounded
from bridgelang.text.clean import clean_plan
from bridgelang.text.grammar import compile_instruction

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "fixtures" / "scenes"
SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
KEYS = [f"{suite}-t{i:02d}" for suite in SUITES for i in range(10)]

# What the task's own instruction grounds to, skill by skill: (verb, object(s) acted on, place
# target), "it" resolved as the policy's memory resolves it. Checked once against each task's
# BDDL goal when the fixtures were recorded (the goal is not in the snapshot and the test never
# reads it): every object and target below is the one the goal names, or the fixture whose
# region it names.
EXPECTED = {
    **{f"libero_spatial-t{i:02d}": [("pick", "akita_black_bowl_1", None), ("place", "akita_black_bowl_1", "plate_1")]
       for i in range(10)},
    **{f"libero_object-t{i:02d}": [("pick", obj, None), ("place", obj, "basket_1")] for i, obj in enumerate((
        "alphabet_soup_1", "cream_cheese_1", "salad_dressing_1", "bbq_sauce_1", "ketchup_1", "tomato_sauce_1",
        "butter_1", "milk_1", "chocolate_pudding_1", "orange_juice_1"))},
    "libero_goal-t00": [("open", "wooden_cabinet_1", None)],
    "libero_goal-t01": [("place", "akita_black_bowl_1", "flat_stove_1")],
    "libero_goal-t02": [("place", "wine_bottle_1", "wooden_cabinet_1")],
    "libero_goal-t03": [("open", "wooden_cabinet_1", None), ("place", "akita_black_bowl_1", "wooden_cabinet_1")],
    "libero_goal-t04": [("place", "akita_black_bowl_1", "wooden_cabinet_1")],
    "libero_goal-t05": [("push", "plate_1", None)],
    "libero_goal-t06": [("place", "cream_cheese_1", "akita_black_bowl_1")],
    "libero_goal-t07": [("turn_on", "flat_stove_1", None)],
    "libero_goal-t08": [("place", "akita_black_bowl_1", "plate_1")],
    "libero_goal-t09": [("place", "wine_bottle_1", "wine_rack_1")],
    "libero_10-t00": [("place", "alphabet_soup_1", "basket_1"), ("place", "tomato_sauce_1", "basket_1")],
    "libero_10-t01": [("place", "cream_cheese_1", "basket_1"), ("place", "butter_1", "basket_1")],
    "libero_10-t02": [("turn_on", "flat_stove_1", None), ("place", "moka_pot_1", "flat_stove_1")],
    "libero_10-t03": [("place", "akita_black_bowl_1", "white_cabinet_1"), ("close", "white_cabinet_1", None)],
    "libero_10-t04": [("place", "porcelain_mug_1", "plate_1"), ("place", "white_yellow_mug_1", "plate_2")],
    "libero_10-t05": [("pick", "black_book_1", None), ("place", "black_book_1", "desk_caddy_1")],
    "libero_10-t06": [("place", "porcelain_mug_1", "plate_1"), ("place", "chocolate_pudding_1", "plate_1")],
    "libero_10-t07": [("place", "alphabet_soup_1", "basket_1"), ("place", "cream_cheese_1", "basket_1")],
    "libero_10-t08": [("place", ("moka_pot_1", "moka_pot_2"), "flat_stove_1")],
    "libero_10-t09": [("place", "white_yellow_mug_1", "microwave_1"), ("close", "microwave_1", None)],
}

# Where the scene plan grounds differently from the task on the first frame. The plan repeats
# the object by name without its qualifier ("grasp black_bowl next to plate; place black_bowl
# on plate"), and "black bowl" alone grounds to the bowl nearest the hand: on the first frame
# that is the other bowl in these layouts. When the policy runs, the place comes after the pick,
# with the grasped bowl nearest the hand, so these episodes are not expected to go wrong.
PLAN_REGROUNDS = {
    key: [("pick", "akita_black_bowl_1", None), ("place", "akita_black_bowl_2", "plate_1")]
    for key in ("libero_spatial-t06", "libero_spatial-t08", "libero_spatial-t09")
}

# Tasks whose first frame the scene planner cannot plan, with the reason its error gives; each
# must still fail that way (a fix or a new failure is noticed). None at present: all 40 plan.
EXPECTED_PLAN_FAILURES: dict[str, str] = {}


@pytest.fixture(scope="module")
def scenes() -> dict[str, SnapshotScene]:
    return {key: load_snapshot(SCENES / f"{key}.json") for key in KEYS}


def language(scene: SnapshotScene) -> str:
    return scene.data["language"]


def grounded(scene, skills) -> list[tuple]:
    """(verb, object(s), place target) the way the policy resolves them on its first frame,
    "it" resolved as its memory does: the last object picked or placed, the last target."""
    out, last, target = [], None, None
    for s in skills:
        if s.obj and s.obj != "it":
            if s.obj.startswith("each "):
                obj = tuple(candidates(scene, s.obj[5:]))
            else:
                obj = ground_object(scene, s.obj, s.qualifier)
        else:
            obj = last if s.verb in ("pick", "place", "push") else (target and ground_object(scene, target))
        place = None
        if s.verb == "place":
            target = target if s.target == "it" else s.target
            place = resolve_place(scene, s.relation, target).name
        elif s.verb in ("open", "close", "turn_on", "turn_off") and s.obj not in (None, "it"):
            target = s.obj
        if s.verb in ("pick", "place", "push"):
            last = obj
        out.append((s.verb, obj, place))
    return out


# -- the files -------------------------------------------------------------------------------
def test_every_task_has_a_snapshot_of_its_settled_first_frame(scenes):
    assert sorted(p.stem for p in SCENES.glob("*.json")) == sorted(KEYS)
    for key, scene in scenes.items():
        d = scene.data
        assert f"{d['suite']}-t{d['task_id']:02d}" == key and d["init_state"] == 0
        assert d["protocol"] == "openvla" and d["settle_steps"] == 10 and language(scene)
        assert "goal" not in json.dumps(sorted(d)), key  # no BDDL goal among its keys
    total = sum(p.stat().st_size for p in SCENES.glob("*.json"))
    assert total < 3 * 2**20, f"fixtures/scenes is {total / 2**20:.1f} MiB"


def test_a_snapshot_answers_like_a_scene(scenes):
    scene = scenes["libero_spatial-t05"]
    assert scene.category("akita_black_bowl_1") == "akita_black_bowl" and "main_table" in scene.fixtures
    assert not scene.has_body("main_table")  # the table is a fixture without a body, as live
    bowl = scene.box("akita_black_bowl_1")
    assert np.all(bowl.size > 0.03) and bowl.lo[2] > 0.8
    rot = scene.rotation("akita_black_bowl_1")
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) and rot[2, 2] < 0.98  # tilted: it rests on the ramekin's rim
    w, x, y, z = scene.quat("akita_black_bowl_1")
    assert rot[2, 2] == pytest.approx(1 - 2 * (x * x + y * y), abs=1e-5)
    assert scene.in_contact("akita_black_bowl_1", "glazed_rim_porcelain_ramekin_1")  # "the bowl on the ramekin"
    assert not scene.in_contact("akita_black_bowl_1", "plate_1") and not scene.gripper_touches("akita_black_bowl_1")
    assert 0.05 < scene.gripper_gap() < 0.09 and scene.eef_pos()[2] > bowl.hi[2]
    angle, lo, hi = scene.wrist_joint()
    assert lo < angle < hi
    assert scene.has_joint("robot0_joint7") and scene.has_site("gripper0_grip_site")  # known, not recorded
    assert len(scene.state_hash()) == 24
    names = {n for n, _ in scene.obstacle_boxes()}
    assert names == set(scene.data["bodies"]) and "plate_1" not in {n for n, _ in scene.obstacle_boxes(("plate_1",))}


@pytest.mark.parametrize("method, args, message", [
    ("box", ("banana_1",), "box: no simulated body named 'banana_1'"),
    ("joint", ("robot0_joint1",), "joint: 'robot0_joint1': not of an object or fixture, not recorded"),
    ("joint", ("akita_black_bowl_1_joint0",), "is a free joint"),
    ("site_pos", ("gripper0_grip_site",), "site_pos: 'gripper0_grip_site': not on an object or fixture, not recorded"),
    ("geoms_box", ([3],), "geoms_box: a snapshot has no geom ids"),
    ("geom_box", ("table_collision",), "geom_box: geom 'table_collision' is not recorded"),
])
def test_what_a_snapshot_cannot_answer_raises_naming_the_method(scenes, method, args, message):
    with pytest.raises(SnapshotError, match=message):
        getattr(scenes["libero_spatial-t05"], method)(*args)


def test_planning_imports_neither_libero_nor_mujoco():
    code = ("import sys; from bridgelang.envs.snapshot import load_snapshot; "
            "from bridgelang.planners.scene import ScenePlanner; "
            "from bridgelang.policies.scripted.policy import ScriptedPolicy, check_grounded\n"
            f"for p in {sorted(str(p) for p in SCENES.glob('*.json'))!r}:\n"
            "    s = load_snapshot(p); assert ScenePlanner().plan(None, s.data['language'], s).status == 'ok'\n"
            "    pol = ScriptedPolicy(); pol.reset(s.data['language'], 7); check_grounded(s, pol.choose_skills(s))\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'libero', 'robosuite'))\n"
            "assert not bad, bad")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


# -- all 40 tasks ----------------------------------------------------------------------------
@pytest.mark.parametrize("key", KEYS)
def test_the_scene_planner_plans_every_task_in_terms_of_the_scene(scenes, key):
    scene = scenes[key]
    result = ScenePlanner().plan(None, language(scene), scene)
    if key in EXPECTED_PLAN_FAILURES:
        assert result.status == "error" and EXPECTED_PLAN_FAILURES[key] in (result.error or ""), result
        return
    assert result.status == "ok", result.error or result.degenerate
    assert result.plan.objects and result.plan.subgoals
    cleaned = clean_plan(result.plan)
    skills = compile_instruction(cleaned)
    check_grounded(scene, skills)  # every named object and target is in the scene
    assert grounded(scene, skills) == PLAN_REGROUNDS.get(key, EXPECTED[key])  # it means what the task says
    # the plan as the policy gets it in mode cleaned: it follows the plan, not the task
    policy = ScriptedPolicy()
    policy.reset(f"{language(scene)}? {cleaned}.", 7)
    assert policy.choose_skills(scene) == skills and policy.followed == "plan"


@pytest.mark.parametrize("key", KEYS)
def test_the_scripted_policy_grounds_every_task(scenes, key):
    scene = scenes[key]
    policy = ScriptedPolicy()
    policy.reset(language(scene), 7)
    skills = policy.choose_skills(scene)
    assert skills and policy.followed == "task"
    check_grounded(scene, skills)
    found = grounded(scene, skills)
    assert found == EXPECTED[key]
    main = next(o for _, o, _ in found if o is not None)  # the task's main object
    for name in (main if isinstance(main, tuple) else (main,)):
        assert scene.has_body(name) and name in {**scene.objects, **scene.fixtures}


def test_expected_failures_name_real_tasks():
    assert set(EXPECTED_PLAN_FAILURES) <= set(KEYS) and set(PLAN_REGROUNDS) <= set(KEYS) and set(EXPECTED) == set(KEYS)


# -- real layouts for what tests/test_grounding.py and test_scene_planner.py fake ------------
@pytest.mark.parametrize("key, phrase, qualifier", [
    ("libero_spatial-t00", "black bowl", ("between", "plate and ramekin")),
    ("libero_spatial-t01", "black bowl", ("next to", "ramekin")),
    ("libero_spatial-t02", "black bowl", ("from", "table center")),
    ("libero_spatial-t03", "black bowl", ("on", "cookie box")),
    ("libero_spatial-t04", "black bowl", ("in", "top drawer of wooden cabinet")),
    ("libero_spatial-t05", "black bowl", ("on", "ramekin")),
    ("libero_spatial-t06", "black bowl", ("next to", "cookie box")),
    ("libero_spatial-t07", "black bowl", ("on", "stove")),
    ("libero_spatial-t08", "black bowl", ("next to", "plate")),
    ("libero_spatial-t09", "black bowl", ("on", "wooden cabinet")),
])
def test_the_qualifier_tells_the_two_bowls_apart(scenes, key, phrase, qualifier):
    """Each layout has two black bowls; the qualifier, not the hand's distance, picks the one the
    goal names (akita_black_bowl_1), so the other is picked without it in some layouts."""
    scene = scenes[key]
    assert candidates(scene, phrase) == ["akita_black_bowl_1", "akita_black_bowl_2"]
    assert ground_object(scene, phrase, qualifier) == "akita_black_bowl_1"


def test_without_a_qualifier_the_nearest_bowl_is_taken_and_it_is_sometimes_the_wrong_one(scenes):
    nearest = {key: ground_object(scenes[key], "black bowl") for key in KEYS[:10]}
    assert "akita_black_bowl_2" in nearest.values(), nearest


def test_left_and_right_plates_follow_libero(scenes):
    scene = scenes["libero_10-t04"]
    assert scene.pos("plate_1")[1] < 0 < scene.pos("plate_2")[1]  # left is -y
    assert ground_object(scene, "left plate") == "plate_1" and ground_object(scene, "right plate") == "plate_2"


def test_place_targets_on_real_layouts(scenes):
    goal = scenes["libero_goal-t08"]
    on_plate = resolve_place(goal, "on", "plate")
    assert np.allclose(on_plate.xy, goal.pos("plate_1")[:2]) and not on_plate.inside
    assert on_plate.surface_z == pytest.approx(goal.box("plate_1").hi[2])
    # "to the right of the plate" lands in the region the goal checks
    room = scenes["libero_10-t06"]
    right = resolve_place(room, "right_of", "plate")
    region = "living_room_table_plate_right_region"
    assert np.allclose(right.xy, room.pos("plate_1")[:2] + [0, 0.10])
    assert np.all(np.abs(right.xy - room.site_pos(region)[:2]) <= room.site_size(region)[:2] + 0.01)
    # a fixture's region: the stove's cook region, the top drawer, the caddy's back compartment
    assert resolve_place(goal, "on", "stove").site == "flat_stove_1_cook_region"
    drawer = resolve_place(scenes["libero_goal-t03"], "in", "top drawer")
    assert drawer.site == "wooden_cabinet_1_top_region" and drawer.inside
    assert resolve_place(scenes["libero_10-t05"], "in", "back compartment of caddy").site == "desk_caddy_1_back_contain_region"


def test_the_microwave_is_entered_by_the_mugs_handle(scenes):
    from bridgelang.policies.scripted import enclosed

    scene = scenes["libero_10-t09"]
    target = resolve_place(scene, "in", "microwave")
    opening = enclosed.opening_of(scene, target)
    assert opening is not None and np.allclose(opening, [0, -1, 0], atol=1e-3)  # a roof: in through the front
    assert float(enclosed.handle_direction(scene, "white_yellow_mug_1") @ opening) > 0.9
    assert enclosed.door_joint(scene, "microwave_1") and scene.joint("microwave_1_microjoint") < -1.0  # open
    assert enclosed.opening_of(scene, resolve_place(scenes["libero_10-t04"], "on", "plate")) is None


def test_drawers_and_the_knob_are_found_on_the_cabinet_and_the_stove(scenes):
    from bridgelang.policies.scripted import articulated as art

    scene = scenes["libero_goal-t00"]
    joint = art.drawer_joint(scene, "wooden_cabinet_1", "middle")
    out = open_direction(scene, joint)
    assert scene.joint(joint) == pytest.approx(0.0, abs=1e-3) and np.isclose(np.linalg.norm(out), 1.0)
    handle = art.handle_box(scene, joint)
    assert all(float(handle.center @ out) >= float(b.center @ out) for b in scene.joint_part_boxes(joint))
    assert len(scene.joint_part_boxes(art.knob_joint(scene, "flat_stove_1"))) > 1
    assert art.drawer_joint(scenes["libero_10-t03"], "white_cabinet_1", "bottom") == "white_cabinet_1_bottom_level"
    with pytest.raises(ValueError, match="flat_stove_1 has no bottom drawer"):
        art.drawer_joint(scene, "flat_stove_1", "bottom")


def test_relations_come_from_real_geometry(scenes):
    assert "akita_black_bowl:on:glazed_rim_porcelain_ramekin" in relation_items(scenes["libero_spatial-t05"])
    assert "akita_black_bowl:on:cookies" in relation_items(scenes["libero_spatial-t03"])
    plan = ScenePlanner().plan(None, language(scenes["libero_goal-t08"]), scenes["libero_goal-t08"])
    assert plan.status == "ok" and [s.text for s in plan.plan.subgoals] == ["place bowl on plate"]
    assert "akita_black_bowl:black:1" in plan.raw and "plate:plain:1" in plan.raw


def test_a_phrase_that_names_nothing_lists_what_is_there(scenes):
    scene = scenes["libero_spatial-t00"]
    with pytest.raises(GroundingError, match="'banana' names nothing in the scene; objects: akita_black_bowl"):
        ground_object(scene, "banana")
    with pytest.raises(GroundingError):
        check_grounded(scene, compile_instruction("put the banana on the plate"))
    policy = ScriptedPolicy()  # a plan naming what is not there: the policy falls back to the task
    policy.reset(f"{language(scene)}? grasp banana; place banana on plate.", 7)
    assert policy.choose_skills(scene) and policy.followed == "task"


# -- the recording against the simulator -----------------------------------------------------
def _make_scenes():
    spec = importlib.util.spec_from_file_location("make_scenes", ROOT / "fixtures" / "make_scenes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _same_box(a, b, atol=2e-6):
    return np.allclose(a.lo, b.lo, atol=atol) and np.allclose(a.hi, b.hi, atol=atol)


@pytest.mark.sim
def test_snapshot_answers_what_the_live_scene_answers():
    """One env (libero_spatial t05: drawers, a knob, a bowl resting on the ramekin): its live
    SceneView on the settled first frame against a fresh recording and the stored fixture."""
    check_against_live("libero_spatial-t05")


def check_against_live(key: str) -> None:
    """Every answer of the recorded scene equals the live one's (a stale fixture says so)."""
    from bridgelang.envs.libero_env import LiberoEnv
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.snapshot import record_snapshot
    from bridgelang.envs.suites import get_task

    make = _make_scenes()
    suite, tid = key.rsplit("-t", 1)
    task, protocol = get_task(suite, int(tid)), get_protocol(make.PROTOCOL)
    with LiberoEnv(task, cameras=False, env_seed=protocol.env_seed, sim=make.SIM) as env:
        make.settle(env, task, protocol)
        live = env.scene
        snap = SnapshotScene(json.loads(json.dumps(record_snapshot(live))))
        stored = load_snapshot(SCENES / f"{key}.json")
        assert stored.state_hash() == live.state_hash(), f"{key}: stale fixture; run fixtures/make_scenes.py"
        for scene in (snap, stored):
            assert scene.objects == live.objects and scene.fixtures == live.fixtures and scene.regions == live.regions
            for name in {**live.objects, **live.fixtures}:
                assert scene.has_body(name) == live.has_body(name)
                if not live.has_body(name):
                    continue
                for method in ("pos", "quat", "rotation"):
                    assert np.allclose(getattr(scene, method)(name), getattr(live, method)(name), atol=2e-6), (name, method)
                assert _same_box(scene.box(name), live.box(name)) and _same_box(scene.local_box(name), live.local_box(name))
                assert scene.gripper_touches(name) == live.gripper_touches(name)
                for other in live._body_id:
                    assert scene.in_contact(name, other) == live.in_contact(name, other), (name, other)
            for exclude in ((), (next(iter(live._body_id)),)):
                ours, theirs = scene.obstacle_boxes(exclude), live.obstacle_boxes(exclude)
                assert [n for n, _ in ours] == [n for n, _ in theirs]
                assert all(_same_box(a, b) for (_, a), (_, b) in zip(ours, theirs))
            for geom in scene._geom_boxes:
                assert _same_box(scene.geom_box(geom), live.geom_box(geom)), geom
            model = live._sim.model
            for site in model.site_names:
                assert scene.has_site(site) == live.has_site(site)
                if site in scene._sites:
                    assert np.allclose(scene.site_pos(site), live.site_pos(site), atol=2e-6)
                    assert np.allclose(scene.site_size(site), live.site_size(site), atol=2e-6)
            assert set(scene._sites) >= {r for r in live.regions if live.has_site(r)}
            for joint in model.joint_names:
                assert scene.has_joint(joint) == live.has_joint(joint)
                if joint not in scene._joints:
                    continue
                if scene._joints[joint]["type"] in ("hinge", "slide"):
                    assert scene.joint(joint) == pytest.approx(live.joint(joint), abs=2e-6), joint
                assert np.allclose(scene.joint_axis(joint), live.joint_axis(joint), atol=2e-6)
                assert np.allclose(scene.joint_anchor(joint), live.joint_anchor(joint), atol=2e-6)
                ours, theirs = scene.joint_part_boxes(joint), live.joint_part_boxes(joint)
                assert len(ours) == len(theirs) and all(_same_box(a, b) for a, b in zip(ours, theirs)), joint
            for method in ("eef_pos", "robot_base_pos", "eef_rotation", "gripper_qpos"):
                assert np.allclose(getattr(scene, method)(), getattr(live, method)(), atol=2e-6), method
            assert np.allclose(scene.wrist_joint(), live.wrist_joint(), atol=2e-6)
            assert scene.gripper_gap() == pytest.approx(live.gripper_gap(), abs=4e-6)
            # and what planning reads from them is the same
            policy = ScriptedPolicy()
            policy.reset(task.language, 7)
            assert grounded(scene, policy.choose_skills(scene)) == grounded(live, policy.choose_skills(live))
            assert ScenePlanner().plan(None, task.language, scene).raw == ScenePlanner().plan(None, task.language, live).raw
