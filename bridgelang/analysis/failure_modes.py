"""Why an episode failed, read from its trajectory (the paper's Fig. 4).

The rollout keeps the end effector's positions and the policy's actions and stores a few
features of the episode's last ``TAIL_STEPS`` steps in the record (``trajectory``). The
labels are computed from those features with named thresholds, so the thresholds can be
changed and printed without replaying anything:

- ``frozen``: the end effector moved less than ``frozen_path_m`` over the tail;
- ``jitter``: the translation actions reverse direction often (``jitter_reversal_rate``) while
  the net displacement is a small part of the path (``jitter_net_ratio``), typically after a
  failed grasp;
- ``timeout``: moving but unfinished;
- ``refused``: the policy declined the instruction before or while acting;
- ``error``: the episode ended in an error.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

import numpy as np

TAIL_STEPS = 50  # the window the features describe: the last 50 policy steps (2.5 s at 20 Hz)
FAILURE_MODES = ("frozen", "jitter", "timeout", "refused", "error")


@dataclass(frozen=True)
class Thresholds:
    frozen_path_m: float = 0.01  # < 1 cm of end-effector travel over the tail
    jitter_reversal_rate: float = 0.3  # >= 30% of consecutive translation actions reverse
    jitter_net_ratio: float = 0.25  # net displacement < 25% of the path travelled

    def as_record(self) -> dict:
        return {**asdict(self), "tail_steps": TAIL_STEPS}


DEFAULT_THRESHOLDS = Thresholds()


def trajectory_features(eef_positions, actions, tail: int = TAIL_STEPS) -> dict:
    """Features of the last ``tail`` steps: path length, net displacement, how often the
    translation action reverses, gripper open/close toggles; plus the whole path's length."""
    pos = np.asarray(eef_positions, dtype=np.float64).reshape(-1, 3)
    act = np.asarray(actions, dtype=np.float64).reshape(len(actions), -1) if len(actions) else np.zeros((0, 7))
    tail_pos, tail_act = pos[-(tail + 1):], act[-tail:]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1) if len(pos) > 1 else np.zeros(0)
    tail_steps = np.linalg.norm(np.diff(tail_pos, axis=0), axis=1) if len(tail_pos) > 1 else np.zeros(0)
    return {
        "window": tail,
        "steps_seen": int(len(act)),
        "path_m": round(float(steps.sum()), 4),
        "tail_path_m": round(float(tail_steps.sum()), 4),
        "tail_net_m": round(float(np.linalg.norm(tail_pos[-1] - tail_pos[0])) if len(tail_pos) > 1 else 0.0, 4),
        "tail_reversal_rate": round(_reversal_rate(tail_act[:, :3]) if len(tail_act) else 0.0, 4),
        "tail_gripper_toggles": int(_toggles(tail_act[:, -1])) if len(tail_act) else 0,
    }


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


def failure_mode(record, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> str | None:
    """The failed episode's mode, or None for a success."""
    if record.is_error:
        return "error"
    if record.is_refused:
        return "refused"
    if record.succeeded:
        return None
    feats = record.trajectory
    if not feats:
        return "timeout"  # a record from before trajectories were kept: unfinished is all we know
    if feats["tail_path_m"] < thresholds.frozen_path_m:
        return "frozen"
    path = max(feats["tail_path_m"], 1e-9)
    if feats["tail_reversal_rate"] >= thresholds.jitter_reversal_rate and feats["tail_net_m"] / path < thresholds.jitter_net_ratio:
        return "jitter"
    return "timeout"


def failure_counts(records: list, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> Counter:
    return Counter(m for m in (failure_mode(r, thresholds) for r in records) if m is not None)


def failure_line(records: list, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> str:
    counts = failure_counts(records, thresholds)
    failed = sum(counts.values())
    parts = ", ".join(f"{m} {counts.get(m, 0)}" for m in FAILURE_MODES)
    t = thresholds
    return (f"failure modes of {failed} failed episodes: {parts} (last {TAIL_STEPS} steps; frozen < {t.frozen_path_m} m "
            f"travel; jitter >= {t.jitter_reversal_rate:.0%} reversals with net < {t.jitter_net_ratio:.0%} of path)")
