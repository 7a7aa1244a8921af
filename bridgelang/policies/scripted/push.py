"""Push a flat object (a plate) to a region of the table: lift it by the rim, set it down.

Sliding the plate needs the hand between the plate and whatever is next to it, and in
libero_goal that is the cabinet's drawer handles (0/5 in the probe); dragging it with the
fingertips inside the rim rides over the rim's slope. The plate is light and the task is
judged by where it ends, so this reference policy pinches the rim, carries it clear of what
is on the way and sets it down at the spot of the target region with the most room. Pinched
at one edge the plate hangs tilted, and let go it falls flat about its low edge: the aim
allows for that.
"""

from __future__ import annotations

import logging

import numpy as np

from bridgelang.grounding.phrases import ground_object, region_site
from bridgelang.grounding.places import SIDE_DIRECTIONS
from bridgelang.policies.scripted import skills as sk

log = logging.getLogger("bridgelang.scripted")

GOAL_MARGIN = 0.012  # m: the object's centre stays this far inside the region's edge
SPOT_GRID = 0.005  # m between the candidate spots tried inside the region
REL_WORDS = {"front_of": "front", "behind": "back", "right_of": "right", "left_of": "left"}
BESIDE_PATCH = 0.04  # m half-size of "beside X" when no region site names it


class PushError(ValueError):
    """No target for the phrase."""


def push_goal(scene, relation: str, phrase: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-size) of where the object should end: a region site named by the phrase
    ("the front of the stove" -> ``main_table_stove_front_region``), else a patch beside it."""
    word = REL_WORDS.get(relation, "")
    site = region_site(scene, f"{word} {phrase}".strip())
    if site is not None:
        return scene.site_pos(site)[:2], scene.site_size(site)[:2]
    if relation not in SIDE_DIRECTIONS:
        raise PushError(f"push {relation!r} {phrase!r}: expected one of {', '.join(SIDE_DIRECTIONS)}")
    box = scene.box(ground_object(scene, phrase))
    d = SIDE_DIRECTIONS[relation][:2]
    edge = box.center[:2] + d * (box.size[:2] / 2)
    return edge + d * (BESIDE_PATCH + 0.06), np.array([BESIDE_PATCH, BESIDE_PATCH])


def roomiest_spot(centre, half, radius: float, obstacles) -> np.ndarray:
    """The point of the patch whose disc of ``radius`` is furthest from every obstacle box."""
    inner = np.maximum(np.asarray(half) - GOAL_MARGIN, 0.0)
    xs = centre[0] + np.arange(-inner[0], inner[0] + 1e-9, SPOT_GRID)
    ys = centre[1] + np.arange(-inner[1], inner[1] + 1e-9, SPOT_GRID)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    room = np.full(gx.shape, 1.0)
    for box in obstacles:
        dx = np.maximum(np.maximum(box.lo[0] - gx, gx - box.hi[0]), 0.0)
        dy = np.maximum(np.maximum(box.lo[1] - gy, gy - box.hi[1]), 0.0)
        room = np.minimum(room, np.hypot(dx, dy) - radius)
    # enough room anywhere: stay near the centre; otherwise take the most room there is
    score = np.minimum(room, 0.02) - 0.1 * np.hypot(gx - centre[0], gy - centre[1])
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return np.array([gx[i, j], gy[i, j]])


def push(scene, hand, name: str, relation: str, phrase: str):
    """Move ``name`` into the target; returns True when its centre ends inside the region."""
    goal_c, goal_half = push_goal(scene, relation, phrase)
    box = scene.box(name)
    radius = float(max(box.size[0], box.size[1]) / 2)
    obstacles = [b for other, b in scene.obstacle_boxes(exclude=(name,))
                 if b.hi[2] > box.lo[2] + 0.005 and not (other in scene.fixtures and "table" in scene.category(other))]
    spot = roomiest_spot(goal_c, goal_half, radius, obstacles)
    log.debug("push %s to %s (region %s +- %s)", name, np.round(spot, 3), np.round(goal_c, 3), np.round(goal_half, 3))
    if hand.held != name and not (yield from sk.pick(scene, hand, name)):
        return False
    yield from sk.place(scene, hand, spot - tilt_shift(scene, name, radius), float(box.lo[2]))
    return bool(np.all(np.abs(scene.pos(name)[:2] - goal_c) <= goal_half))


def tilt_shift(scene, name: str, radius: float) -> np.ndarray:
    """Where a plate hanging from one rim point lands, relative to where its centre hangs now.

    Tilted by theta its centre hangs ``radius*cos(theta)`` from the grip; falling flat about
    the low edge puts it ``radius`` from where the grip was: ``radius*(1-cos(theta))`` further
    towards the grip.
    """
    towards_grip = scene.eef_pos()[:2] - scene.pos(name)[:2]
    d = float(np.linalg.norm(towards_grip))
    if d < 1e-3 or d > radius:
        return np.zeros(2)
    return towards_grip / d * (radius - d)
