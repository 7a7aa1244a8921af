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

Records with partial credit (``progress``, from the evaluator's watch of the goal's conjuncts)
add how far a failed episode got: ``failure_label`` reads "timeout, reached 1 of 2 goals".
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


def goals_text(record) -> str | None:
    """'reached 1 of 2 goals' for a failed episode with partial credit (held at the end, and the
    most held at once when that was more); None for a success or a record without it."""
    reached = record.goals_reached
    if record.succeeded or reached is None:
        return None
    held, total = reached
    most = round((record.progress_max or 0.0) * total)
    return f"reached {held} of {total} goals" + (f" ({most} at best)" if most > held else "")


def failure_label(record, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> str | None:
    """The failure mode with the goals a failed episode reached, e.g. 'timeout, reached 1 of 2 goals'."""
    mode = failure_mode(record, thresholds)
    goals = goals_text(record)
    return mode if mode is None or goals is None else f"{mode}, {goals}"


def partial_credit_line(records: list) -> str | None:
    """How many failed episodes reached some of their goal's conjuncts; None when no record has partial credit."""
    failed = [r for r in records if not r.succeeded and r.goals_reached is not None]
    if not failed:
        return None
    counts = Counter(r.goals_reached for r in failed if r.goals_reached[0] > 0)
    parts = ", ".join(f"{n} reached {held} of {total}" for (held, total), n in sorted(counts.items()))
    return (f"partial credit of {len(failed)} failed episodes with a watched goal: "
            + (parts if parts else "none reached any of its goal's conjuncts") + " (conjuncts held at the end)")
