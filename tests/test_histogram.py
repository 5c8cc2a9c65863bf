"""Cho's histogram embedding on plain arrays of norms (eq. 7–13)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from meshmark.errors import MeshmarkError
from meshmark.histogram import bin_of, distinct_per_bin, embed_bits, flatten_bins, read_bits


def test_bins_follow_eq_7_to_10():
    rho = np.array([1.0, 1.24, 1.25, 1.5, 1.99, 2.0])
    index, x = bin_of(rho, 1.0, 2.0, 4)
    np.testing.assert_array_equal(index, [0, 0, 1, 2, 3, 3])
    np.testing.assert_allclose(x, [0.0, 0.96, 0.0, 0.0, 0.96, 1.0], atol=1e-12)
    index, _ = bin_of(np.array([0.5, 2.5]), 1.0, 2.0, 4)
    np.testing.assert_array_equal(index, [-1, -1])


@pytest.mark.parametrize("variant,strength", [("mean", 0.05), ("mean", 0.2), ("variance", 0.2)])
def test_round_trip_reaches_the_target(variant, strength):
    rng = np.random.default_rng(1)
    rho = rng.uniform(3.0, 5.0, 4000)
    bits = rng.integers(0, 2, 64)
    marked, k = embed_bits(rho, bits, strength, variant=variant)
    reading = read_bits(marked, 64, variant=variant, strength=strength)
    np.testing.assert_array_equal(reading.bits, bits)
    # Every changed bin sits on its target (margin ±1); untouched bins (k == 1) are past it.
    changed = k != 1.0
    np.testing.assert_allclose(np.abs(reading.margin[changed]), 1.0, atol=1e-6)
    assert np.all(np.abs(reading.margin[~changed]) >= 1.0)
    # The range and the bin of every norm are kept (the map is monotone inside each bin).
    assert marked.min() == rho.min() and marked.max() == rho.max()
    np.testing.assert_array_equal(bin_of(marked, rho.min(), rho.max(), 64)[0],
                                  bin_of(rho, rho.min(), rho.max(), 64)[0])


def test_weights_change_the_statistic_and_still_round_trip():
    rng = np.random.default_rng(2)
    rho = rng.uniform(0.0, 1.0, 2000)
    w = rng.uniform(0.1, 3.0, 2000)
    bits = rng.integers(0, 2, 32)
    marked, _ = embed_bits(rho, bits, 0.1, weights=w)
    assert np.array_equal(read_bits(marked, 32, weights=w).bits, bits)


def test_bins_past_target_are_untouched():
    # Norms crowded at the top of each bin already read 1 with margin: embedding 1s changes nothing.
    edges = np.arange(8)
    rho = np.concatenate([e + np.array([0.0, 0.9, 0.95, 0.97, 0.99, 0.999]) for e in edges] + [[8.0]])
    marked, k = embed_bits(rho, np.ones(8, int), 0.1, rho_range=(0.0, 8.0))
    np.testing.assert_array_equal(marked, rho)
    np.testing.assert_array_equal(k, 1.0)


def test_sparse_bins_are_erasures_and_not_modified():
    rho = np.concatenate([np.linspace(0, 0.49, 100), [0.75, 1.0]])  # upper half: 2 norms in 2 bins
    marked, k = embed_bits(rho, [1, 0, 1, 1], 0.1, min_count=5)
    reading = read_bits(marked, 4, min_count=5)
    np.testing.assert_array_equal(reading.erased, [False, False, True, True])
    assert reading.n_erasures == 2
    np.testing.assert_array_equal(k[2:], 1.0)
    np.testing.assert_array_equal(marked[100:], rho[100:])
    np.testing.assert_array_equal(reading.bits[:2], [1, 0])


def test_unmarked_uniform_norms_read_close_to_the_level():
    rho = np.random.default_rng(3).uniform(0, 1, 200_000)
    reading = read_bits(rho, 16)
    assert np.all(np.abs(reading.statistic - 0.5) < 0.01)


def test_bad_input_is_a_clear_error():
    with pytest.raises(MeshmarkError):
        embed_bits(np.ones(10), [1, 0], 0.1)  # empty range
    with pytest.raises(MeshmarkError):
        embed_bits(np.linspace(0, 1, 10), [1, 2], 0.1)
    with pytest.raises(MeshmarkError):
        embed_bits(np.linspace(0, 1, 10), [1, 0], 0.7)
    with pytest.raises(MeshmarkError):
        read_bits(np.array([0.0, np.nan, 1.0]), 2)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n_bits=st.integers(1, 64),
    strength=st.floats(0.01, 0.3),
    skew=st.floats(0.2, 5.0),
)
def test_round_trip_on_skewed_distributions(seed, n_bits, strength, skew):
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0, 1, 60 * n_bits) ** skew
    bits = rng.integers(0, 2, n_bits)
    marked, _ = embed_bits(rho, bits, strength)
    reading = read_bits(marked, n_bits, strength=strength)
    ok = ~reading.erased
    np.testing.assert_array_equal(reading.bits[ok], bits[ok])
    assert np.all(np.isfinite(marked))
    # and most bins are read at all: a round trip that erased them would pass the line above
    # (measured over 200 seeds × 1–64 bits × skew 0.2–5: at least 62 % of the bins read)
    assert ok.mean() >= 0.5


@pytest.mark.parametrize("variant", ["mean", "variance"])
def test_flattening_moves_every_readable_bin_to_the_level_and_keeps_bins(variant):
    """The removal attack of docs/SECURITY.md: a marked set of norms flattened reads every bin at
    the decision level (margin ~0), and no norm leaves its bin."""
    rng = np.random.default_rng(4)
    rho = rng.uniform(1.0, 2.0, 6000)
    bits = rng.integers(0, 2, 32)
    marked, _ = embed_bits(rho, bits, 0.2, rho_range=(1.0, 2.0), variant=variant)
    before = read_bits(marked, 32, rho_range=(1.0, 2.0), variant=variant, strength=0.2)
    assert np.all(np.abs(before.margin) > 0.9)
    flat = flatten_bins(marked, 32, rho_range=(1.0, 2.0), variant=variant)
    after = read_bits(flat, 32, rho_range=(1.0, 2.0), variant=variant, strength=0.2)
    assert np.all(np.abs(after.margin) < 1e-3)
    np.testing.assert_array_equal(bin_of(flat, 1.0, 2.0, 32)[0], bin_of(marked, 1.0, 2.0, 32)[0])


@pytest.mark.parametrize("variant", ["mean", "variance"])
def test_the_range_search_from_prefix_sums_scores_every_candidate_as_the_direct_sum(variant):
    # _sync_energy_sorted (prefix sums, bisection per bin) against _energy (every norm binned
    # directly) on every candidate of a grid: norms with repeats (rings of equal norm on a regular
    # mesh) and norms exactly at the range's ends, sparse bins erased alike
    from meshmark.histogram import _energy, _levels, _prefix_sums, _sync_energy_sorted

    rng = np.random.default_rng(11)
    rho = np.concatenate([rng.uniform(1.0, 3.0, 3000), np.repeat(rng.uniform(1.2, 2.8, 40), 12),
                          [1.3, 2.7, 1.3, 2.7]])
    w = rng.uniform(0.2, 2.0, rho.size)
    lo, hi, n_bits = 1.3, 2.7, 32
    level, top, _ = _levels(variant, 0.1)
    offsets = np.arange(-0.6, 0.61, 0.05) * (hi - lo) / n_bits
    cap, var = 2 * (top - level), variant == "variance"
    old = np.array([[_energy(rho, w, lo + du, hi + dv, n_bits, 5, cap, level, var, np.zeros(n_bits),
                             np.zeros(n_bits), np.zeros(n_bits)) for dv in offsets] for du in offsets])
    order = np.argsort(rho, kind="stable")
    mid = float(rho.mean())
    xs = rho[order] - mid
    new = _sync_energy_sorted(xs, _prefix_sums(xs, w[order]), lo - mid, hi - mid, offsets, offsets,
                              n_bits, 5, 2 * (top - level), level, variant == "variance")
    assert np.abs(new - old).max() < 1e-9


@pytest.mark.parametrize("variant", ["mean", "variance"])
def test_a_guard_band_keeps_every_norm_inside_its_bin_and_still_reaches_the_target(variant):
    rng = np.random.default_rng(4)
    rho = rng.uniform(3.0, 5.0, 4000)
    bits = rng.integers(0, 2, 64)
    g = 0.05
    marked, k = embed_bits(rho, bits, 0.2, rho_range=(3.0, 5.0), variant=variant, guard=g)
    reading = read_bits(marked, 64, rho_range=(3.0, 5.0), variant=variant, strength=0.2)
    np.testing.assert_array_equal(reading.bits, bits)
    # the exponents are solved for the clipped map: changed bins sit on their target
    changed = k != 1.0
    assert changed.sum() > 32
    np.testing.assert_allclose(np.abs(reading.margin[changed]), 1.0, atol=1e-6)
    index, x = bin_of(marked, 3.0, 5.0, 64)
    np.testing.assert_array_equal(index, bin_of(rho, 3.0, 5.0, 64)[0])
    if variant == "mean":
        assert x.min() >= g - 1e-9 and x.max() <= 1 - g + 1e-9
    else:
        assert np.abs(2 * x - 1).max() <= 1 - 2 * g + 1e-9


def test_with_a_guard_band_a_hair_of_range_moves_no_norm_across_a_bin_edge():
    # norms clustered on the bin edges, as on a CAD mesh: Cho's map keeps them there, so the
    # extractor measuring the range a thousandth of a bin away reads other bins
    edges = np.linspace(0.0, 8.0, 9)[:-1]
    rng = np.random.default_rng(5)
    rho = np.concatenate([e + np.concatenate([rng.uniform(0, 1, 40), np.full(10, 1 - 1e-9),
                                              np.full(10, 1e-9)]) for e in edges])
    bits = np.array([1, 0, 1, 1, 0, 0, 1, 0])
    shift = 0.002   # of a bin width (the bins are 1 wide)
    for guard, crosses in ((0.0, True), (0.05, False)):
        marked, _ = embed_bits(rho, bits, 0.1, rho_range=(0.0, 8.0), guard=guard)
        before = bin_of(marked, 0.0, 8.0, 8)[0]
        after = bin_of(marked, shift, 8.0 + shift, 8)[0]
        assert bool((before != after).any()) is crosses
        if not crosses:
            np.testing.assert_array_equal(
                read_bits(marked, 8, rho_range=(shift, 8.0 + shift)).bits, bits)


def test_without_a_guard_norms_on_bin_edges_stay_and_a_bad_guard_is_refused():
    # Cho's map fixes ρ̃ = 0: a norm on a bin's lower edge stays exactly there at guard 0 and
    # moves in by the band at 0.05 (bins of width 1 here)
    rng = np.random.default_rng(6)
    rho = np.concatenate([e + np.concatenate([[0.0], rng.uniform(0, 1, 60)]) for e in range(16)])
    bits = rng.integers(0, 2, 16)
    edges = np.arange(16) * 61
    plain = embed_bits(rho, bits, 0.1, rho_range=(0.0, 16.0), guard=0.0)[0]
    guarded = embed_bits(rho, bits, 0.1, rho_range=(0.0, 16.0), guard=0.05)[0]
    np.testing.assert_array_equal(plain[edges], rho[edges])
    np.testing.assert_allclose(guarded[edges], rho[edges] + 0.05, atol=1e-12)
    rho = rng.uniform(0.0, 1.0, 1000)
    with pytest.raises(MeshmarkError, match="guard band"):
        embed_bits(rho, bits, 0.1, guard=0.3)


def test_distinct_norms_are_counted_per_bin():
    # range [0, 1] in 4 bins: bin 0 one norm five times, bin 1 three distinct, bin 2 none, bin 3
    # two norms equal within the tolerance and one more; norms outside the range are not counted
    rho = np.array([0.1] * 5 + [0.3, 0.35, 0.4] + [0.8, 0.8 + 1e-12, 0.9] + [-0.5, 1.5])
    assert distinct_per_bin(rho, 4, (0.0, 1.0)).tolist() == [1, 3, 0, 2]
