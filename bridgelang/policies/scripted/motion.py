"""Low-level motion for the scripted policy: servo the hand to a pose, open or close.

Actions are OSC_POSE deltas: position in [-1, 1] scales to at most 5 cm a step; rotation is a
world-frame axis-angle scaled so 1 is 0.5 rad. Every generator here yields actions and returns
whether it reached its goal, so skills can be written as straight-line code with ``yield from``.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger("bridgelang.scripted")

OPEN, CLOSE = -1.0, 1.0
POS_SCALE = 0.05  # m per unit action
ROT_SCALE = 0.5  # rad per unit action

# The hand pointing straight down with its fingers closing along world y (LIBERO's start
# pose): the hand's x axis, along which the fingers close, is world y.
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FINGERTIP_BELOW_EEF = 0.012  # m: the fingertips reach this far below the eef site


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def axis_angle(r: np.ndarray) -> np.ndarray:
    """The rotation vector of a rotation matrix."""
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-6:
        return np.zeros(3)
    if np.pi - angle < 1e-4:  # near 180 degrees: read the axis off the diagonal
        axis = np.sqrt(np.maximum((np.diag(r) + 1) / 2, 0.0))
        k = int(np.argmax(axis))
        axis[(k + 1) % 3] *= np.sign(r[k, (k + 1) % 3]) or 1.0
        axis[(k + 2) % 3] *= np.sign(r[k, (k + 2) % 3]) or 1.0
        return angle * axis / np.linalg.norm(axis)
    vec = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return angle * vec / (2 * np.sin(angle))


def down(yaw: float = 0.0) -> np.ndarray:
    return rot_z(yaw) @ DOWN


def hand_yaw(scene) -> float:
    """The yaw of a pointing-down hand: ``eef_rotation = rot_z(yaw) @ DOWN``."""
    r = scene.eef_rotation() @ DOWN.T
    return float(np.arctan2(r[1, 0], r[0, 0]))


def wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def grasp_yaw(yaw: float) -> float:
    """A parallel gripper is symmetric under a half turn: use the equivalent yaw in
    [-pi/2, pi/2], around the start pose, where the wrist's last joint has room either way."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def action(scene, pos, rot: np.ndarray, grip: float, speed: float = 1.0, gain: float = 1.0) -> np.ndarray:
    d_pos = (np.asarray(pos) - scene.eef_pos()) * gain / POS_SCALE
    limit = max(speed, 1e-3)
    d_pos = np.clip(d_pos, -limit, limit)
    d_rot = np.clip(axis_angle(rot @ scene.eef_rotation().T) / ROT_SCALE, -1.0, 1.0)
    return np.concatenate([d_pos, d_rot, [grip]])


def eef_now(scene) -> np.ndarray:
    return scene.eef_rotation()


def rot_error(scene, rot: np.ndarray) -> float:
    return float(np.linalg.norm(axis_angle(rot @ scene.eef_rotation().T)))


HALF_TURN_BAND = 0.6  # rad: a turn this close to a half turn is as good as ambiguous
WRIST_MARGIN = 0.25  # rad kept from the wrist joint's limits when choosing a turn's direction
TURN_RATE = 0.07  # rad per step: about as fast as the arm turns the hand (measured 0.065)


def yaw_turn(scene, target_yaw: float) -> float:
    """The signed yaw change that reaches ``target_yaw`` without running the wrist joint into
    its limit. A half turn is ambiguous to the controller: asked for in one go it may take the
    way that stalls at the limit (the hand then drags the arm up and away, libero_goal t03)."""
    d = wrap(target_yaw - hand_yaw(scene))
    options = sorted((d, d - 2 * np.pi * np.sign(d)), key=abs)
    fits = [o for o in options if _wrist_has_room(scene, o)]
    return fits[0] if fits else options[0]


def _wrist_has_room(scene, turn: float) -> bool:
    """Whether a yaw change of ``turn`` keeps the wrist joint ``WRIST_MARGIN`` inside its limits
    (the joint turns against the hand's yaw: +yaw lowers the joint angle)."""
    angle, lo, hi = scene.wrist_joint()
    return lo + WRIST_MARGIN <= angle - turn <= hi - WRIST_MARGIN


def pinch_yaw(scene, yaw: float) -> float:
    """The yaw to pinch at, of the two a half turn apart (a parallel gripper closes the same
    either way). Usually ``grasp_yaw``'s, around the start pose. The other one when the hand is
    left turned round (a drawer pulled with the hand horizontal: turning half a turn back takes
    the arm ~50 steps), or when ``grasp_yaw``'s is nearly a half turn from the hand's yaw (-1.57
    after one can, +1.57 for the next, libero_10 t00): asked for in one go, a half turn may take
    the way that runs the wrist into its limit, and the arm thrashes."""
    yaw = grasp_yaw(yaw)
    now = hand_yaw(scene)
    if abs(now) <= np.pi / 2 + 0.2 and abs(wrap(yaw - now)) < np.pi - HALF_TURN_BAND:
        return yaw
    options = sorted((yaw, yaw + np.pi, yaw - np.pi), key=lambda y: abs(wrap(y - now)))
    fits = [y for y in options if _wrist_has_room(scene, wrap(y - now))]
    return float(fits[0] if fits else yaw)


def tilt_and_turn(scene, theta: float, tilt: float, target_yaw: float):
    """The path, t from 0 to 1, from the pointing-down hand to ``rot_z(theta) @ rot_x(tilt) @
    down(target_yaw - theta)``: the wrist's yaw turned the way ``yaw_turn`` says while the hand
    tilts about the horizontal axis ``rot_z(theta) @ x``; and the path's largest angle."""
    y0 = hand_yaw(scene)
    turn = yaw_turn(scene, target_yaw)

    def path(t: float) -> np.ndarray:
        return rot_z(theta) @ rot_x(t * tilt) @ rot_z(-theta) @ down(y0 + t * turn)

    return path, max(abs(turn), abs(tilt))


def follow_rotations(scene, pos, path, grip: float, turned: float):
    """Head for ``pos`` while the hand's goal moves along ``path(t)``, t from 0 to 1, at the rate
    the arm can turn: a goal never far ahead of the hand cannot be reached the wrong way round.
    ``turned`` is the path's largest angle (rad), which sets how many steps it takes."""
    steps = max(6, int(np.ceil(abs(turned) / TURN_RATE)))
    for k in range(1, steps + 1):
        yield action(scene, pos, path(k / steps), grip, gain=1.5)


def move(scene, pos, rot, grip, *, tol=0.01, rot_tol=0.08, speed=1.0, gain=1.0, max_steps=60):
    """Servo to ``pos``/``rot``; return True once within tolerance, False after ``max_steps``.

    Waypoints in free space use a loose ``tol`` and a higher ``gain``: the controller lags its
    goal, and every step spent converging on a waypoint is a step the episode cannot use.
    """
    pos = np.asarray(pos, dtype=float)
    for n in range(max_steps):
        if np.linalg.norm(pos - scene.eef_pos()) < tol and rot_error(scene, rot) < rot_tol:
            log.debug("  move to %s: %d steps", np.round(pos, 3), n)
            return True
        yield action(scene, pos, rot, grip, speed, gain)
    log.debug("  move to %s: gave up after %d steps at %s (rot err %.2f)", np.round(pos, 3), max_steps,
              np.round(scene.eef_pos(), 3), rot_error(scene, rot))
    return False


def hold(scene, rot, grip, steps: int):
    """Stay put while the gripper opens or closes."""
    pos = scene.eef_pos()
    for _ in range(steps):
        yield action(scene, pos, rot, grip)
