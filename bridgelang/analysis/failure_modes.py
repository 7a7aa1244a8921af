"""Why an episode failed, read from its trajectory (the paper's Fig. 4).

The rollout keeps the end effector's positions and the policy's actions and stores a few
features of the episode's last ``TAIL_STEPS`` steps in the record (``trajectory``, a
``core.record.TrajectoryFeatures``; ``runner.trajectory`` computes them). The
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

from bridgelang.core.record import TAIL_STEPS

FAILURE_MODES = ("frozen", "jitter", "timeout", "refused", "error")


@dataclass(frozen=True)
class Thresholds:
    frozen_path_m: float = 0.01  # < 1 cm of end-effector travel over the tail
    jitter_reversal_rate: float = 0.3  # >= 30% of consecutive translation actions reverse
    jitter_net_ratio: float = 0.25  # net displacement < 25% of the path travelled

    def as_record(self) -> dict:
        return {**asdict(self), "tail_steps": TAIL_STEPS}


DEFAULT_THRESHOLDS = Thresholds()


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
    if feats.tail_path_m < thresholds.frozen_path_m:
        return "frozen"
    path = max(feats.tail_path_m, 1e-9)
    if feats.tail_reversal_rate >= thresholds.jitter_reversal_rate and feats.tail_net_m / path < thresholds.jitter_net_ratio:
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
