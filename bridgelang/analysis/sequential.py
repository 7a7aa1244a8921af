"""A sequential paired test: does arm B differ from arm A on identical cases, and after how many pairs?

Paired binary outcomes carry information only in the discordant pairs: a *fix* (A failed, B
succeeded) or a *break* (A succeeded, B failed). The rule watches pairs one at a time and stops
with one of three decisions:

- **differs** (with the direction): H0 "B's success rate equals A's on every case" is rejected.
  The evidence is the beta-binomial mixture likelihood ratio of the discordant pairs,
  ``E = 2^D * B(a + F, a + B) / B(a, a)`` (F fixes, B breaks, D = F + B, Beta(a, a) prior on the
  share of fixes): under H0 each discordant pair is a fix with probability 1/2 whatever the
  case's discordance, so E is a nonnegative martingale with mean 1 and, by Ville's inequality,
  ``P(E ever reaches 1/alpha) <= alpha`` at any stopping time (Robbins' mixture martingale;
  Ramdas, Grunwald, Vovk, Shafer, "Game-theoretic statistics and safe anytime-valid inference",
  2023). The design is truncated at ``max_pairs`` (the fixed design's n): if it gets there
  undecided it takes one final look, "|F - B| >= t(D)", where t(D) is computed exactly (a walk
  of D fair coin flips, absorbed where E crossed) so that the whole procedure's false-positive
  rate given D is at most alpha. That final look gives back most of the fixed exact McNemar
  test's power, as STEP does with its truncated boundary (Snyder et al., "STEP: sequential
  testing for efficient policy comparison", RSS 2025).
- **no difference above delta**: "|p_B - p_A| >= delta" is rejected by two one-sided betting
  e-processes on X = b - a in {-1, 0, 1} (Waudby-Smith and Ramdas, "Estimating means of bounded
  random variables by betting", 2024): ``W+ = prod(1 + l_i (delta - X_i))`` is a nonnegative
  supermartingale when E[X] >= delta, and ``W- = prod(1 + l_i (X_i + delta))`` when
  E[X] <= -delta; bets ``l_i`` are predictable (from past pairs only). Both reaching 1/alpha
  rejects the union at level alpha (intersection-union: the truth lies in one half). This
  guarantee assumes the pairs' mean difference is the same throughout, which the stratified
  order (every task once per round) approximates.
- **undecided**: the cap was reached with neither (or, before the cap, "needs more pairs").

The state is vectorised (``Streams``: many comparisons at once) so that simulation runs the very
rule the command line and a bench plugin use (``SequentialPairedTest.update(a, b)``).
"""

from __future__ import annotations

import functools
import math
import random
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.special import betaln

DIFFERS, NO_DIFFERENCE, UNDECIDED = "differs", "no difference", "undecided"
_RUNNING, _DIFFERS, _NO_DIFFERENCE, _UNDECIDED = 0, 1, 2, 3  # Streams.state codes
_VERDICTS = {_RUNNING: UNDECIDED, _DIFFERS: DIFFERS, _NO_DIFFERENCE: NO_DIFFERENCE, _UNDECIDED: UNDECIDED}
PRIOR = 1.0  # Beta(1, 1): the uniform (Laplace) mixture over the share of fixes
BET_CAP = 0.8  # a bet never risks more than 80% of the wealth on one pair (a fix or break against it)


@dataclass(frozen=True)
class Design:
    alpha: float = 0.05  # false-positive rate of "differs"; also the error of "no difference"
    effect: float = 0.10  # delta: "no difference above delta" in success rate (absolute)
    max_pairs: int = 400  # the cap: the fixed design's number of pairs

    def __post_init__(self):
        if not (isinstance(self.alpha, (int, float)) and 0 < self.alpha < 1):
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha!r}")
        if not (isinstance(self.effect, (int, float)) and 0 < self.effect < 1):
            raise ValueError(f"effect must be in (0, 1) (a difference in success rate), got {self.effect!r}")
        if not (isinstance(self.max_pairs, int) and self.max_pairs >= 1):
            raise ValueError(f"max_pairs must be a positive integer, got {self.max_pairs!r}")


