"""Skills on articulated fixtures: drawers (slide joints) and the stove knob (a hinge).

Drawers of LIBERO's cabinets slide out along a horizontal axis; the handle is the part of the
drawer body that reaches furthest out. It is grasped with the hand horizontal (pointing into
the cabinet, fingers closing along z) and pulled; the wrist's half turn into that pose is made
at the arm's pace, the way the wrist joint has room for. Closing pushes the handle back with
the closed hand tilted half-way into the cabinet. The stove knob is pinched across its bar and
turned by ramping the wrist's yaw.
"""

from __future__ import annotations

import logging

import numpy as np

from bridgelang.grounding.places import open_direction
from bridgelang.policies.scripted import motion as m
from bridgelang.policies.scripted.grasps import yaw_closing_along

log = logging.getLogger("bridgelang.scripted")

# Hand horizontal, pointing world -y, fingers closing along world z: the hand pointing down
# with yaw pi, pitched a quarter turn about world x. The arm reaches the handles comfortably in
# this pose, and a pure pitch brings it back to pointing down (``BACK_DOWN``) afterwards.
HANDLE_YAW = np.pi  # of the pointing-down hand, before the pitch
BACK_DOWN = m.down(HANDLE_YAW)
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
    out = open_direction(scene, joint)
    return max(scene.joint_part_boxes(joint), key=lambda b: float(b.center @ out))


