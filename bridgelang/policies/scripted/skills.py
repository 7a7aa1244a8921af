"""Skills as generators of actions: pick, place and the articulated ones.

Each skill reads the live scene every step, yields 7-D actions and returns True when its
own check says it worked. ``Hand`` carries what one skill leaves for the next (what is held).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

# a grasp holds by the same test the oracle's subgoal predicates read (a bowl wall's finger gap is ~0.0035)
from bridgelang.grounding.predicates import MIN_HELD_GAP, MIN_LIFT
from bridgelang.policies.scripted import motion as m
from bridgelang.policies.scripted.grasps import plan_grasp

APPROACH_HEIGHT = 0.10  # m above the grasp point before descending
LIFT_HEIGHT = 0.12  # m lifted after a grasp
HAND_CLEARANCE = 0.03  # m: the empty hand's fingertips pass this far above obstacles
CARRY_MARGIN = 0.06  # m: a carried object's bottom clears every obstacle on the way by this
RELEASE_GAP = 0.015  # m: an object is let go this far above the surface under it
GRASP_TRIES = 3
RETREAT, RETREAT_INSIDE = 0.06, 0.12  # m risen after letting go on a surface / into a container
CLOSE_STEPS = 10  # the fingers need about this many steps to close on an object
OPEN_STEPS = 6
log = logging.getLogger("bridgelang.scripted")


@dataclass
class Hand:
    held: str | None = None
    yaw: float = 0.0


def rot_for(yaw: float) -> np.ndarray:
    return m.down(yaw)


def pick(scene, hand: Hand, name: str, lift: float = LIFT_HEIGHT):
    for attempt in range(GRASP_TRIES):
        grasp = plan_grasp(scene, name, attempt)
        yaw = m.pinch_yaw(scene, grasp.yaw)
        rot = rot_for(yaw)
        start_z = scene.pos(name)[2]
        above = grasp.pos + np.array([0.0, 0.0, APPROACH_HEIGHT])
        travel = max(above[2], hand_travel_height(scene, scene.eef_pos(), above))
        yield from _turn_if_half(scene, yaw, _over(scene.eef_pos(), max(scene.eef_pos()[2], travel)))
        if scene.eef_pos()[2] < travel - 0.03:  # rise before travelling sideways
            yield from m.move(scene, _over(scene.eef_pos(), travel), rot, m.OPEN, tol=0.03, gain=1.5, max_steps=20)
        if travel > above[2] + 0.03:  # something tall on the way: cross above it, then descend
            yield from m.move(scene, _over(above, travel), rot, m.OPEN, tol=0.03, gain=1.5, max_steps=50)
        yield from m.move(scene, above, rot, m.OPEN, tol=0.015, gain=1.5, max_steps=50)
        # a flat box (butter, 1.7 cm) leaves the fingertips only millimetres to pinch: stopping
        # the usual 8 mm short of the grasp point closes them over it (libero_10 t01)
        tol = min(0.008, 0.25 * float(scene.box(name).size[2]))
        reached = yield from m.move(scene, grasp.pos, rot, m.OPEN, tol=tol, speed=0.6, max_steps=25)
        log.debug("descend to %s reached=%s eef %s", np.round(grasp.pos, 3), reached, np.round(scene.eef_pos(), 3))
        yield from m.hold(scene, rot, m.CLOSE, CLOSE_STEPS)
        up = scene.eef_pos() + np.array([0.0, 0.0, lift])
        yield from m.move(scene, up, rot, m.CLOSE, tol=min(0.03, lift / 3), speed=0.7, gain=1.5, max_steps=25)
        ok = holding(scene, name, start_z)
        log.debug("pick %s try %d: %s grasp at %s yaw %.2f -> gap %.4f lifted %.3f touch %s", name, attempt,
                  grasp.kind, np.round(grasp.pos, 3), yaw, scene.gripper_gap(), scene.pos(name)[2] - start_z,
                  scene.gripper_touches(name))
        if ok:
            hand.held, hand.yaw = name, yaw
            return True
        yield from m.hold(scene, rot, m.OPEN, OPEN_STEPS)
    return False


def _turn_if_half(scene, yaw: float, pos):
    """A turn of nearly half a turn, asked for in one go, may go the way that runs the wrist
    into its limit and the arm thrashes (libero_10 t00: the wrist at 2.86 of 2.9 after one can,
    a half turn for the next): turn the way the wrist has room for, at the arm's pace."""
    now = m.hand_yaw(scene)
    if abs(m.wrap(yaw - now)) < np.pi - m.HALF_TURN_BAND:
        return
    turn = m.yaw_turn(scene, yaw)
    yield from m.follow_rotations(scene, pos, lambda t: m.down(now + t * turn), m.OPEN, turned=turn)


