"""Where and how to grasp an object, from its shape in the privileged scene.

Bowls, mugs and ramekins are pinched at the rim wall; everything else is taken top-down
across its narrower side. A rim grasp picks the side with the most free space around the
fingers, so a cabinet wall or a neighbouring bowl does not block the hand.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from bridgelang.policies.scripted.motion import FINGERTIP_BELOW_EEF, rot_z

log = logging.getLogger("bridgelang.scripted")
RIM_KINDS = ("bowl", "mug", "ramekin", "cup", "plate")
RIM_WALL_INSET = 0.008  # m: from the outer edge to the middle of a bowl's wall
RIM_DEPTH = 0.018  # m: how far below the rim top the fingers pinch
TOP_DEPTH = 0.03  # m: how far below a box's top the fingers pinch
FLOOR_CLEARANCE = 0.004  # m: fingertips stay this far above the surface underneath
FINGER_REACH = 0.055  # m: half the span the open hand needs around the grasp point
FINGER_HALF_SPAN = 0.07  # m: the open fingers' outer faces, from the eef along the closing direction
FINGER_HALF_WIDTH = 0.013
PALM_HALF_SPAN = 0.105
PALM_HALF_WIDTH = 0.035
PALM_ABOVE_EEF = 0.024  # m: the palm's underside above the eef site
YAW_TRIES = (0.0, 0.35, -0.35, 0.6, -0.6)  # rad off the narrow axis: still a firm pinch
MAX_PINCH = 0.07  # m: the widest cross-section the open fingers close on reliably


@dataclass(frozen=True)
class Grasp:
    pos: np.ndarray  # eef target
    yaw: float  # 0 closes the fingers along world y
    kind: str  # "rim" or "top"


def yaw_closing_along(direction: np.ndarray) -> float:
    return float(np.arctan2(-direction[0], direction[1]))


def is_rim_object(category: str) -> bool:
    return any(k in category for k in RIM_KINDS)


def plan_grasp(scene, name: str, attempt: int = 0) -> Grasp:
    """The grasp to try; a retry (``attempt`` > 0) moves on to the next-best rim side."""
    if is_rim_object(scene.category(name)):
        return rim_grasp(scene, name, attempt)
    return top_grasp(scene, name)


def top_grasp(scene, name: str) -> Grasp:
    """Top-down across the narrower side, slid along the longer side away from neighbours.

    In LIBERO's cluttered scenes the open hand, landing on a tall neighbour, knocks a flat box
    away; among a few points along the box the one whose footprint is clearest wins.
    """
    world, local, rot = scene.box(name), scene.local_box(name), scene.rotation(name)
    axis = 0 if local.size[0] <= local.size[1] else 1
    closing = _flat(rot[:, axis])
    along = np.array([-closing[1], closing[0], 0.0])
    height = world.size[2]
    z = max(world.hi[2] - min(TOP_DEPTH, 0.5 * height), world.lo[2] + FINGERTIP_BELOW_EEF + FLOOR_CLEARANCE)
    centre = np.array([world.center[0], world.center[1], z])
    slack = max(0.0, 0.5 * local.size[1 - axis] - 0.015)  # keep the fingers on the object
    narrow, wide = local.size[axis], local.size[1 - axis]
    obstacles = scene.obstacle_boxes(exclude=(name,))
    options = []
    for turn in YAW_TRIES:
        width = narrow / max(np.cos(turn), 1e-6)
        if turn and (width > min(MAX_PINCH, wide)):
            continue
        closing_t = rot_z(turn) @ closing
        for shift in (0.0, 0.015, -0.015, 0.03, -0.03):
            if abs(shift) > slack:
                continue
            point = centre + along * shift
            blocked = hand_blocked(obstacles, point, closing_t)
            options.append((round(blocked, 6), abs(turn) + abs(shift), point, closing_t))
    _, _, point, closing = min(options, key=lambda o: (o[0], o[1]))
    return Grasp(point, yaw_closing_along(closing), "top")


def _flat(v: np.ndarray) -> np.ndarray:
    flat = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(flat)
    return flat / n if n > 1e-6 else np.array([0.0, 1.0, 0.0])


def rim_points(scene, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """(rim point, outward radial direction) on four sides, in world coordinates.

    Taken in the body frame so a tilted bowl is pinched where its rim really is. The side
    that reaches furthest (a mug's handle) is left out.
    """
    local, rot, origin = scene.local_box(name), scene.rotation(name), scene.pos(name)
    reach = {(0, 1): local.hi[0], (0, -1): -local.lo[0], (1, 1): local.hi[1], (1, -1): -local.lo[1]}
    radius = min(reach.values())
    handle = max(reach, key=reach.get) if max(reach.values()) > radius + 0.015 else None
    out = []
    for (axis, sign), _ in reach.items():
        if (axis, sign) == handle:
            continue
        p = np.zeros(3)
        p[axis] = sign * (radius - RIM_WALL_INSET)
        p[2] = local.hi[2]
        radial = rot[:, axis] * sign
        radial[2] = 0.0
        out.append((origin + rot @ p, radial / max(np.linalg.norm(radial), 1e-9)))
    return out


def clearance(obstacles, point: np.ndarray, z_low: float) -> float:
    """Free distance in xy from ``point`` to the nearest obstacle that reaches above ``z_low``."""
    best = 1.0
    for _, box in obstacles:
        if box.hi[2] < z_low:
            continue
        dx = max(box.lo[0] - point[0], 0.0, point[0] - box.hi[0])
        dy = max(box.lo[1] - point[1], 0.0, point[1] - box.hi[1])
        best = min(best, float(np.hypot(dx, dy)))
    return best


def _overlap(obstacles, centre_xy, along, half_along, half_across, z_from) -> float:
    across = np.array([-along[1], along[0]])
    corners = [centre_xy + a * along[:2] * half_along + b * across * half_across for a in (-1, 1) for b in (-1, 1)]
    lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
    total = 0.0
    for _, box in obstacles:
        if box.hi[2] <= z_from:
            continue
        w = min(hi[0], box.hi[0]) - max(lo[0], box.lo[0])
        h = min(hi[1], box.hi[1]) - max(lo[1], box.lo[1])
        if w > 0 and h > 0:
            total += w * h
    return total


def hand_blocked(obstacles, eef: np.ndarray, closing: np.ndarray, z_tip: float | None = None) -> float:
    """How much of the hand, with its eef at ``eef``, overlaps obstacles (m^2, 0 = clear).

    Two layers, measured on the Panda hand here: the open fingers (+-7 cm along the closing
    direction, +-1.3 cm across, from the fingertips up) and the palm above them (+-10.5 cm by
    +-3.5 cm, from 2.4 cm above the eef site up).
    """
    z_tip = eef[2] - FINGERTIP_BELOW_EEF if z_tip is None else z_tip
    fingers = _overlap(obstacles, eef[:2], closing, FINGER_HALF_SPAN, FINGER_HALF_WIDTH, z_tip)
    palm = _overlap(obstacles, eef[:2], closing, PALM_HALF_SPAN, PALM_HALF_WIDTH, eef[2] + PALM_ABOVE_EEF)
    return fingers + palm


def rim_grasp(scene, name: str, attempt: int = 0) -> Grasp:
    obstacles = scene.obstacle_boxes(exclude=(name,))
    options = []
    for point, radial in rim_points(scene, name):
        z = point[2] - RIM_DEPTH
        blocked = hand_blocked(obstacles, np.array([point[0], point[1], z]), radial)
        side_room = clearance(obstacles, point + radial * FINGER_REACH, z)
        reach = float(np.linalg.norm(point[:2] - scene.robot_base_pos()[:2]))
        # never descend onto something; then prefer room behind the outer finger, the rim's
        # high side (a tilted bowl is pinched where it is highest) and the side nearer the
        # robot, where the arm tracks its goal best
        score = -1000.0 * blocked + 0.5 * min(side_room, 0.06) + 0.5 * point[2] - 0.05 * reach
        options.append((score, point, radial))
    options.sort(key=lambda o: o[0], reverse=True)
    log.debug("rim options for %s: %s", name, [(round(o[0], 3), np.round(o[1], 3).tolist()) for o in options])
    _, point, radial = options[attempt % len(options)]
    pos = point.copy()
    # a plate's rim is lower than the pinch depth: the fingertips stop just above the table
    pos[2] = max(pos[2] - RIM_DEPTH, scene.box(name).lo[2] + FINGERTIP_BELOW_EEF + FLOOR_CLEARANCE)
    return Grasp(pos, yaw_closing_along(radial), "rim")
