"""Checking what a model sent back before it reaches the simulator, and OpenVLA's gripper map.

Every action a policy client hands the env is exactly 7 finite numbers; anything else (a
server's ``"error"`` string, NaN, another shape) raises ``BadAction`` naming what came back,
which ends that episode as an error with the reason while the run goes on.
"""

from __future__ import annotations

import numpy as np

ACTION_DIM = 7  # OSC_POSE deltas (x, y, z, rx, ry, rz) and the gripper


class BadAction(RuntimeError):
    """A server answered something that is not a 7-D finite action."""


def check_action(value, source: str) -> np.ndarray:
    if isinstance(value, str):
        raise BadAction(f"{source} answered {value[:200]!r} instead of an action (see the server's log)")
    try:
        action = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BadAction(f"{source} answered {type(value).__name__} {str(value)[:200]!r}, expected {ACTION_DIM} numbers") from None
    if action.shape != (ACTION_DIM,):
        raise BadAction(f"{source} answered an action of shape {action.shape}, expected ({ACTION_DIM},)")
    if not np.all(np.isfinite(action)):
        raise BadAction(f"{source} answered a non-finite action {action.tolist()}")
    return action


def check_chunk(value, source: str, min_len: int) -> np.ndarray:
    """An action chunk (openpi): (T, 7) finite numbers, T >= ``min_len``."""
    try:
        chunk = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BadAction(f"{source} answered {type(value).__name__} {str(value)[:200]!r}, expected a (T, {ACTION_DIM}) chunk") from None
    if chunk.ndim != 2 or chunk.shape[1] != ACTION_DIM:
        raise BadAction(f"{source} answered an action chunk of shape {chunk.shape}, expected (T, {ACTION_DIM})")
    if chunk.shape[0] < min_len:
        raise BadAction(f"{source} answered {chunk.shape[0]} actions, fewer than the {min_len} steps between replans")
    if not np.all(np.isfinite(chunk)):
        raise BadAction(f"{source} answered a chunk with non-finite values")
    return chunk


def openvla_gripper_to_env(action: np.ndarray) -> np.ndarray:
    """OpenVLA's ``normalize_gripper_action(binarize=True)`` then ``invert_gripper_action``: the
    model's gripper in [0, 1] (1 = open, as its RLDS data) -> [-1, 1] -> its sign -> negated
    (robosuite: -1 = open). Exactly 0.5 maps to 0, as np.sign does in OpenVLA's code."""
    out = np.array(action, dtype=np.float64)
    out[-1] = -np.sign(2.0 * out[-1] - 1.0)
    return out
