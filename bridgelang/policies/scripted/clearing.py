"""Clear a drawer's path: move what stands where the drawer will slide out before opening it.

In libero_goal task 3 the bowl stands just in front of the top drawer; opened, the drawer
hangs over the bowl and no grasp of the rim fits under it (2/50 at init states 0-49). The
reference policy does what a person would: it first moves the object aside to the nearest
free spot of the table, then opens the drawer.
"""

from __future__ import annotations

import logging

import numpy as np

from bridgelang.envs.scene import Box
from bridgelang.policies.scripted import motion as m
from bridgelang.policies.scripted import skills as sk
from bridgelang.policies.scripted.grasps import FINGER_REACH
from bridgelang.policies.scripted.push import roomiest_spot

log = logging.getLogger("bridgelang.scripted")

SWEEP_TRAVEL = 0.20  # m: how far out a drawer's body reaches when open (its joint range ~0.16)
SWEEP_MARGIN = 0.02  # m kept between the open drawer and a moved object
SHIFT_LIFT = 0.04  # m: a short move aside is carried low and let go from there: it only has to stand
SEARCH_HALF = 0.16  # m: the free spot is sought within this of where the object stands


def sweep_box(scene, joint: str, out: np.ndarray) -> Box:
    """The space the drawer's body passes through as it opens, from the table up."""
    parts = scene.joint_part_boxes(joint)
    lo = np.min([b.lo for b in parts], axis=0)
    hi = np.max([b.hi for b in parts], axis=0)
    shift = out * SWEEP_TRAVEL
    lo, hi = np.minimum(lo, lo + shift), np.maximum(hi, hi + shift)
    return Box(np.array([lo[0], lo[1], 0.0]), hi)


def in_the_way(scene, joint: str, out: np.ndarray) -> list[str]:
    """Movable objects standing under or in the drawer's path, outside the cabinet."""
    sweep = sweep_box(scene, joint, out)
    blockers = []
    for name in scene.objects:
        box = scene.box(name)
        overlaps = all(box.lo[k] < sweep.hi[k] + SWEEP_MARGIN and box.hi[k] > sweep.lo[k] - SWEEP_MARGIN for k in (0, 1))
        if overlaps and box.lo[2] < sweep.hi[2]:
            blockers.append(name)
    return blockers


def free_spot(scene, name: str, keep_out: Box) -> np.ndarray:
    box = scene.box(name)
    # room for the open fingers on every side: it is picked up again once the drawer is open
    radius = float(max(box.size[0], box.size[1]) / 2) + FINGER_REACH
    obstacles = [b for other, b in scene.obstacle_boxes(exclude=(name,))
                 if b.hi[2] > box.lo[2] + 0.005 and "table" not in scene.category(other)]
    centre = box.center[:2]
    return roomiest_spot(centre, np.array([SEARCH_HALF, SEARCH_HALF]), radius, [*obstacles, keep_out])


def clear_drawer_path(scene, hand, joint: str, out: np.ndarray, needed: set[str]):
    """Move the objects that the program handles later out from under the drawer's path (an
    object it leaves alone can stay there); returns the names moved."""
    moved = []
    for name in in_the_way(scene, joint, out):
        if name not in needed:
            continue
        spot = free_spot(scene, name, sweep_box(scene, joint, out))
        log.debug("clear %s out of %s's way: %s -> %s", name, joint, np.round(scene.pos(name)[:2], 3), np.round(spot, 3))
        if hand.held != name and not (yield from sk.pick(scene, hand, name, lift=SHIFT_LIFT)):
            continue
        yield from shift(scene, hand, spot)
        moved.append(name)
    return moved


def shift(scene, hand, spot):
    """Carry the held object straight across to ``spot`` at the height it was lifted to and let
    go: the spot is free and near, so the careful carry over every obstacle is not needed."""
    rot = sk.rot_for(hand.yaw)
    goal = np.asarray(spot) - (scene.pos(hand.held)[:2] - scene.eef_pos()[:2])
    yield from m.move(scene, [goal[0], goal[1], scene.eef_pos()[2]], rot, m.CLOSE, tol=0.01, gain=1.5, max_steps=30)
    yield from m.hold(scene, rot, m.OPEN, sk.OPEN_STEPS)
    hand.held = None
    yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.0, sk.RETREAT]), rot, m.OPEN, tol=0.03, max_steps=10)
