"""The stall rule: the hand has made no progress over the last N steps.

Progress is read from proprioception alone (what every policy's observation carries): over a
window of ``window`` observations the hand is stalled when no position in it is ``distance``
or more from the window's first, no orientation turned ``angle`` or more from the first, and
no finger joint moved ``gripper`` or more. Rotation and the fingers count so that turning a
knob, or closing on an object, is progress. Pure arithmetic on the trace: deterministic.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StallRule:
    window: int = 20  # steps
    distance: float = 0.01  # m
    angle: float = 0.05  # rad
    gripper: float = 0.002  # m of finger-joint travel

    def __post_init__(self):
        if self.window < 2:
            raise ValueError(f"stall window must be at least 2 steps, got {self.window}")
        for name in ("distance", "angle", "gripper"):
            if getattr(self, name) <= 0:
                raise ValueError(f"stall {name} must be > 0, got {getattr(self, name)}")

    def stalled(self, positions, quats=None, grippers=None) -> bool:
        """Whether the last ``window`` samples of a trace show no progress (False while the
        trace is shorter than the window)."""
        if len(positions) < self.window:
            return False
        pos = np.asarray(list(positions)[-self.window:], dtype=float)
        if np.max(np.linalg.norm(pos - pos[0], axis=1)) >= self.distance:
            return False
        if quats is not None and len(quats) >= self.window:
            q = np.asarray(list(quats)[-self.window:], dtype=float)
            if np.max(rotation_angles(q[0], q)) >= self.angle:
                return False
        if grippers is not None and len(grippers) >= self.window:
            g = np.asarray(list(grippers)[-self.window:], dtype=float)
            if np.max(np.abs(g - g[0])) >= self.gripper:
                return False
        return True


def rotation_angles(q0, qs) -> np.ndarray:
    """The angle of the rotation from unit quaternion ``q0`` to each of ``qs`` (any one order
    of components, the same for both), in radians."""
    q0 = np.asarray(q0, dtype=float) / max(np.linalg.norm(q0), 1e-12)
    qs = np.asarray(qs, dtype=float)
    qs = qs / np.maximum(np.linalg.norm(qs, axis=1, keepdims=True), 1e-12)
    return 2.0 * np.arccos(np.clip(np.abs(qs @ q0), 0.0, 1.0))


class StallWatch:
    """The hand's trace since the current subgoal began, window-long, and the rule on it."""

    def __init__(self, rule: StallRule):
        self.rule = rule
        self.positions: deque = deque(maxlen=rule.window)
        self.quats: deque = deque(maxlen=rule.window)
        self.grippers: deque = deque(maxlen=rule.window)

    def add(self, pos, quat=None, gripper=None) -> None:
        self.positions.append(np.asarray(pos, dtype=float))
        if quat is not None:
            self.quats.append(np.asarray(quat, dtype=float))
        if gripper is not None:
            self.grippers.append(np.asarray(gripper, dtype=float))

    def stalled(self) -> bool:
        return self.rule.stalled(self.positions, self.quats or None, self.grippers or None)

    def clear(self) -> None:
        self.positions.clear()
        self.quats.clear()
        self.grippers.clear()