def _over(xy, z: float) -> np.ndarray:
    return np.array([xy[0], xy[1], z])


def holding(scene, name: str, start_z: float) -> bool:
    return (
        scene.gripper_gap() > MIN_HELD_GAP
        and scene.pos(name)[2] > start_z + MIN_LIFT
        and scene.gripper_touches(name)
    )


def hand_travel_height(scene, start, end) -> float:
    """Lowest eef height at which the empty hand's fingertips clear everything on the way."""
    top = 0.0
    for _, box in scene.obstacle_boxes():
        if _segment_hits_box(np.asarray(start[:2]), np.asarray(end[:2]), box, pad=0.06):
            top = max(top, box.hi[2])
    return top + HAND_CLEARANCE + m.FINGERTIP_BELOW_EEF


def carry_height(scene, name: str, xy_from, xy_to) -> float:
    """Lowest hand height at which the held object's bottom clears everything on the way."""
    below = scene.eef_pos()[2] - scene.box(name).lo[2]
    top = 0.0
    a, b = np.asarray(xy_from[:2]), np.asarray(xy_to[:2])
    for _, box in scene.obstacle_boxes(exclude=(name,)):
        if _segment_hits_box(a, b, box, pad=0.08):
            top = max(top, box.hi[2])
    return top + CARRY_MARGIN + below


def _segment_hits_box(a, b, box, pad: float) -> bool:
    for t in np.linspace(0.0, 1.0, 12):
        p = a + t * (b - a)
        if box.lo[0] - pad <= p[0] <= box.hi[0] + pad and box.lo[1] - pad <= p[1] <= box.hi[1] + pad:
            return True
    return False


def place(scene, hand: Hand, target_xy, surface_z: float, *, inside: bool = False, release_gap=RELEASE_GAP,
          descent_speed: float = 0.5):
    """Carry the held object over ``target_xy`` and set it down on ``surface_z``."""
    name = hand.held
    rot = rot_for(hand.yaw)
    offset = scene.pos(name)[:2] - scene.eef_pos()[:2]  # where the object hangs from the hand
    goal_xy = np.asarray(target_xy[:2]) - offset
    here = scene.eef_pos()
    z = max(carry_height(scene, name, here, goal_xy), here[2])
    if z > here[2] + 0.03:
        yield from m.move(scene, _over(here, z), rot, m.CLOSE, tol=0.03, gain=1.5, max_steps=30)
    yield from m.move(scene, _over(goal_xy, z), rot, m.CLOSE, tol=0.015, gain=1.5, max_steps=60)
    below = scene.eef_pos()[2] - scene.box(name).lo[2]
    release_z = surface_z + release_gap + below
    yield from m.move(scene, _over(goal_xy, release_z), rot, m.CLOSE, tol=0.01, speed=descent_speed, max_steps=40)
    log.debug("place %s at %s surface %.3f: object now %s", name, np.round(target_xy, 3), surface_z,
              np.round(scene.pos(name), 3))
    yield from m.hold(scene, rot, m.OPEN, OPEN_STEPS)
    hand.held = None
    # rise clear of a container's rim before going anywhere, or the hand drags it along
    up = RETREAT_INSIDE if inside else RETREAT
    yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.0, up]), rot, m.OPEN, tol=0.03, max_steps=15)
    return True
