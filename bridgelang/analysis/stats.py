"""The statistics behind every table and the gate, on scipy and statsmodels.

- Rates carry their trials and a 95% Wilson interval.
- Paired arms (the same task, init state and seed) are compared with an exact McNemar test on
  the discordant pairs: two-sided for the asymmetry check, one-sided ("the candidate breaks
  more than it fixes") for the regression gate.
- Unpaired arms are compared with a one-sided Fisher exact test.
- A family of comparisons is corrected with Holm's step-down method, and the family size is
  stated with the result.
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy.stats import binomtest, fisher_exact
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
