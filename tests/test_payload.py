"""Payload parsing and the key schedule."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from meshmark.errors import MeshmarkError
from meshmark.payload import key_schedule, parse_hex, parse_message, scramble, to_hex, to_message, unscramble
from meshmark.statistics import correlation


def test_hex_round_trip_and_bit_order():
    bits = parse_hex("8000000000000001")
    assert bits[0] == 1 and bits[-1] == 1 and bits[1:-1].sum() == 0
    assert to_hex(parse_hex("0x0123456789ABCDEF")) == "0123456789abcdef"


@given(st.lists(st.integers(0, 1), max_size=70))
def test_hex_of_any_length_is_its_bits_left_padded_to_whole_digits(bits):
    digits = to_hex(np.array(bits, dtype=np.int8))
    assert len(digits) == (len(bits) + 3) // 4
    assert int(digits or "0", 16) == int("".join(map(str, bits)) or "0", 2)


@given(st.integers(0, 2**32 - 1), st.text(max_size=8))
def test_stacked_readings_unscramble_as_each_alone(seed, key):
    rng = np.random.default_rng(seed)
    bins, margins = rng.integers(0, 2, (5, 64)).astype(np.int8), rng.normal(size=(5, 64))
    schedule = key_schedule(key, 64)
    stacked = unscramble(bins, key, schedule=schedule)
    soft = unscramble(margins, key, signed=True, schedule=schedule)
    for i in range(5):
        assert np.array_equal(stacked[i], unscramble(bins[i], key))
        assert np.array_equal(soft[i], unscramble(margins[i], key, signed=True))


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


def test_key_fingerprint_names_a_key_without_revealing_it():
    from meshmark.payload import key_fingerprint

    a, b = key_fingerprint("my secret"), key_fingerprint("my secret!")
    assert a == key_fingerprint("my secret") and a != b
    assert len(a) == 16 and int(a, 16) >= 0 and "secret" not in a
    assert key_fingerprint(None) == "none"
