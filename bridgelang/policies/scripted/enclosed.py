"""Put a mug into an enclosure with a roof (the microwave) and close its hinged door.

A top-down grasp cannot put anything into the microwave: the hand above the mug is taller
than the cavity. A person takes the mug by its handle and slides it in body first; so does
this reference policy, when the handle points out of the opening. The door is then swung
shut by pushing its outer face along the arc it turns on.
"""

from __future__ import annotations

import logging

import numpy as np

from bridgelang.policies.scripted import motion as m
from bridgelang.policies.scripted import skills as sk
from bridgelang.policies.scripted.grasps import yaw_closing_along

log = logging.getLogger("bridgelang.scripted")

RAY_REACH = 0.30  # m: how far from a region's centre a wall counts as closing that side
HANDLE_TILT = np.pi / 4  # hand pointing half-way between down and into the opening
INSERT_CLEARANCE = 0.012  # m the mug (handle included) ends inside the door's plane
FLOOR_CLEARANCE = 0.025  # m the mug's bottom is carried above the cavity's floor (it hangs tilted)
DOOR_PUSH_RADIUS = 0.17  # m from the hinge where the hand pushes the door
DOOR_LEAD = 0.30  # rad: the hand's goal runs this far ahead of the door along its arc
DOOR_CLOSED_Q = -0.005  # LIBERO's Microwave is closed for q > -0.005


def door_joint(scene, fixture: str) -> str | None:
    joint = f"{fixture}_microjoint"
    return joint if scene.has_joint(joint) else None


def opening_of(scene, target) -> np.ndarray | None:
    """The opening of a place target under a roof, or None for an ordinary target."""
    if target.fixture is None or target.site is None:
        return None
    return roofed_opening(scene, target.fixture, target.site)


def roofed_opening(scene, fixture: str, site: str) -> np.ndarray | None:
    """The horizontal direction out of the opening of a region with a roof over it, or None
    when nothing of the fixture covers the region (an open container, a table region)."""
    centre = scene.site_pos(site)
    walls = _walls(scene, fixture)
    roof = any(b.lo[2] > centre[2] and _covers(b, centre) for b in walls)
    if not roof:
        return None
    for direction in (np.array(d, dtype=float) for d in ((0, -1, 0), (-1, 0, 0), (1, 0, 0), (0, 1, 0))):
        if not any(_ray_hits(centre, direction, b) for b in walls):
            return direction
    return None


def _same(a, b) -> bool:
    return bool(np.allclose(a.lo, b.lo) and np.allclose(a.hi, b.hi))


def _covers(box, p) -> bool:
    return bool(box.lo[0] <= p[0] <= box.hi[0] and box.lo[1] <= p[1] <= box.hi[1])


def _ray_hits(p, direction, box) -> bool:
    for s in np.linspace(0.0, RAY_REACH, 31):
        q = p + direction * s
        if np.all(box.lo <= q) and np.all(q <= box.hi):
            return True
    return False


def handle_direction(scene, name: str) -> np.ndarray | None:
    """The horizontal world direction a mug's handle points, or None without a handle.

    Measured from the middle of the object's solid pieces, which the ring of the body
    dominates: a mug's origin can sit off its body's axis (the yellow and white mug's, by
    2 cm towards the handle), so the origin cannot tell the handle's side."""
    pos, rot = scene.pos(name), scene.rotation(name)
    centres = np.array([(b.center - pos) @ rot for other, b in scene.obstacle_boxes() if other == name])
    middle = centres.mean(axis=0)
    local = scene.local_box(name)
    reach = {(k, 1): local.hi[k] - middle[k] for k in (0, 1)} | {(k, -1): middle[k] - local.lo[k] for k in (0, 1)}
    (axis, sign), far = max(reach.items(), key=lambda kv: kv[1])
    if far < min(reach.values()) + 0.015:
        return None
    d = rot[:, axis] * sign
    d[2] = 0.0
    return d / np.linalg.norm(d)


def handle_pose(opening: np.ndarray) -> np.ndarray:
    """The hand tilted to point into the opening (against ``opening``), fingers closing across
    the handle's thickness (horizontal, across the opening)."""
    theta = yaw_closing_along(-opening)
    return m.rot_z(theta) @ m.rot_x(HANDLE_TILT) @ m.down(np.pi / 2)


