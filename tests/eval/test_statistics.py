"""Wilson intervals and McNemar's exact test against published values and brute-force definitions."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.eval.statistics import (
    binomial_two_sided_p,
    count_rate,
    mcnemar_exact,
    mcnemar_paired,
    wilson_interval,
)

# Newcombe (1998), "Two-sided confidence intervals for the single proportion", Table I, method 3
# (Wilson score, no continuity correction), to 4 decimals; 4/44 is issue 24's Overall on test.
PUBLISHED = [
    ((81, 263), (0.2553, 0.3662)),
    ((15, 148), (0.0624, 0.1605)),
    ((0, 20), (0.0, 0.1611)),
    ((1, 29), (0.0061, 0.1718)),
    ((4, 44), (0.0359, 0.2116)),
]


@pytest.mark.parametrize(("counts", "expected"), PUBLISHED)
def test_wilson_matches_published_intervals(counts, expected):
    low, high = wilson_interval(*counts)
    assert low == pytest.approx(expected[0], abs=5e-5) and high == pytest.approx(expected[1], abs=5e-5)


@pytest.mark.parametrize("n", [1, 2, 10, 44, 200])
def test_wilson_edges_are_exact_and_mirror(n):
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
    assert 0 < wilson_interval(0, n)[1] < 1 and 0 < wilson_interval(n, n)[0] < 1
    for k in range(n + 1):
        low, high = wilson_interval(k, n)
        mirror_low, mirror_high = wilson_interval(n - k, n)
        assert low == pytest.approx(1 - mirror_high, abs=1e-12) and high == pytest.approx(
            1 - mirror_low, abs=1e-12
        )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((1, 0), "n must be >= 1"),
        ((5, 4), "successes must be in 0..n=4"),
        ((-1, 4), "successes must be in"),
        ((1, 4, 0.0), "z must be > 0"),
    ],
)
def test_wilson_rejects_impossible_counts(args, message):
    with pytest.raises(ValueError, match=message):
        wilson_interval(*args)
    with pytest.raises(TypeError, match="integer counts"):
        wilson_interval(True, 4)


@given(st.integers(1, 5000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))), st.floats(0.1, 4.0))
def test_wilson_contains_the_rate_inside_the_unit_interval(counts, z):
    k, n = counts
    low, high = wilson_interval(k, n, z)
    assert 0.0 <= low <= k / n <= high <= 1.0
    wider_low, wider_high = wilson_interval(k, n, z * 1.5)
    assert wider_low <= low + 1e-12 and wider_high >= high - 1e-12


def test_count_rate_skips_stages_that_did_not_run():
    count = count_rate([True, None, False, True, None])
    assert (count.successes, count.n, count.rate) == (2, 3, 2 / 3)
    assert (count.low, count.high) == wilson_interval(2, 3)
    empty = count_rate([None, None])
    assert (empty.n, empty.rate, empty.low, empty.high) == (0, None, None, None)


def _binom_test_by_definition(k: int, n: int) -> float:
    """R's ``binom.test(k, n, 0.5)``: the summed probability of every outcome no more likely than ``k``."""
    prob = [Fraction(math.comb(n, i), 2**n) for i in range(n + 1)]
    return float(min(Fraction(1), sum(p for p in prob if p <= prob[k])))


@pytest.mark.parametrize(
    ("b", "c", "expected"),
    [
        (0, 7, 1 / 64),  # 2 * 0.5**7
        (1, 9, 22 / 1024),  # binom.test(1, 10): 0.02148
        (2, 10, 158 / 4096),  # binom.test(2, 12): 0.03857
        (3, 3, 1.0),
        (0, 0, 1.0),
        (0, 1, 1.0),
        (4, 3, 1.0),  # issue 24's 4-vs-3: nothing to read
    ],
)
def test_mcnemar_exact_on_known_tables(b, c, expected):
    assert mcnemar_exact(b, c) == pytest.approx(expected, rel=1e-12)
    assert mcnemar_exact(c, b) == mcnemar_exact(b, c)


@given(st.integers(0, 120), st.integers(0, 120))
def test_mcnemar_is_the_exact_binomial_test_of_the_discordant_pairs(b, c):
    p = mcnemar_exact(b, c)
    assert 0 < p <= 1
    assert p == pytest.approx(_binom_test_by_definition(b, b + c), rel=1e-9)


def test_paired_table_counts_each_cell():
    baseline = [True, True, True, False, False, True]
    other = [True, False, False, True, False, True]
    result = mcnemar_paired(baseline, other)
    assert (result.both, result.b, result.c, result.neither, result.pairs) == (2, 2, 1, 1, 6)
    assert result.p_value == mcnemar_exact(2, 1) == 1.0
    with pytest.raises(ValueError, match="pair the same trials"):
        mcnemar_paired([True], [True, False])
    with pytest.raises(ValueError, match="need 0 <= k <= n"):
        binomial_two_sided_p(3, 2)
