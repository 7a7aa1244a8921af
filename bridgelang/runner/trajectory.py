"""What identifies an episode's trajectory, and the features of its tail that failure modes read.

The episode loop keeps the end effector's positions and every action it sent; from them come
the record's ``trajectory_hash`` (every action and the final simulator state: two plays of a
case are the same episode exactly when it is equal) and its ``trajectory`` features
(``core.record.TrajectoryFeatures``; ``analysis.failure_modes`` labels them).
"""

from __future__ import annotations

import hashlib

import numpy as np

from bridgelang.core.record import TAIL_STEPS, TrajectoryFeatures


def trajectory_features(eef_positions, actions, tail: int = TAIL_STEPS) -> TrajectoryFeatures:
    """Features of the last ``tail`` steps: path length, net displacement, how often the
    translation action reverses, gripper open/close toggles; plus the whole path's length."""
    pos = np.asarray(eef_positions, dtype=np.float64).reshape(-1, 3)
    act = np.asarray(actions, dtype=np.float64).reshape(len(actions), -1) if len(actions) else np.zeros((0, 7))
    tail_pos, tail_act = pos[-(tail + 1):], act[-tail:]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1) if len(pos) > 1 else np.zeros(0)
    tail_steps = np.linalg.norm(np.diff(tail_pos, axis=0), axis=1) if len(tail_pos) > 1 else np.zeros(0)
    return TrajectoryFeatures(
        window=tail,
        steps_seen=int(len(act)),
        path_m=round(float(steps.sum()), 4),
        tail_path_m=round(float(tail_steps.sum()), 4),
        tail_net_m=round(float(np.linalg.norm(tail_pos[-1] - tail_pos[0])) if len(tail_pos) > 1 else 0.0, 4),
        tail_reversal_rate=round(_reversal_rate(tail_act[:, :3]) if len(tail_act) else 0.0, 4),
        tail_gripper_toggles=int(_toggles(tail_act[:, -1])) if len(tail_act) else 0,
    )


def _reversal_rate(translations: np.ndarray) -> float:
    """Share of consecutive non-zero translation commands that point against each other."""
    moving = translations[np.linalg.norm(translations, axis=1) > 1e-6]
    if len(moving) < 2:
        return 0.0
    dots = np.einsum("ij,ij->i", moving[1:], moving[:-1])
    return float(np.mean(dots < 0))


def _toggles(gripper: np.ndarray) -> int:
    signs = np.sign(gripper[np.abs(gripper) > 1e-6])
    return int(np.sum(signs[1:] != signs[:-1])) if len(signs) > 1 else 0




def trajectory_hash(actions: list, final_state_digest: bytes) -> str:
    """Identifies what happened: every action sent and the simulator state it ended in."""
    h = hashlib.sha256()
    for a in actions:
        h.update(np.asarray(a, dtype=np.float64).tobytes())
    h.update(final_state_digest)
    return h.hexdigest()[:20]