def insert_by_handle(scene, hand, name: str, fixture: str, site: str, opening: np.ndarray):
    """Take ``name`` by its handle (it must point out of the opening) and slide it in."""
    handle = handle_direction(scene, name)
    if handle is None or float(handle @ opening) < 0.9:
        log.debug("insert %s: handle %s does not point out of the opening %s", name, handle, opening)
        return False
    rot = handle_pose(opening)
    pointing = rot[:, 2]  # the hand's approach axis: the eef z axis points from the palm to the fingertips
    centre = scene.pos(name)
    box = scene.box(name)
    along = float(np.max([c @ handle for c in (box.lo, box.hi)]) - centre @ handle)  # centre to handle end
    # fingertips a little inside the handle's outer bar, in its upper half
    tip = centre + handle * (along - 0.012)
    tip[2] = box.hi[2] - 0.03
    grasp = tip - pointing * m.FINGERTIP_BELOW_EEF
    behind = grasp - pointing * 0.10
    theta = yaw_closing_along(-opening)
    path, turned = m.tilt_and_turn(scene, theta, HANDLE_TILT, theta + np.pi / 2)

    log.debug("insert %s: grasp handle at %s, pointing %s", name, np.round(grasp, 3), np.round(pointing, 3))
    here = scene.eef_pos()
    yield from m.follow_rotations(scene, [behind[0], behind[1], max(here[2], behind[2] + 0.05)], path, m.OPEN,
                                  turned=turned)
    yield from m.move(scene, behind, rot, m.OPEN, tol=0.015, gain=1.5, max_steps=40)
    yield from m.move(scene, grasp, rot, m.OPEN, tol=0.006, speed=0.5, max_steps=30)
    yield from m.hold(scene, rot, m.CLOSE, sk.CLOSE_STEPS)
    lift = max(0.0, _cavity_floor(scene, fixture, site) + FLOOR_CLEARANCE - box.lo[2])
    yield from m.move(scene, scene.eef_pos() + [0.0, 0.0, lift], rot, m.CLOSE, tol=0.006, speed=0.6, max_steps=25)
    if not (scene.gripper_touches(name) and scene.pos(name)[2] > centre[2] + 0.5 * lift):
        log.debug("insert %s: handle grasp missed (gap %.4f)", name, scene.gripper_gap())
        yield from m.hold(scene, rot, m.OPEN, sk.OPEN_STEPS)
        return False
    hand.held = name
    # slide in until the handle's end is inside the door's plane
    door_plane = _opening_plane(scene, fixture, opening)
    handle_end = float(scene.pos(name) @ opening) + along
    shift = -opening * (handle_end - door_plane + INSERT_CLEARANCE)
    region = scene.site_pos(site)
    across = np.array([-opening[1], opening[0], 0.0])
    shift += across * float((region - scene.pos(name)) @ across)
    target = scene.eef_pos() + shift
    log.debug("insert %s: slide by %s", name, np.round(shift, 3))
    yield from m.move(scene, target, rot, m.CLOSE, tol=0.008, speed=0.6, gain=1.5, max_steps=50)
    yield from m.hold(scene, rot, m.OPEN, sk.OPEN_STEPS)
    hand.held = None
    yield from m.move(scene, scene.eef_pos() + opening * 0.12, rot, m.OPEN, tol=0.02, gain=1.5, max_steps=25)
    log.debug("insert %s: now at %s", name, np.round(scene.pos(name), 3))
    return True


def _walls(scene, fixture: str):
    joint = door_joint(scene, fixture)
    door = scene.joint_part_boxes(joint) if joint else []
    return [b for name, b in scene.obstacle_boxes() if name == fixture and not any(_same(b, d) for d in door)]


def _cavity_floor(scene, fixture: str, site: str) -> float:
    centre = scene.site_pos(site)
    below = [b.hi[2] for b in _walls(scene, fixture) if b.hi[2] <= centre[2] and _covers(b, centre)]
    return max(below, default=centre[2] - scene.site_size(site)[2])


def _opening_plane(scene, fixture: str, opening: np.ndarray) -> float:
    """How far along ``opening`` the cavity ends: at the door's hinge, in whose plane the door
    closes, or else at the walls' faces on the opening side."""
    joint = door_joint(scene, fixture)
    if joint:
        return float(scene.joint_anchor(joint) @ opening)
    return float(max(max(c @ opening for c in (b.lo, b.hi)) for b in _walls(scene, fixture)))


def close_door(scene, fixture: str):
    """Swing the hinged door shut: the closed hand pushes its outer face along its arc."""
    joint = door_joint(scene, fixture)
    axis = np.asarray(scene.joint_axis(joint), dtype=float)
    hinge = scene.joint_anchor(joint)
    parts = scene.joint_part_boxes(joint)
    top = max(b.hi[2] for b in parts)
    z = 0.5 * (min(b.lo[2] for b in parts) + top)
    sign = 1.0 if axis[2] > 0 else -1.0  # closing raises q: the door turns by +dq about axis

    def angle_now() -> float:
        d = _door_dir(scene, joint, hinge)
        return float(np.arctan2(d[1], d[0]))

    def point(phi: float, offset: float) -> np.ndarray:
        d = np.array([np.cos(phi), np.sin(phi), 0.0])
        n = -np.cross([0.0, 0.0, sign], d)  # the outer face: against the way it turns shut
        p = hinge + d * DOOR_PUSH_RADIUS + n * offset
        return np.array([p[0], p[1], z])

    phi0 = angle_now()
    start = point(phi0 - sign * 0.25, 0.06)
    rot = m.down(m.hand_yaw(scene))
    here = scene.eef_pos()
    yield from m.move(scene, [start[0], start[1], max(here[2], top + 0.08)], rot, m.CLOSE, tol=0.02, gain=1.5, max_steps=40)
    yield from m.move(scene, start, rot, m.CLOSE, tol=0.015, gain=1.5, max_steps=30)
    for _ in range(70):
        if scene.joint(joint) > DOOR_CLOSED_Q:
            break
        phi = angle_now() + sign * DOOR_LEAD
        yield m.action(scene, point(phi, 0.02), rot, m.CLOSE, gain=1.5)
    log.debug("close %s: q %.3f", joint, scene.joint(joint))
    yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.0, 0.08]), rot, m.CLOSE, tol=0.03, max_steps=10)
    return scene.joint(joint) > DOOR_CLOSED_Q


def _door_dir(scene, joint: str, hinge) -> np.ndarray:
    parts = scene.joint_part_boxes(joint)
    far = max(parts, key=lambda b: float(np.linalg.norm(b.center[:2] - hinge[:2])))
    d = far.center[:2] - hinge[:2]
    return d / np.linalg.norm(d)
