"""The statistics against values worked out by hand (exact small-n cases) and from tables."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bridgelang.analysis.stats import Rate, fisher_one_sided, holm, mcnemar_exact, mcnemar_one_sided, wilson


def test_exact_mcnemar_small_n_by_hand():
    # 5 discordant pairs all one way: 2 * (1/2)^5
    assert mcnemar_exact(0, 5) == pytest.approx(0.0625)
    # 1 vs 9: 2 * P(X <= 1 | n=10) = 2 * 11/1024
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024) and mcnemar_exact(9, 1) == pytest.approx(22 / 1024)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0


def test_one_sided_mcnemar_counts_only_breaks():
    assert mcnemar_one_sided(fixes=1, breaks=9) == pytest.approx(11 / 1024)  # P(X >= 9 | 10)
    assert mcnemar_one_sided(fixes=9, breaks=1) == pytest.approx(1 - 1 / 1024)  # P(X >= 1 | 10)
    assert mcnemar_one_sided(0, 8) == pytest.approx(1 / 256) and mcnemar_one_sided(0, 0) == 1.0


def test_fisher_one_sided_hypergeometric_tail():
    # 10/10 vs 5/10: P = C(10,5) C(10,10) / C(20,15) = 252 / 15504
    assert fisher_one_sided(Rate(10, 10), Rate(5, 10)) == pytest.approx(252 / 15504)
    assert fisher_one_sided(Rate(5, 10), Rate(10, 10)) == pytest.approx(1.0)
    assert fisher_one_sided(Rate(0, 0), Rate(3, 4)) == 1.0


def test_wilson_known_values_and_holm():
    assert wilson(45, 50) == pytest.approx((0.7864, 0.9565), abs=1e-4)
    assert wilson(0, 5)[1] == pytest.approx(0.4345, abs=1e-4)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([]) == []
    assert Rate(45, 50).percent() == "90.0% [78.6, 95.7] n=50"


def test_bad_counts_are_named():
    with pytest.raises(ValueError, match="-1/3"):
        Rate(-1, 3)
    with pytest.raises(ValueError, match="0/-2"):
        mcnemar_exact(-2, 1)


@given(st.integers(0, 40), st.integers(0, 40))
def test_two_sided_is_twice_the_smaller_tail(fixes, breaks):
    p = mcnemar_exact(fixes, breaks)
    smaller = min(mcnemar_one_sided(fixes, breaks), mcnemar_one_sided(breaks, fixes))
    assert 0 < p <= 1 and p == pytest.approx(min(1.0, 2 * smaller)) or (fixes == breaks and p == 1.0)
    assert mcnemar_exact(fixes, breaks) == mcnemar_exact(breaks, fixes)


@given(st.integers(1, 200).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_contains_the_rate(counts):
    s, n = counts
    lo, hi = wilson(s, n)
    assert 0 <= lo <= s / n + 1e-12 and s / n - 1e-12 <= hi <= 1 and not math.isnan(lo)
