"""What a policy sees at one step: the images, the proprioceptive state, the instruction.

The proprioceptive state is what OpenVLA's and openpi's LIBERO clients take from robosuite:
end-effector position and orientation and the two gripper finger joints. The privileged scene
(object poses, boxes, joints) is attached only for a policy whose ``PolicyInfo.privileged`` is
set; nothing else in an observation carries an object's pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Observation:
    instruction: str
    eef_pos: np.ndarray  # (3,) world frame, metres
    eef_quat: np.ndarray  # (4,) x, y, z, w (robosuite's order)
    gripper_qpos: np.ndarray  # (2,) finger joints
    images: dict[str, np.ndarray] = field(default_factory=dict)  # camera -> HxWx3 uint8, upright
    scene: object | None = None  # the privileged SceneView, for privileged policies only

    def state(self) -> np.ndarray:
        """openpi's 8-D LIBERO state: position, axis-angle orientation, gripper joints."""
        return np.concatenate([self.eef_pos, quat_to_axis_angle(self.eef_quat), self.gripper_qpos]).astype(np.float64)


def quat_to_axis_angle(quat_xyzw) -> np.ndarray:
    """robosuite's ``quat2axisangle``: (x, y, z, w) -> rotation vector, angle in [0, pi]·axis."""
    q = np.asarray(quat_xyzw, dtype=np.float64).copy()
    q[3] = np.clip(q[3], -1.0, 1.0)
    den = np.sqrt(1.0 - q[3] * q[3])
    if np.isclose(den, 0.0):
        return np.zeros(3)
    return q[:3] * 2.0 * np.arccos(q[3]) / den
