"""The gate's settings and the significance level every interval and test uses.

Apart from ``analysis.stats`` (scipy, statsmodels: seconds to import) so that the command
line can show the defaults without importing them.
"""

from __future__ import annotations

from dataclasses import dataclass

ALPHA = 0.05  # 95% intervals; the gate's family-wise level


@dataclass(frozen=True)
class GateSettings:
    alpha: float = ALPHA
    min_effect: float = 0.05  # a drop of at least 5 points of success rate counts as a regression
    max_error_rate: float = 0.02  # more than 2% of episodes ending in an error fails the gate
    strict: bool = False  # any flipped paired episode fails (for deterministic policies)

    def __post_init__(self):
        for name in ("alpha", "min_effect", "max_error_rate"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"gate setting {name} must be in [0, 1], got {value!r}")