def log_e_value(fixes, breaks, prior: float = PRIOR):
    """log of the beta-binomial mixture likelihood ratio against "each discordant pair is a fair coin"."""
    fixes, breaks = np.asarray(fixes, dtype=float), np.asarray(breaks, dtype=float)
    return (fixes + breaks) * math.log(2) + betaln(prior + fixes, prior + breaks) - betaln(prior, prior)


@functools.lru_cache(maxsize=16)
def final_thresholds(alpha: float, discordant: int, prior: float = PRIOR) -> np.ndarray:
    """t[D] for D = 0..discordant: the final look rejects when |F - B| >= t[D].

    Under H0 the fixes among D discordant pairs are a walk of fair coin flips; the walk is
    absorbed where the interim e-value crossed 1/alpha. t[D] is the smallest threshold whose
    tail of the walks still alive, plus the absorbed mass, stays within alpha: exact, so the
    truncated procedure's false-positive rate is at most alpha given any D (hence overall)."""
    bound = math.log(1 / alpha)
    t = np.empty(discordant + 1, dtype=np.int64)
    alive, absorbed = np.array([1.0]), 0.0
    for d in range(discordant + 1):
        if d:
            alive = 0.5 * np.concatenate([alive, [0.0]]) + 0.5 * np.concatenate([[0.0], alive])
            fixes = np.arange(d + 1)
            crossed = log_e_value(fixes, d - fixes, prior) >= bound
            absorbed += alive[crossed].sum()
            alive[crossed] = 0.0
        t[d] = _smallest_threshold(alive, d, alpha - absorbed)
    return t


def _smallest_threshold(alive: np.ndarray, d: int, budget: float) -> int:
    gap = np.abs(2 * np.arange(d + 1) - d)  # |F - B| for F = 0..d
    mass = np.bincount(gap, weights=alive, minlength=d + 1)
    tail = np.cumsum(mass[::-1])[::-1]  # tail[g] = P(|F - B| >= g, alive)
    ok = np.nonzero(tail <= budget + 1e-12)[0]
    return int(ok[0]) if ok.size else d + 1  # d + 1: never rejects


class Streams:
    """Many comparisons under one design, fed one pair each per ``update`` (vectorised)."""

    def __init__(self, design: Design, count: int = 1, caps=None):
        self.design = design
        self.caps = np.full(count, design.max_pairs) if caps is None else np.asarray(caps, dtype=np.int64)
        self.thresholds = final_thresholds(design.alpha, int(self.caps.max()))
        self.n, self.fixes, self.breaks = (np.zeros(count, dtype=np.int64) for _ in range(3))
        self.log_up, self.log_down = np.zeros(count), np.zeros(count)
        self.state = np.full(count, _RUNNING)

    @property
    def running(self) -> np.ndarray:
        return self.state == _RUNNING

    def update(self, a, b) -> None:
        """One pair for every running stream: a, b are the two arms' successes (bool arrays)."""
        live = self.running
        x = np.asarray(b, dtype=np.int64) - np.asarray(a, dtype=np.int64)
        up, down = self._bets()  # from the past pairs only: predictable
        delta = self.design.effect
        self.log_up = np.where(live, self.log_up + np.log1p(up * (delta - x)), self.log_up)
        self.log_down = np.where(live, self.log_down + np.log1p(down * (x + delta)), self.log_down)
        self.n += live
        self.fixes += live & (x == 1)
        self.breaks += live & (x == -1)
        bound = math.log(1 / self.design.alpha)
        differs = live & (log_e_value(self.fixes, self.breaks) >= bound)
        same = live & ~differs & (np.minimum(self.log_up, self.log_down) >= bound)
        self.state = np.where(differs, _DIFFERS, np.where(same, _NO_DIFFERENCE, self.state))
        self.finish(self.running & (self.n >= self.caps))

    def finish(self, which=None) -> None:
        """The final look for running streams (at the cap, or when a stream's cases run out)."""
        which = self.running if which is None else which
        gap = np.abs(self.fixes - self.breaks)
        final = gap >= self.thresholds[np.minimum(self.fixes + self.breaks, len(self.thresholds) - 1)]
        self.state = np.where(which, np.where(final, _DIFFERS, _UNDECIDED), self.state)

    def _bets(self) -> tuple[np.ndarray, np.ndarray]:
        """Kelly-style bets mean(Y) / mean(Y^2) on Y = delta - X (against E[X] >= delta) and
        Y = X + delta (against E[X] <= -delta), with one pseudo-pair X = 0 so the first bet is
        defined; capped so a pair against the bet keeps at least 1 - BET_CAP of the wealth."""
        delta, seen = self.design.effect, self.n + 1.0
        mean, square = (self.fixes - self.breaks) / seen, (self.fixes + self.breaks) / seen
        cap = BET_CAP / (1 - delta)
        up = np.clip((delta - mean) / (delta**2 - 2 * delta * mean + square), 0, cap)
        down = np.clip((delta + mean) / (delta**2 + 2 * delta * mean + square), 0, cap)
        return up, down

    def verdicts(self) -> list[str]:
        return [_VERDICTS[int(s)] for s in self.state]

    def directions(self) -> list[str | None]:
        return [_direction(int(f), int(b)) if s == _DIFFERS else None
                for s, f, b in zip(self.state, self.fixes, self.breaks)]


