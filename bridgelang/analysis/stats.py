"""The statistics behind every table and the gate, on scipy and statsmodels.

- Rates carry their trials and a 95% Wilson interval; so does mean partial credit (``Mean``).
- Paired arms (the same task, init state and seed) are compared with an exact McNemar test on
  the discordant pairs: two-sided for the asymmetry check, one-sided ("the candidate breaks
  more than it fixes") for the regression gate.
- Unpaired arms are compared with a one-sided Fisher exact test.
- A family of comparisons is corrected with Holm's step-down method, and the family size is
  stated with the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.stats import binomtest, fisher_exact, norm
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.proportion import proportion_confint

from bridgelang.analysis.settings import ALPHA


def wilson(successes: int, trials: int, alpha: float = ALPHA) -> tuple[float, float]:
    """The Wilson score interval; (0, 1) for no trials."""
    _check_counts(successes, trials)
    if trials == 0:
        return (0.0, 1.0)
    lo, hi = proportion_confint(successes, trials, alpha=alpha, method="wilson")
    return (max(0.0, float(lo)), min(1.0, float(hi)))


@dataclass(frozen=True)
class Rate:
    successes: int
    trials: int

    def __post_init__(self):
        _check_counts(self.successes, self.trials)

    @property
    def value(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        return wilson(self.successes, self.trials)

    def percent(self) -> str:
        """'90.0% [78.6, 95.7] n=50': the short form of a table cell."""
        lo, hi = self.interval
        return f"{100 * self.value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] n={self.trials}"

    def __str__(self) -> str:
        lo, hi = self.interval
        return f"{self.successes}/{self.trials} = {100 * self.value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


@dataclass(frozen=True)
class Mean:
    """The mean of values in [0, 1] (partial credit) with a 95% interval: Wilson's score interval
    applied to the mean. A [0, 1] variable of mean m has variance at most m(1 - m), a 0/1
    variable's, so the interval is conservative for it; on 0/1 values it is the rate's interval."""

    total: float
    n: int

    def __post_init__(self):
        if self.n < 0 or not 0 <= self.total <= self.n + 1e-9:
            raise ValueError(f"need n >= 0 and a total of n values in [0, 1], got total {self.total} of n {self.n}")

    @classmethod
    def of(cls, values) -> Mean:
        values = [float(v) for v in values]
        if any(not 0 <= v <= 1 for v in values):
            raise ValueError(f"partial credit must lie in [0, 1], got {[v for v in values if not 0 <= v <= 1][:3]}")
        return cls(sum(values), len(values))

    @property
    def value(self) -> float:
        return self.total / self.n if self.n else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        if self.n == 0:
            return (0.0, 1.0)
        z = float(norm.ppf(1 - ALPHA / 2))
        m, n = self.value, self.n
        centre = (m + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(m * (1 - m) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return (max(0.0, centre - half), min(1.0, centre + half))

    def percent(self) -> str:
        """'62.5% [48.6, 74.6] n=50': a table cell."""
        lo, hi = self.interval
        return f"{100 * self.value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] n={self.n}"


def mcnemar_exact(fixes: int, breaks: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pairs (1.0 when there are none)."""
    _check_counts(0, fixes), _check_counts(0, breaks)
    if fixes + breaks == 0:
        return 1.0
    return float(mcnemar([[0, fixes], [breaks, 0]], exact=True).pvalue)


def mcnemar_one_sided(fixes: int, breaks: int) -> float:
    """One-sided exact McNemar p-value for "more breaks than fixes": P(X >= breaks), X ~ Bin(n, 1/2)."""
    _check_counts(0, fixes), _check_counts(0, breaks)
    if fixes + breaks == 0:
        return 1.0
    return float(binomtest(breaks, fixes + breaks, 0.5, alternative="greater").pvalue)


def fisher_one_sided(base: Rate, candidate: Rate) -> float:
    """One-sided Fisher exact p-value for "the candidate succeeds less often than the baseline"."""
    if base.trials == 0 or candidate.trials == 0:
        return 1.0
    table = [[base.successes, base.trials - base.successes],
             [candidate.successes, candidate.trials - candidate.successes]]
    return float(fisher_exact(table, alternative="greater").pvalue)


def holm(pvalues: list[float], alpha: float = ALPHA) -> list[float]:
    """Holm-adjusted p-values for one family of comparisons (order kept)."""
    if not pvalues:
        return []
    return [float(p) for p in multipletests(pvalues, alpha=alpha, method="holm")[1]]


def _check_counts(successes: int, trials: int) -> None:
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
