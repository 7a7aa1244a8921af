"""The sequential test's error rates and costs by simulation, and the fixed design's exact power.

A simulated comparison is paired arms over ``TASKS`` tasks played round robin (the stratified
order): task j's pairs are a fix with probability ``qf_j`` and a break with ``qb_j``, concordant
otherwise. The null draws each comparison's mean discordance uniformly in a realistic range and
lets tasks differ (``qf_j = qb_j = d_j / 2``, ``d_j`` uniform on [0, 2d]): the rule must hold
its false-positive rate whatever the discordance, and H0 here is per case, as the test assumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import binom

from bridgelang.analysis.sequential import DIFFERS, NO_DIFFERENCE, Design, Streams
from bridgelang.analysis.stats import Rate

TASKS = 40  # 4 suites x 10 tasks, as the committed runs
NULL_DISCORDANCE = (0.05, 0.30)


@dataclass(frozen=True)
class Outcome:
    """What a batch of simulated comparisons decided."""

    differs: Rate  # decided "differs" (either direction)
    right_direction: Rate  # decided "differs" in the planted direction (B better)
    no_difference: Rate
    mean_pairs: float


def play(design: Design, qf: np.ndarray, qb: np.ndarray, seed: int, caps=None) -> Streams:
    """qf, qb: (sims, tasks) per-task fix and break probabilities; pair t is of task t % tasks."""
    sims, tasks = qf.shape
    rng = np.random.default_rng(seed)
    streams = Streams(design, sims, caps)
    for t in range(int(streams.caps.max())):
        if not streams.running.any():
            break
        u, j = rng.random(sims), t % tasks
        fix, brk = u < qf[:, j], (u >= qf[:, j]) & (u < qf[:, j] + qb[:, j])
        streams.update(brk, fix)  # a succeeded only in a break, b only in a fix; concordant: equal
    return streams


def summarise(streams: Streams) -> Outcome:
    sims = len(streams.state)
    verdicts, directions = streams.verdicts(), streams.directions()
    differs = sum(v == DIFFERS for v in verdicts)
    right = sum(d == "B better" for d in directions)
    same = sum(v == NO_DIFFERENCE for v in verdicts)
    return Outcome(Rate(differs, sims), Rate(right, sims), Rate(same, sims), float(streams.n.mean()))


def null_comparisons(design: Design, sims: int, seed: int, discordance=NULL_DISCORDANCE) -> Outcome:
    """``sims`` comparisons with no difference on any case, each capped at design.max_pairs."""
    rng = np.random.default_rng(seed)
    mean = rng.uniform(*discordance, size=(sims, 1))
    d = np.minimum(rng.uniform(0, 2, size=(sims, TASKS)) * mean, 1.0)
    return summarise(play(design, d / 2, d / 2, seed + 1))


def split(effect: float, discordance: float) -> tuple[float, float]:
    """(fix, break) probabilities per pair for p_B - p_A = effect at the given discordance."""
    if not 0 <= abs(effect) <= discordance <= 1:
        raise ValueError(f"discordance must be at least |effect| ({abs(effect):g}) and at most 1, got {discordance:g}")
    return (discordance + effect) / 2, (discordance - effect) / 2


def planted(design: Design, effect: float, discordance: float, sims: int, seed: int) -> Outcome:
    """``sims`` comparisons where B is better by ``effect`` at ``discordance``, same on every task."""
    qf, qb = split(effect, discordance)
    return summarise(play(design, np.full((sims, 1), qf), np.full((sims, 1), qb), seed))


def fixed_power(n: int, qf: float, qb: float, alpha: float) -> float:
    """Exact power of the two-sided exact McNemar test at level alpha with n pairs."""
    d = np.arange(n + 1)
    reject_below = _lower_critical(n, alpha)  # reject when min(F, B) <= k[D]
    theta = qf / (qf + qb) if qf + qb else 0.5
    k = reject_below[d]
    tail = np.where(k >= 0, binom.cdf(k, d, theta) + binom.sf(d - k - 1, d, theta), 0.0)
    tail = np.where(k >= 0, np.minimum(tail, 1.0), 0.0)
    # both tails overlap only when 2k >= d, which the alpha < 1 critical values never reach
    return float((binom.pmf(d, n, qf + qb) * tail).sum())


def _lower_critical(n: int, alpha: float) -> np.ndarray:
    """k[D]: the largest k with 2 * P(Bin(D, 1/2) <= k) <= alpha (-1: none), D = 0..n."""
    d = np.arange(n + 1)
    k = binom.ppf(alpha / 2, d, 0.5).astype(np.int64)
    k = np.where(2 * binom.cdf(k, d, 0.5) <= alpha, k, k - 1)
    return k


def fixed_pairs(qf: float, qb: float, alpha: float, power: float, limit: int = 20000) -> int | None:
    """The fewest pairs at which the exact McNemar test reaches ``power`` (None: above limit).
    Exact tests' power saw-tooths in n; this is the first n that reaches it."""
    if qf == qb:
        return None
    n = 8
    while n <= limit and fixed_power(n, qf, qb, alpha) < power:
        n = int(n * 1.25) + 1  # coarse doubling-ish climb, then a linear search back
    if n > limit:
        return None
    lo = max(8, int((n - 1) / 1.25) - 1)
    return next(m for m in range(lo, n + 1) if fixed_power(m, qf, qb, alpha) >= power)
