"""Payload parsing, key schedule and the exact null distribution of eq. 15."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from meshmark.errors import MeshmarkError
from meshmark.payload import (
    correlation,
    familywise,
    key_schedule,
    null_tail_probability,
    parse_hex,
    parse_message,
    scramble,
    threshold,
    to_hex,
    to_message,
    unscramble,
)


def test_hex_round_trip_and_bit_order():
    bits = parse_hex("8000000000000001")
    assert bits[0] == 1 and bits[-1] == 1 and bits[1:-1].sum() == 0
    assert to_hex(parse_hex("0x0123456789ABCDEF")) == "0123456789abcdef"


@pytest.mark.parametrize("bad", ["123", "0123456789abcdefa", "xyz0123456789abc", ""])
def test_bad_hex_is_a_clear_error(bad):
    with pytest.raises(MeshmarkError, match="payload"):
        parse_hex(bad, 64)


def test_message_round_trip_and_limit():
    assert to_message(parse_message("héllo")) == "héllo"
    with pytest.raises(MeshmarkError, match="at most 8"):
        parse_message("nine bytes", 64)


@given(st.integers(0, 2**64 - 1), st.text(max_size=12))
def test_scramble_inverts_with_the_right_key(value, key):
    bits = parse_hex(f"{value:016x}")
    assert np.array_equal(unscramble(scramble(bits, key), key), bits)


def test_no_key_is_the_identity_and_keys_differ():
    bits = parse_hex("0123456789abcdef")
    assert np.array_equal(scramble(bits, None), bits)
    m1, p1 = key_schedule("alice", 64)
    m2, p2 = key_schedule("bob", 64)
    assert not np.array_equal(p1, p2) and not np.array_equal(m1, m2)
    assert sorted(p1) == list(range(64))


def test_wrong_key_reads_like_chance():
    bits = parse_hex("0123456789abcdef")
    embedded = scramble(bits, "right")
    corrs = [correlation(bits, unscramble(embedded, f"wrong{i}")) for i in range(2000)]
    # Mean 0 and spread 1/sqrt(N) of independent fair bits.
    assert abs(np.mean(corrs)) < 0.02
    assert 0.9 / 8 < np.std(corrs) < 1.1 / 8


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


def test_key_fingerprint_names_a_key_without_revealing_it():
    from meshmark.payload import key_fingerprint

    a, b = key_fingerprint("my secret"), key_fingerprint("my secret!")
    assert a == key_fingerprint("my secret") and a != b
    assert len(a) == 16 and int(a, 16) >= 0 and "secret" not in a
    assert key_fingerprint(None) == "none"
