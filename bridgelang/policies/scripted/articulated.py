"""Skills on articulated fixtures: drawers (slide joints) and the stove knob (a hinge).

Drawers of LIBERO's cabinets slide out toward world +y; the handle is the part of the drawer
body that reaches furthest forward. It is grasped with the hand horizontal (pointing -y,
fingers closing along z) and pulled. Closing pushes the drawer front back with a closed hand.
The stove knob is pinched across its bar and turned by ramping the wrist's yaw.
"""

from __future__ import annotations

import logging

import numpy as np

from bridgelang.policies.scripted import motion as m

log = logging.getLogger("bridgelang.scripted")

# Hand horizontal, pointing world -y, fingers closing along world z: the hand pointing down
# with yaw pi, pitched a quarter turn about world x. The arm reaches the handles comfortably in
# this pose, and a pure pitch brings it back to pointing down (``BACK_DOWN``) afterwards.
BACK_DOWN = m.down(np.pi)
FACING_MINUS_Y = m.rot_x(-np.pi / 2) @ BACK_DOWN
DRAWER_OPEN_Q = -0.145  # LIBERO's Open is q < -0.14
DRAWER_PULL = 0.19  # m pulled: a little past the travel, the hand slips along the handle
KNOB_ON_Q = 0.6  # TurnOn is q >= 0.5
YAW_RATE = 0.16  # rad of wrist yaw asked for per step while turning (action 0.32)


def drawer_joint(scene, fixture: str, level: str) -> str:
    joint = f"{fixture}_{level}_level"
    if not scene.has_joint(joint):
        raise ValueError(f"{fixture} has no {level} drawer (no joint {joint!r})")
    return joint


def handle_box(scene, joint: str):
    return max(scene.joint_part_boxes(joint), key=lambda b: b.hi[1])


def open_drawer(scene, fixture: str, level: str):
    joint = drawer_joint(scene, fixture, level)
    for _attempt in range(2):
        if scene.joint(joint) < DRAWER_OPEN_Q:
            return True
        h = handle_box(scene, joint).center
        rot = FACING_MINUS_Y
        here = scene.eef_pos()
        yield from m.move(scene, [here[0], h[1] + 0.14, max(here[2], h[2] + 0.08)], rot, m.OPEN, tol=0.03, gain=1.5, max_steps=40)
        yield from m.move(scene, [h[0], h[1] + 0.12, h[2]], rot, m.OPEN, tol=0.015, gain=1.5, max_steps=40)
        yield from m.move(scene, [h[0], h[1] + 0.005, h[2]], rot, m.OPEN, tol=0.008, speed=0.5, max_steps=30)
        yield from m.hold(scene, rot, m.CLOSE, 10)
        pull = [h[0], h[1] + DRAWER_PULL, h[2]]
        for _ in range(50):  # pull until the drawer reads open, not until the hand arrives
            if scene.joint(joint) < DRAWER_OPEN_Q - 0.01:
                break
            yield m.action(scene, pull, rot, m.CLOSE, speed=0.35)
        yield from m.hold(scene, rot, m.OPEN, 6)
        out = scene.eef_pos()
        yield from m.move(scene, [out[0], out[1] + 0.06, out[2]], rot, m.OPEN, tol=0.03, max_steps=10)
        # turn the hand back down in free space, above the drawer, before anything else
        yield from m.move(scene, [out[0], out[1] + 0.06, out[2] + 0.12], BACK_DOWN, m.OPEN, tol=0.03, rot_tol=0.15, max_steps=25)
        log.debug("open %s: q %.3f", joint, scene.joint(joint))
    return scene.joint(joint) < DRAWER_OPEN_Q


def close_drawer(scene, fixture: str, level: str):
    joint = drawer_joint(scene, fixture, level)
    rot = m.down(np.pi / 2)  # fingers across x: the closed hand is a wide paddle
    for _attempt in range(2):
        if scene.joint(joint) > 0.0:
            return True
        front = handle_box(scene, joint)
        h = front.center
        here = scene.eef_pos()
        yield from m.move(scene, [h[0], front.hi[1] + 0.05, max(here[2], h[2] + 0.12)], rot, m.CLOSE, tol=0.02, gain=1.5, max_steps=40)
        yield from m.move(scene, [h[0], front.hi[1] + 0.05, h[2] + 0.01], rot, m.CLOSE, tol=0.01, max_steps=30)
        closed_y = front.hi[1] + 0.05 + scene.joint(joint) - 0.02
        yield from m.move(scene, [h[0], closed_y, h[2] + 0.01], rot, m.CLOSE, tol=0.008, speed=0.4, max_steps=40)
        yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.06, 0.08]), rot, m.CLOSE, tol=0.03, max_steps=15)
        log.debug("close %s: q %.3f", joint, scene.joint(joint))
    return scene.joint(joint) > 0.0


def knob_joint(scene, fixture: str) -> str:
    joint = f"{fixture}_button"
    if not scene.has_joint(joint):
        raise ValueError(f"{fixture} has no knob (no joint {joint!r})")
    return joint


def turn_knob(scene, fixture: str, on: bool = True):
    joint = knob_joint(scene, fixture)
    parts = scene.joint_part_boxes(joint)
    top = max(b.hi[2] for b in parts)
    bar = [b for b in parts if b.hi[2] > top - 0.02]  # the raised bar, not the flat dial
    lo = np.min([b.lo for b in bar], axis=0)
    hi = np.max([b.hi for b in bar], axis=0)
    centre = (lo + hi) / 2
    across = np.array([0.0, 1.0, 0.0]) if hi[0] - lo[0] > hi[1] - lo[1] else np.array([1.0, 0.0, 0.0])
    yaw = m.grasp_yaw(float(np.arctan2(-across[0], across[1])))
    grasp = np.array([centre[0], centre[1], top - 0.012])
    for _attempt in range(2):
        done = (scene.joint(joint) >= KNOB_ON_Q) if on else (scene.joint(joint) <= 0.05)
        if done:
            return True
        here = scene.eef_pos()
        yield from m.move(scene, [here[0], here[1], max(here[2], top + 0.10)], m.down(yaw), m.OPEN, tol=0.03, max_steps=20)
        yield from m.move(scene, grasp + [0, 0, 0.08], m.down(yaw), m.OPEN, tol=0.015, gain=1.5, max_steps=50)
        yield from m.move(scene, grasp, m.down(yaw), m.OPEN, tol=0.006, speed=0.5, max_steps=25)
        yield from m.hold(scene, m.down(yaw), m.CLOSE, 8)
        yield from _twist(scene, joint, grasp, yaw, on)
        yield from m.hold(scene, m.eef_now(scene), m.OPEN, 5)
        yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.0, 0.08]), m.eef_now(scene), m.OPEN, tol=0.03, max_steps=10)
        log.debug("knob %s: q %.3f", joint, scene.joint(joint))
    return scene.joint(joint) >= KNOB_ON_Q if on else scene.joint(joint) <= 0.05


def _twist(scene, joint: str, grasp, yaw: float, on: bool):
    """Ramp the wrist yaw, reversing once if the knob turns the wrong way."""
    direction, start = 1.0, scene.joint(joint)
    for step in range(30):
        q = scene.joint(joint)
        if (on and q >= KNOB_ON_Q + 0.2) or (not on and q <= 0.02):
            return
        if step == 6 and ((q - start) * (1 if on else -1)) < 0.02:
            direction = -direction
        yaw += direction * YAW_RATE
        yield m.action(scene, grasp, m.down(yaw), m.CLOSE)
