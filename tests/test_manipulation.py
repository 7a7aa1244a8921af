"""Unit tests of the scripted policy's manipulation geometry, on stand-in scenes (no MuJoCo).

Wrist turns, the poses for pushing a drawer and taking a mug by its handle, clearing a
drawer's path and finding the opening of a roofed container.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridgelang.envs.scene import Box
from bridgelang.policies.scripted import articulated as art
from bridgelang.policies.scripted import clearing, enclosed
from bridgelang.policies.scripted import motion as m


def box(lo, hi) -> Box:
    return Box(np.array(lo, float), np.array(hi, float))


class BoxScene:
    """A stand-in scene of named boxes, joints and a hand: just what the geometry reads."""

    def __init__(self, boxes=None, objects=(), fixtures=(), yaw=0.0, wrist=0.77, joints=None, sites=None):
        self.boxes = {n: list(b) for n, b in (boxes or {}).items()}
        self.objects = {n: n for n in objects}
        self.fixtures = {n: n for n in fixtures}
        self.yaw, self.wrist = yaw, wrist
        self.joints = joints or {}
        self.sites = sites or {}
        self.origins = {}

    # the hand
    def eef_pos(self):
        return np.array([-0.2, 0.0, 1.17])

    def eef_rotation(self):
        return m.down(self.yaw)

    def wrist_joint(self):
        return self.wrist, -2.9, 2.9

    # bodies
    def category(self, name):
        return name

    def obstacle_boxes(self, exclude=()):
        return [(n, b) for n, bs in self.boxes.items() if n not in exclude for b in bs]

    def box(self, name):
        bs = self.boxes[name]
        return box(np.min([b.lo for b in bs], axis=0), np.max([b.hi for b in bs], axis=0))

    def pos(self, name):
        return self.origins.get(name, self.box(name).center)

    def rotation(self, name):
        return np.eye(3)

    def local_box(self, name):
        b, p = self.box(name), self.pos(name)
        return box(b.lo - p, b.hi - p)

    # joints and sites
    def has_joint(self, joint):
        return joint in self.joints

    def joint_part_boxes(self, joint):
        return self.joints[joint]["parts"]

    def joint_anchor(self, joint):
        return np.array(self.joints[joint]["anchor"], float)

    def site_pos(self, site):
        return np.array(self.sites[site][0], float)

    def site_size(self, site):
        return np.array(self.sites[site][1], float)


def rot_angle(a, b) -> float:
    return float(np.linalg.norm(m.axis_angle(a @ b.T)))


# -- wrist turns --------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.floats(-2.6, 2.6), st.floats(-3.1, 3.1), st.floats(-3.1, 3.1))
def test_a_turn_keeps_the_wrist_inside_its_limits_when_either_way_can(wrist, now, target):
    scene = BoxScene(yaw=now, wrist=wrist)
    turn = m.yaw_turn(scene, target)
    assert np.isclose(np.cos(now + turn), np.cos(target), atol=1e-6)  # it ends at the target
    assert np.isclose(np.sin(now + turn), np.sin(target), atol=1e-6)
    d = m.wrap(target - now)
    ways = (d, d - 2 * np.pi * np.sign(d))
    if any(-2.9 + m.WRIST_MARGIN <= wrist - w <= 2.9 - m.WRIST_MARGIN for w in ways):
        assert -2.9 + m.WRIST_MARGIN <= wrist - turn <= 2.9 - m.WRIST_MARGIN


def test_a_half_turn_from_the_start_pose_goes_the_way_the_wrist_has_room_for():
    # LIBERO's start pose: wrist joint at 0.77 of +-2.9; a +yaw turn lowers it
    assert m.yaw_turn(BoxScene(yaw=0.0, wrist=0.77), np.pi) > 0
    assert m.yaw_turn(BoxScene(yaw=0.0, wrist=-0.77), np.pi) < 0


def test_pinch_yaw_keeps_grasp_yaw_near_the_start_and_the_near_equivalent_when_turned():
    assert m.pinch_yaw(BoxScene(yaw=0.0), 0.4) == pytest.approx(0.4)
    turned = m.pinch_yaw(BoxScene(yaw=np.pi, wrist=-2.2), 0.3)  # after a drawer pull
    assert abs(m.wrap(turned - np.pi)) <= np.pi / 2 and np.isclose(np.sin(2 * (turned - 0.3)), 0, atol=1e-9)
    # -1.57 after one can, +1.57 for the next: the same grip, not a half turn (wrist has room)
    assert m.wrap(m.pinch_yaw(BoxScene(yaw=-1.57, wrist=1.0), 1.57)) == pytest.approx(-1.57, abs=0.01)
    # ... unless the wrist is at its limit: then the half turn stays (and is made gradually)
    assert m.wrap(m.pinch_yaw(BoxScene(yaw=-1.57, wrist=2.86), 1.57)) == pytest.approx(1.57, abs=0.01)


def test_follow_rotations_asks_for_small_steps_and_ends_on_the_path_end():
    scene = BoxScene(yaw=0.0)
    path = lambda t: m.down(t * np.pi)  # noqa: E731 - a half turn, ambiguous in one go
    actions = list(m.follow_rotations(scene, scene.eef_pos(), path, m.OPEN, turned=np.pi))
    assert len(actions) == int(np.ceil(np.pi / m.TURN_RATE))
    first = m.axis_angle(path(1 / len(actions)) @ scene.eef_rotation().T)
    assert np.allclose(actions[0][3:6], first / m.ROT_SCALE)  # the first goal is one small step away


def test_the_turn_toward_a_handle_ends_facing_it(monkeypatch):
    seen = {}

    def capture(scene, pos, path, grip, turned):
        seen.update(path=path, turned=turned)
        return iter(())

    monkeypatch.setattr(m, "follow_rotations", capture)
    for out in ([0, 1, 0], [1, 0, 0], [0, -1, 0]):
        out = np.array(out, float)
        list(art.turn_to_face(BoxScene(yaw=0.0), out, [0, 0, 1]))
        assert rot_angle(seen["path"](0.0), m.down(0.0)) < 1e-6
        assert rot_angle(seen["path"](1.0), art.facing(out)[0]) < 1e-6
        assert seen["turned"] >= np.pi / 2


@pytest.mark.parametrize("out", [[0, -1, 0], [0, 1, 0], [1, 0, 0]])
def test_the_push_and_handle_poses_point_into_the_cabinet_tilted_down(out):
    out = np.array(out, float)
    push, _ = art.pushing_pose(out)
    for rot in (push, enclosed.handle_pose(out)):
        pointing, closing = rot[:, 2], rot[:, 0]
        assert np.isclose(pointing @ -out, np.cos(np.pi / 4), atol=1e-9)  # half into the cabinet
        assert np.isclose(pointing[2], -np.sin(np.pi / 4), atol=1e-9)  # half down
        assert np.isclose(closing[2], 0, atol=1e-9) and np.isclose(closing @ out, 0, atol=1e-9)


# -- clearing a drawer's path ---------------------------------------------------------------
def drawer_scene():
    """A top drawer sliding out towards +y over a bowl; a plate under it too, a bottle aside."""
    drawer = [box([-0.07, -0.30, 1.00], [0.14, -0.15, 1.09])]
    return BoxScene(
        boxes={
            "bowl": [box([-0.13, -0.04, 0.90], [-0.03, 0.06, 0.95])],
            "plate": [box([-0.02, -0.10, 0.90], [0.12, 0.04, 0.92])],
            "bottle": [box([-0.21, -0.07, 0.90], [-0.17, -0.02, 1.06])],
            "cabinet": [box([-0.08, -0.45, 0.90], [0.15, -0.15, 1.20])],
        },
        objects=("bowl", "plate", "bottle"),
        fixtures=("cabinet",),
        joints={"cabinet_top_level": {"parts": drawer, "anchor": [0, 0, 0]}},
    )


def test_what_stands_in_the_drawers_path_is_found_and_given_a_free_spot_outside_it():
    scene = drawer_scene()
    out = np.array([0.0, 1.0, 0.0])
    assert set(clearing.in_the_way(scene, "cabinet_top_level", out)) == {"bowl", "plate"}
    sweep = clearing.sweep_box(scene, "cabinet_top_level", out)
    assert sweep.hi[1] == pytest.approx(-0.15 + clearing.SWEEP_TRAVEL)
    spot = clearing.free_spot(scene, "bowl", sweep)
    r = 0.05
    outside = spot[0] + r < sweep.lo[0] or spot[0] - r > sweep.hi[0] or spot[1] - r > sweep.hi[1]
    assert outside, f"spot {spot} overlaps the drawer's path {sweep}"
    assert np.linalg.norm(spot - scene.pos("bowl")[:2]) <= clearing.SEARCH_HALF * np.sqrt(2)


def test_only_the_objects_the_program_handles_are_moved_out_of_the_way():
    scene = drawer_scene()
    gen = clearing.clear_drawer_path(scene, None, "cabinet_top_level", np.array([0.0, 1.0, 0.0]), needed=set())
    with pytest.raises(StopIteration) as done:
        next(gen)
    moved = done.value.value
    assert moved == []


# -- a roofed container and a mug's handle ----------------------------------------------------
def microwave_scene(roof=True):
    walls = [
        box([-0.18, 0.27, 0.92], [-0.15, 0.47, 1.11]),  # left side
        box([0.05, 0.27, 0.92], [0.16, 0.47, 1.11]),  # control panel side
        box([-0.15, 0.44, 0.92], [0.05, 0.47, 1.11]),  # back
        box([-0.15, 0.27, 0.92], [0.05, 0.44, 0.944]),  # floor
    ]
    if roof:
        walls.append(box([-0.15, 0.27, 1.09], [0.05, 0.44, 1.11]))
    door = [box([-0.21, 0.01, 0.92], [-0.18, 0.27, 1.11])]
    return BoxScene(
        boxes={"microwave": walls + door},
        fixtures=("microwave",),
        joints={"microwave_microjoint": {"parts": door, "anchor": [-0.18, 0.27, 1.02]}},
        sites={"microwave_heating_region": ([-0.01, 0.37, 1.02], [0.12, 0.08, 0.08])},
    )


def test_a_roofed_region_opens_where_no_wall_is_and_an_open_one_has_no_opening():
    opening = enclosed.roofed_opening(microwave_scene(), "microwave", "microwave_heating_region")
    assert np.allclose(opening, [0, -1, 0])
    assert enclosed.roofed_opening(microwave_scene(roof=False), "microwave", "microwave_heating_region") is None
    assert enclosed._opening_plane(microwave_scene(), "microwave", opening) == pytest.approx(-0.27)


def test_a_mugs_handle_is_found_from_its_body_not_its_origin():
    # a ring of eight wall pieces round (0, 0) and a handle towards -y; the origin sits 2 cm
    # towards the handle, as the yellow and white mug's does
    ring = []
    for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        c = np.array([0.045 * np.cos(a), 0.045 * np.sin(a), 0.95])
        ring.append(box(c - [0.012, 0.012, 0.05], c + [0.012, 0.012, 0.05]))
    handle = [box([-0.008, -0.088, 0.93], [0.008, -0.079, 0.98])]
    scene = BoxScene(boxes={"mug": ring + handle}, objects=("mug",))
    scene.origins["mug"] = np.array([0.0, -0.02, 0.9])
    assert np.allclose(enclosed.handle_direction(scene, "mug"), [0, -1, 0], atol=1e-6)
    plain = BoxScene(boxes={"bowl": ring}, objects=("bowl",))
    assert enclosed.handle_direction(plain, "bowl") is None


@pytest.mark.parametrize("out", [[0, -1, 0], [1, 0, 0]])
def test_the_ramps_end_on_the_poses_the_skills_then_hold(out):
    out = np.array(out, float)
    scene = BoxScene(yaw=0.0)
    theta = float(np.arctan2(out[0], -out[1]))
    path, _ = m.tilt_and_turn(scene, theta, enclosed.HANDLE_TILT, theta + np.pi / 2)
    assert rot_angle(path(1.0), enclosed.handle_pose(out)) < 1e-6
    push, yaw = art.pushing_pose(out)
    path, _ = m.tilt_and_turn(scene, yaw - art.PUSH_ROLL, art.PUSH_TILT, yaw)
    assert rot_angle(path(1.0), push) < 1e-6 and rot_angle(path(0.0), m.down(0.0)) < 1e-6
