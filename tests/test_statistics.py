"""The detection statistics: eq. 15 and its exact null, the margin test and its sign-flip null."""

import itertools

import numpy as np
import pytest

from meshmark.payload import parse_hex
from meshmark.statistics import (
    corrected,
    correlation,
    familywise,
    margin_tail,
    margin_tails,
    null_tail_probability,
    reading_level,
    sign_flip_tail,
    threshold,
)


def test_correlation_eq_15_and_its_guard():
    w = np.array([1, 0, 1, 0])
    assert correlation(w, w) == pytest.approx(1.0)
    assert correlation(w, 1 - w) == pytest.approx(-1.0)
    assert correlation(w, np.array([1, 1, 1, 0])) == pytest.approx(np.corrcoef(w, [1, 1, 1, 0])[0, 1])
    assert correlation(np.zeros(4), np.zeros(4)) == 0.0
    assert correlation(np.zeros(4), np.ones(4)) == 0.0
    assert correlation(w, np.ones(4)) == 0.0


def test_null_tail_matches_monte_carlo():
    rng = np.random.default_rng(0)
    w = parse_hex("0123456789abcdef")
    n1 = int(w.sum())
    draws = np.array([correlation(w, rng.integers(0, 2, 64)) for _ in range(40_000)])
    for c in (0.0, 0.2, 0.3, 0.4):
        mc = np.mean(draws >= c - 1e-12)
        exact = null_tail_probability(c, n1, 64 - n1)
        assert abs(mc - exact) < 4 * np.sqrt(exact * (1 - exact) / draws.size) + 1e-4


def test_threshold_controls_the_familywise_rate():
    for regions in (1, 6, 8, 20):
        tau = threshold(32, 32, regions, 1e-6)
        assert familywise(null_tail_probability(tau, 32, 32), regions) <= 1e-6
        assert 0.5 < tau < 0.8
    assert threshold(32, 32, 8) >= threshold(32, 32, 1)
    assert threshold(2, 2, 1) == float("inf")  # four bits can never be that rare


def test_a_shared_budget_corrects_within_each_group_and_splits_the_rate():
    assert corrected(1e-9, 50) == familywise(1e-9, 50)            # one group: the plain correction
    assert corrected(1e-9, 50, 3) == pytest.approx(3 * familywise(1e-9, 50))
    assert corrected(0.5, 10, 2) == 1.0
    for n, groups in ((1, 2), (50, 2), (500, 3)):
        level = reading_level(n, groups, 1e-6)
        assert corrected(level, n, groups) == pytest.approx(1e-6, rel=1e-6)
        assert corrected(1.01 * level, n, groups) > 1e-6
    # the global carrier alone in its group needs less than among 50 readings, more than alone
    assert threshold(32, 32, 1, 1e-6) < threshold(32, 32, 1, 5e-7) < threshold(32, 32, 51, 1e-6)


def test_a_shared_budget_keeps_the_familywise_rate_by_monte_carlo():
    # three groups of fair-coin readings (1, 20 and 200 readings): any false detection at a
    # rate of 0.05 happens in at most 5 % of trials (+ 3 standard errors)
    rng = np.random.default_rng(4)
    rate, trials, sizes = 0.05, 4000, (1, 20, 200)
    hits = 0
    for _ in range(trials):
        hits += any((corrected(p, n, len(sizes)) <= rate) for n in sizes
                    for p in rng.uniform(size=n))
    assert hits / trials <= rate + 3 * np.sqrt(rate * (1 - rate) / trials)
    assert hits / trials > 0.5 * rate                     # and it is not vacuous


def _pearson_or_zero(a, b):
    """An independent eq. 15: numpy's Pearson coefficient, 0 for a constant vector."""
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


@pytest.mark.parametrize("n1, n0", [(6, 8), (3, 11), (7, 7)])
def test_null_tail_and_threshold_agree_with_exhaustive_enumeration(n1, n0):
    # every one of the 2^n fair read vectors, against a payload with n1 ones: the exact null,
    # computed without the module, at every attainable correlation up to 1 (above τ too)
    n = n1 + n0
    w = np.array([1] * n1 + [0] * n0)
    reads = (np.arange(1 << n)[:, None] >> np.arange(n)[None, :]) & 1
    corr = np.array([_pearson_or_zero(w, r) for r in reads])
    # the attainable values, each as its smallest floating-point instance
    values = np.array([corr[np.abs(corr - v) < 1e-9].min() for v in np.unique(np.round(corr, 9))])
    for c in values:
        exact = np.mean(corr >= c - 1e-9)
        assert null_tail_probability(float(c), n1, n0) == pytest.approx(exact, rel=1e-9)
    for regions, rate in ((1, 1e-2), (5, 1e-2), (3, 1e-3)):
        tau = threshold(n1, n0, regions, rate)
        fw = np.array([1 - (1 - np.mean(corr >= v - 1e-9)) ** regions for v in values])
        ok = values[fw <= rate]
        assert tau == pytest.approx(ok.min()) if ok.size else tau == float("inf")


def test_sign_flip_tail_is_exact():
    # against enumerating all 2^n sign patterns
    rng = np.random.default_rng(7)
    for _ in range(25):
        w = rng.integers(0, 7, rng.integers(1, 11))
        t = int(rng.integers(-25, 25))
        signs = np.array(list(itertools.product([-1, 1], repeat=w.size)))
        assert sign_flip_tail(w, t) == pytest.approx(((signs * w).sum(1) >= t).mean(), abs=1e-15)
    assert sign_flip_tail([16] * 64, 16 * 64) == 2.0 ** -64
    assert sign_flip_tail([], 0) == 1.0 and sign_flip_tail([0, 0], 1) == 0.0


def test_margin_tail_weights_bins_by_their_margin():
    bits = np.random.default_rng(8).integers(0, 2, 64)
    sign = np.where(bits == 1, 1.0, -1.0)
    none = np.zeros(64, bool)
    assert margin_tail(bits, sign, none) == 2.0 ** -64          # every bin at its target
    assert margin_tail(bits, -sign, none) == 1.0                # every bin the other way
    # the same 40 of 64 bits right: decisive when the 24 wrong ones sit near the decision level
    # (as smoothing leaves them), not when they are as far out as the right ones
    m = sign.copy()
    m[:24] *= -0.1
    strong = margin_tail(bits, m, none)
    m[:24] = -sign[:24]
    assert strong < 1e-9 and margin_tail(bits, m, none) > 1e-2
    assert margin_tail(bits, m, np.ones(64, bool)) == 1.0      # erased bins count nothing


def test_margin_tails_of_a_stack_are_each_readings_margin_tail():
    rng = np.random.default_rng(9)
    bits = rng.integers(0, 2, 64)
    margins, erased = rng.normal(size=(30, 64)), rng.random((30, 64)) < 0.1
    margins[3] = np.where(bits == 1, 1.0, -1.0)                  # one marked reading
    tails = margin_tails(bits, margins, erased)
    assert tails.shape == (30,) and tails[3] < 1e-12
    for k in range(30):
        assert tails[k] == margin_tail(bits, margins[k], erased[k])