def facing(out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(hand horizontal pointing against ``out``, the pointing-down pose a pitch away)."""
    turn = m.rot_z(yaw_closing_along(out))  # +y -> out
    return turn @ FACING_MINUS_Y, turn @ BACK_DOWN


def turn_to_face(scene, out: np.ndarray, pos):
    """Turn the pointing-down hand to ``facing(out)`` while heading for ``pos``: the wrist's half
    turn the way its joint has room for, and the pitch to horizontal, both at once. Asked for
    in one go, the half turn is ambiguous, and the way that runs the wrist into its limit drags
    the arm up and away (libero_goal t03, after the bowl was moved aside)."""
    theta = yaw_closing_along(out)  # rot_z(theta) takes +y to out
    path, turned = m.tilt_and_turn(scene, theta, -np.pi / 2, theta + HANDLE_YAW)
    yield from m.follow_rotations(scene, pos, path, m.OPEN, turned=turned)


def open_drawer(scene, fixture: str, level: str):
    joint = drawer_joint(scene, fixture, level)
    out = open_direction(scene, joint)
    rot, back_down = facing(out)
    for _attempt in range(2):
        if scene.joint(joint) < DRAWER_OPEN_Q:
            return True
        h = handle_box(scene, joint).center
        here = scene.eef_pos()
        start = h + out * 0.14
        yield from turn_to_face(scene, out, [start[0], start[1], max(here[2], h[2] + 0.08)])
        yield from m.move(scene, [start[0], start[1], max(here[2], h[2] + 0.08)], rot, m.OPEN, tol=0.03, gain=1.5, max_steps=40)
        yield from m.move(scene, h + out * 0.12, rot, m.OPEN, tol=0.015, gain=1.5, max_steps=40)
        yield from m.move(scene, h + out * 0.005, rot, m.OPEN, tol=0.012, speed=0.7, max_steps=25)
        yield from m.hold(scene, rot, m.CLOSE, 10)
        pull = h + out * DRAWER_PULL
        for _ in range(50):  # pull until the drawer reads open, not until the hand arrives
            if scene.joint(joint) < DRAWER_OPEN_Q - 0.01:
                break
            yield m.action(scene, pull, rot, m.CLOSE, speed=1.0)
        yield from m.hold(scene, rot, m.OPEN, 6)
        # back off the handle and up, pitching the hand down in free space above the drawer
        away = scene.eef_pos() + out * 0.06 + np.array([0.0, 0.0, 0.12])
        yield from m.move(scene, away, back_down, m.OPEN, tol=0.03, rot_tol=0.15, gain=1.5, max_steps=12)
        log.debug("open %s: q %.3f", joint, scene.joint(joint))
    return scene.joint(joint) < DRAWER_OPEN_Q


PUSH_ROLL = np.pi / 2  # fingers closing across the push: the hand's thin side leads
PUSH_TILT = np.pi / 4  # pointing half-way between down and into the cabinet


def pushing_pose(out: np.ndarray) -> tuple[np.ndarray, float]:
    """(the hand tilted from pointing down to pointing half into the cabinet, against ``out``,
    fingers closing across it; the yaw of the pointing-down hand it is a tilt away from)."""
    theta = yaw_closing_along(-out)  # rot_z(theta) takes +y to -out
    return m.rot_z(theta) @ m.rot_x(PUSH_TILT) @ m.down(PUSH_ROLL), theta + PUSH_ROLL


def close_drawer(scene, fixture: str, level: str):
    """Push the drawer shut with the closed hand tilted into the cabinet, fingertips on the handle.

    A hand pointing down cannot push a low drawer all the way: at the end of the push its
    wrist would be inside the cabinet, above the drawer (libero_10 t03 stalled halfway that
    way, 0/5). Pointing straight into the cabinet, the wrist's far end hits whatever stands
    behind the hand (libero_10 t03's wine rack). Tilted half-way, the wrist stays in front of
    the cabinet and above the table: 10/10 at init states 0-9.
    """
    joint = drawer_joint(scene, fixture, level)
    out = open_direction(scene, joint)
    rot, yaw = pushing_pose(out)
    theta = yaw - PUSH_ROLL
    for _attempt in range(2):
        if scene.joint(joint) > 0.0:
            return True
        handle = handle_box(scene, joint)
        face = handle.center + out * (float(handle.size @ np.abs(out)) / 2)  # the handle's outer face
        ready = face + out * (m.FINGERTIP_BELOW_EEF + 0.03)
        here = scene.eef_pos()
        path, turned = m.tilt_and_turn(scene, theta, PUSH_TILT, yaw)
        above = [ready[0], ready[1], max(here[2], ready[2] + 0.12)]
        yield from m.follow_rotations(scene, above, path, m.CLOSE, turned=turned)
        yield from m.move(scene, above, rot, m.CLOSE, tol=0.02, gain=1.5, max_steps=20)
        yield from m.move(scene, ready, rot, m.CLOSE, tol=0.01, gain=1.5, max_steps=30)
        shut = face - out * (-scene.joint(joint) + 0.03) - out * m.FINGERTIP_BELOW_EEF
        for _ in range(40):  # a full-scale goal: the push force grows with the goal error
            if scene.joint(joint) > 0.0:
                break
            yield m.action(scene, shut, rot, m.CLOSE, speed=1.0, gain=2.0)
        yield from m.move(scene, scene.eef_pos() + out * 0.08, rot, m.CLOSE, tol=0.03, max_steps=15)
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
        twisted = yield from _twist(scene, joint, grasp, yaw, on)
        yield from m.hold(scene, m.eef_now(scene), m.OPEN, 5)
        yield from m.move(scene, scene.eef_pos() + np.array([0.0, 0.0, 0.08]), m.eef_now(scene), m.OPEN, tol=0.03, max_steps=10)
        yield from _unwind(scene, twisted, yaw)
        log.debug("knob %s: q %.3f", joint, scene.joint(joint))
    return scene.joint(joint) >= KNOB_ON_Q if on else scene.joint(joint) <= 0.05


def _twist(scene, joint: str, grasp, yaw: float, on: bool):
    """Ramp the wrist yaw, reversing once if the knob turns the wrong way; return the hand's
    actual yaw, unwrapped (it can be more than a half turn from where it started)."""
    direction, start = 1.0, scene.joint(joint)
    actual = yaw
    for step in range(30):
        q = scene.joint(joint)
        if (on and q >= KNOB_ON_Q + 0.2) or (not on and q <= 0.02):
            break
        if step == 6 and ((q - start) * (1 if on else -1)) < 0.02:
            direction = -direction
        yaw += direction * YAW_RATE
        yield m.action(scene, grasp, m.down(yaw), m.CLOSE)
        actual += m.wrap(m.hand_yaw(scene) - actual)
    return actual


def _unwind(scene, actual: float, home: float, rate: float = 0.3):
    """Turn the wrist back the way it came: asked for in one go, the shortest rotation to the
    next grasp can run the last wrist joint into its limit and stall the arm (libero_10 t02)."""
    pos = scene.eef_pos()
    while abs(actual - home) > rate:
        actual -= rate * np.sign(actual - home)
        yield m.action(scene, pos, m.down(actual), m.OPEN)
    yield from m.move(scene, pos, m.down(home), m.OPEN, tol=0.03, max_steps=10)