def _direction(fixes: int, breaks: int) -> str:
    return "B better" if fixes > breaks else "B worse"


@dataclass(frozen=True)
class Decision:
    verdict: str  # DIFFERS, NO_DIFFERENCE or UNDECIDED
    direction: str | None  # "B better" / "B worse" when it differs
    pairs: int  # pairs seen when it stopped (or so far)
    fixes: int
    breaks: int
    stopped: bool  # False: needs more pairs
    effect: float

    @property
    def label(self) -> str:
        """'differs (B worse)', 'no difference above 0.1' or 'undecided': the summary's words."""
        if self.verdict == DIFFERS:
            return f"differs ({self.direction})"
        return f"no difference above {self.effect:g}" if self.verdict == NO_DIFFERENCE else UNDECIDED

    def text(self) -> str:
        when = f"stopped after {self.pairs} pairs" if self.stopped else f"needs more pairs ({self.pairs} so far)"
        return f"{self.label}: {when} ({self.fixes} fixes, {self.breaks} breaks)"


class SequentialPairedTest:
    """One comparison, one pair at a time: what a bench plugin feeds as episodes finish."""

    def __init__(self, design: Design):
        self._streams = Streams(design)

    def update(self, a_success: bool, b_success: bool) -> Decision:
        if not self._streams.running[0]:
            raise ValueError("the test has already stopped: its decision is final")
        self._streams.update(np.array([bool(a_success)]), np.array([bool(b_success)]))
        return self.decision

    def finish(self) -> Decision:
        """No more pairs (fewer cases than the cap): take the final look now."""
        if self._streams.running[0]:
            self._streams.finish()
        return self.decision

    @property
    def decision(self) -> Decision:
        s = self._streams
        return Decision(s.verdicts()[0], s.directions()[0], int(s.n[0]), int(s.fixes[0]), int(s.breaks[0]),
                        not bool(s.running[0]), s.design.effect)


def stratified_order(keys, seed: int) -> list:
    """The cases in a fixed random order stratified over tasks: the (suite, task) groups in a
    seeded order, each group shuffled, then round robin (one case of every task per round), so
    the pairs seen early stand for every task rather than the first suite's."""
    groups = defaultdict(list)
    for key in sorted(keys):
        groups[(key[0], key[1])].append(key)
    rng = random.Random(seed)
    names = sorted(groups)
    rng.shuffle(names)
    for name in names:
        rng.shuffle(groups[name])
    longest = max((len(g) for g in groups.values()), default=0)
    return [groups[name][i] for i in range(longest) for name in names if i < len(groups[name])]


def run_pairs(reference: dict, other: dict, design: Design, seed: int) -> Decision:
    """The test over two arms' shared cases (case -> success), fed in the stratified order;
    ``reference`` is arm A. Raises ValueError when they share no case."""
    shared = reference.keys() & other.keys()
    if not shared:
        raise ValueError("no shared cases: the two arms played different cases")
    test = SequentialPairedTest(design)
    for key in stratified_order(shared, seed):
        decision = test.update(reference[key], other[key])
        if decision.stopped:
            return decision
    return test.finish()
