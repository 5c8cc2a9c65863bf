"""The radius scan (meshmark.scan): its sums against the carriers' own, and a marked carrier's
radius found again from its mark alone."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from shapes import bumpy

from meshmark import scan
from meshmark.attacks import noise
from meshmark.balls import ball_capacities, mean_shift
from meshmark.carriers import local_carrier, local_carrier_signs, tail_mean
from meshmark.detection import (
    budget_groups,
    detect_from,
    local_extraction,
    read_scanned,
    search_for,
)
from meshmark.embedding import read_carrier
from meshmark.histogram import embed_bits
from meshmark.params import Params
from meshmark.payload import scramble
from meshmark.scan import (
    _balanced,
    _energies,
    _tail_means,
    scan_radii,
    scan_search,
    scan_starts,
)
from meshmark.surface import geometry

STRENGTH = 0.1


@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(0.01, 5)), min_size=2, max_size=300),
       st.floats(0.0, 0.5), st.floats(0.0, 0.5))
def test_tail_means_are_the_carriers_tail_means(pairs, q_lo, q_hi):
    x = np.array([a for a, _ in pairs])
    w = np.array([b for _, b in pairs])
    lo, hi = _tail_means(x, w, q_lo, q_hi, np.empty(x.size, np.int64))
    if x.max() == x.min():
        assert lo == hi == x[0]
        return
    if q_lo > 0:
        assert lo == pytest.approx(tail_mean(x, w, q_lo, False), rel=1e-9, abs=1e-9)
    if q_hi > 0:
        assert hi == pytest.approx(tail_mean(x, w, q_hi, True), rel=1e-9, abs=1e-9)


@pytest.fixture(scope="module")
def sphere():
    V, F = bumpy(5, seed=5)
    return V, F, geometry(V, F)


def _shares(reading):
    m = np.abs(reading.margin[~reading.erased])
    return (m >= 0.9).mean(), (m >= 0.5).mean()


def _kernel_energies(geom, Vr, c, R, n_bits):
    lo, cell, dims, start, order = geom.grid
    Vs, As, packed = geom.packed
    VA = np.ascontiguousarray(geom.vector_area[order])
    Vp = np.ascontiguousarray(Vr[order])
    n = Vs.shape[0]
    out = np.empty(4)
    got = _energies(Vs, As, VA, Vp, lo, cell, dims, start, packed, np.asarray(c, float), float(R),
                    0.7, n_bits, 5.0, STRENGTH, 0.02, 0.1, np.empty(n, np.int64), np.empty(n),
                    np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n_bits),
                    np.empty(n_bits), np.empty(n_bits), out)
    return got, out


def test_kernel_energies_are_those_of_the_carriers_own_reading(sphere):
    # the scan's one-pass sums give the same shares of bins near a target as building the
    # carrier (local_carrier) and reading it (read_bits), at both signs of the axis
    V, F, geom = sphere
    rng = np.random.default_rng(1)
    W = V + rng.normal(scale=2e-3, size=V.shape)
    starts = V[rng.choice(len(V), 6, replace=False)]
    for R in (0.35, 0.5):
        for c in mean_shift(geom, starts, R):
            got, e = _kernel_energies(geom, W, c, R, 32)
            cars = local_carrier_signs(geom, c, c, R)
            reads = [read_carrier(W, car, 32, min_count=5, variant="mean", strength=STRENGTH)
                     for car in cars]
            assert got == min(int((~r.erased).sum()) for r in reads) > 0
            for sign, r in enumerate(reads):
                hi, mid = _shares(r)
                assert e[sign] == pytest.approx(hi, abs=1e-12)
                assert e[2 + sign] == pytest.approx(mid, abs=1e-12)


def _mark_one(geom, V, c, R, bits, flip=False):
    """V with the carrier B(c, R) (geometry of ``geom``) marked with ``bits``: its norms moved
    radially from its origin by Cho's map."""
    car = local_carrier(geom, c, c, R, flip=flip)
    rho = car.norms(V)
    new, _ = embed_bits(rho, bits, STRENGTH, rho_range=car.rho_range, weights=car.weights,
                        guard=0.05)
    u = (V[car.vertices] - car.origin) / rho[:, None]
    W = V.copy()
    W[car.vertices] += (new - rho)[:, None] * u
    return W, car


@pytest.mark.parametrize("flip", [False, True])
def test_scan_finds_a_marked_carriers_radius_and_sign_from_its_mark(sphere, flip):
    # a carrier at a radius off the search's grid, marked alone: the scan, started from the grid's
    # fixed points, finds its radius to 0.05 %, the sign it was marked at, and reads every bit
    # the true carrier reads
    V, F, geom = sphere
    search = scan_search(search_for((0.1, 0.25)), (0.1, 0.25))
    D = geom.diagonal
    R = 0.125 * 1.03 * D
    c = mean_shift(geom, V[[123]], R)[0]
    bits = np.random.default_rng(2).integers(0, 2, 32)
    W, car = _mark_one(geom, V, c, R, bits, flip)
    C0, r0 = scan_starts(geom, search, min_capacity=160)
    assert len(C0) > 0 and not np.any(np.isclose(r0, R, rtol=1e-3))
    cs, Rs, flipped, e = scan_radii(geom, W, search, n_bits=32, min_count=5, strength=STRENGTH,
                                    min_capacity=160)
    hit = np.flatnonzero(np.abs(Rs / R - 1) < 5e-4)
    assert hit.size >= 1, (Rs / D, e)
    i = hit[0]
    # (a whole marked carrier: nearly every bin at 0.9 of its target margin)
    assert np.linalg.norm(cs[i] - c) < 1e-3 * R and flipped[i] == flip and e[i] >= 0.9
    found = local_carrier(geom, cs[i], cs[i], float(Rs[i]), flip=bool(flipped[i]))
    r = read_carrier(W, found, 32, min_count=5, variant="mean", strength=STRENGTH)
    truth = read_carrier(W, car, 32, min_count=5, variant="mean", strength=STRENGTH)
    assert np.array_equal(r.erased, truth.erased) and (~r.erased).sum() >= 24
    assert np.array_equal(r.bits[~r.erased], bits[~r.erased])


def test_the_starts_are_dealt_out_evenly_and_their_order_changes_nothing(monkeypatch):
    # numba splits a prange into equal contiguous blocks: the starts, level by level with the
    # largest balls last, left one thread most of the work; dealt out largest first, every block
    # costs about the same — and since each start is scanned on its own, the results are the same
    r = np.repeat([1.0, 1.25, 1.5625, 1.95, 2.44], [134, 53, 30, 16, 6])
    cost = r ** 2
    for threads in (1, 2, 3, 8):
        perm = _balanced(cost, threads)
        assert np.array_equal(np.sort(perm), np.arange(r.size))
        blocks = [cost[b].sum() for b in np.array_split(perm, threads)]
        assert max(blocks) <= 1.05 * min(blocks)
    plain = [cost[b].sum() for b in np.array_split(np.arange(r.size), 2)]
    assert max(plain) > 1.5 * min(plain)
    # every start's best reading (min_energy 0, every peak refined), on a coarser sphere than the
    # module's
    V, F = bumpy(4, seed=5)
    geom = geometry(V, F)
    search = scan_search(search_for((0.1, 0.25)), (0.1, 0.25))
    kw = dict(n_bits=32, min_count=5, strength=STRENGTH, min_capacity=160, min_energy=0.0,
              fine_gate=0.0)
    dealt = scan_radii(geom, V, search, **kw)
    monkeypatch.setattr(scan, "_balanced", lambda cost, threads: np.arange(len(cost))[::-1])
    reverse = scan_radii(geom, V, search, **kw)
    assert len(dealt[0]) >= 5
    for a, b in zip(dealt, reverse, strict=True):
        assert np.array_equal(a, b)


def test_the_fine_pass_gate_skips_only_starts_whose_coarse_share_is_low(sphere):
    # the gate leaves a marked carrier's reading as it was and drops only starts it does not
    # refine: every start it keeps reads as without the gate, and on the unmarked sphere it drops
    # some
    V, F, geom = sphere
    search = scan_search(search_for((0.1, 0.25)), (0.1, 0.25))
    R = 0.125 * 1.03 * geom.diagonal
    c = mean_shift(geom, V[[123]], R)[0]
    W, _ = _mark_one(geom, V, c, R, np.random.default_rng(2).integers(0, 2, 32))
    kw = dict(n_bits=32, min_count=5, strength=STRENGTH, min_capacity=160)
    gated = scan_radii(geom, W, search, min_energy=0.9, **kw)
    every = scan_radii(geom, W, search, min_energy=0.9, fine_gate=0.0, **kw)
    assert len(gated[0]) >= 1
    for a, b in zip(gated, every, strict=True):
        assert np.array_equal(a, b)
    # unmarked: every start's best reading; those the gate keeps are among the ungated ones
    gated = scan_radii(geom, V, search, min_energy=0.0, **kw)
    every = scan_radii(geom, V, search, min_energy=0.0, fine_gate=0.0, **kw)
    # (many starts climb to one carrier, and the one kept of them may differ by ~1e-6 D)
    for c, R, f in zip(*gated[:3], strict=True):
        same = ((np.linalg.norm(every[0] - c, axis=1) < 1e-5 * geom.diagonal)
                & np.isclose(every[1], R, rtol=1e-9) & (every[2] == f))
        assert same.any()
    assert len(gated[0]) < len(every[0])


def test_every_refined_start_is_read_and_none_of_an_unmarked_surface_detects(sphere):
    # the scan reads the best carrier of every start it refines, whatever its energy (none of the
    # unmarked sphere's reaches the old bar of 0.9); each is a reading in the scan's budget group,
    # and under random keys and payloads none of them detects
    V, F, geom = sphere
    search = scan_search(search_for((0.1, 0.25)), (0.1, 0.25))
    kw = dict(n_bits=32, min_count=5, strength=STRENGTH, min_capacity=160)
    assert len(scan_radii(geom, V, search, min_energy=0.9, **kw)[1]) == 0
    c, R, flipped, e = scan_radii(geom, V, search, **kw)
    assert len(R) >= 2 and e.max() < 0.9
    read = read_scanned(V, F, 32, search, min_count=5, strength=STRENGTH, min_capacity=160,
                        geom=geom)
    assert len(read) == len(R) and all(r.scanned for r in read)
    params = Params(n_bits=32)
    rng = np.random.default_rng(7)
    for k in range(20):
        ext = local_extraction(read, f"key-{k}", params)
        assert len(ext.regions) == len(read)
        assert not detect_from(ext, rng.integers(0, 2, 32), params).detected


def test_a_marked_carrier_that_noise_took_below_the_old_energy_bar_is_read_and_detects(sphere):
    # after noise a marked carrier's share of bins at 0.9 of the target falls (crop benchmark's
    # meshes, 0.1 % noise after a crop: 0.45–0.95), often below unmarked fixed points' of the same
    # crop; read whatever its energy, its bits still detect the payload among all the scan's readings
    V, F, unmarked = sphere
    search = scan_search(search_for((0.1, 0.25)), (0.1, 0.25))
    R = 0.156 * 1.03 * unmarked.diagonal
    c = mean_shift(unmarked, V[[123]], R)[0]
    payload = np.random.default_rng(2).integers(0, 2, 64)
    W, _ = _mark_one(unmarked, V, c, R, scramble(payload, "k"))
    W, _ = noise(W, F, 0.02, seed=3)
    geom = geometry(W, F)
    kw = dict(n_bits=64, min_count=5, strength=STRENGTH, min_capacity=320)
    cs, Rs, _, e = scan_radii(geom, W, search, **kw)
    hit = np.flatnonzero((np.abs(Rs / R - 1) < 2e-3) & (np.linalg.norm(cs - c, axis=1) < 1e-2 * R))
    assert hit.size == 1 and e[hit[0]] < 0.9
    assert not (np.abs(scan_radii(geom, W, search, min_energy=0.9, **kw)[1] / R - 1) < 2e-3).any()
    read = read_scanned(W, F, 64, search, min_count=5, strength=STRENGTH, min_capacity=320,
                        geom=geom)
    params = Params(n_bits=64)
    det = detect_from(local_extraction(read, "k", params), payload, params)
    assert det.detected and len(det.regions) == len(read) > 10
    (only,) = [r for r in det.regions if r.detected]
    assert np.linalg.norm(np.array(only.centre) - cs[hit[0]]) < 1e-6 * R


def test_the_scan_has_its_own_share_of_the_budget():
    # scanned readings form one group with the share set aside for them; the other groups split
    # the rest equally, and without a share every group present gets an equal part
    class R:
        def __init__(self, kind, reach=None, scanned=False):
            self.kind, self.reach, self.scanned = kind, reach, scanned

    regions = [R("global"), R("local", 1.0), R("local", 1.0), R("local", 1.0, True)]
    labels, sizes, shares = budget_groups(regions, 0.1)
    assert labels[-1] == ("scan", None) and sizes[("scan", None)] == 1
    assert sizes[("local", 1.0)] == 2
    assert shares == {("global", None): 0.45, ("local", 1.0): 0.45, ("scan", None): 0.1}
    # set aside even when the scan did not run
    _, _, shares = budget_groups(regions[:3], 0.1)
    assert shares[("global", None)] == 0.45 and sum(shares.values()) == pytest.approx(1.0)
    _, _, shares = budget_groups(regions[:3], 0.0)
    assert shares == {("global", None): 0.5, ("local", 1.0): 0.5}


def test_only_the_carrier_methods_set_a_share_aside_and_only_when_scanning():
    from meshmark.detection import SCAN_SHARE, scan_share
    from meshmark.params import Params

    assert scan_share(Params()) == scan_share(Params(method="local")) == SCAN_SHARE > 0
    assert scan_share(Params(method="global")) == scan_share(Params(method="salient")) == 0
    assert scan_share(Params(radius_scan=False)) == 0


def _two_sheets(n: int = 60, gap: float = 0.01):
    """Two parallel unit squares of n×n vertices, ``gap`` apart: every ball inside holds both."""
    u = np.linspace(0.0, 1.0, n)
    x, y = np.meshgrid(u, u, indexing="ij")
    sheet = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    quads = np.column_stack([a, a + n, a + n + 1, a + 1])
    F = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    V = np.vstack([sheet, sheet + [0.0, 0.0, gap]])
    return V, np.vstack([F, F[:, ::-1] + n * n])


def test_the_starts_are_fixed_points_and_cover_those_plain_shifts_reach(sphere):
    # the scan follows fixed points: Newton from a few shifts brings every start onto one (or it
    # is dropped as crawling); every start that 300 plain shifts bring to rest is among them
    V, F, geom = sphere
    r = 0.15 * geom.diagonal
    C = mean_shift(geom, V[::7], r, tol=1e-4, iters=100)
    P = scan._fixed_points(geom, C, r, 0.7)
    assert 0 < len(P) < len(C)
    step = np.linalg.norm(mean_shift(geom, P, r, tol=0.0, iters=1) - P, axis=1)
    assert step.max() <= scan.CRAWL * r
    C300 = mean_shift(geom, C, r, tol=1e-9, iters=300)
    still = np.linalg.norm(mean_shift(geom, C300, r, tol=0.0, iters=1) - C300, axis=1) <= 1e-9 * r
    assert still.sum() > 0.5 * len(C)
    near = np.linalg.norm(C300[still][:, None] - P[None], axis=2).min(axis=1)
    assert near.max() < 1e-4 * r


def test_radii_where_the_surface_folds_into_the_ball_are_scanned():
    # every ball around the middle of two close sheets holds twice what a flat disc at the mean
    # vertex density would: the level whose disc is too small but whose balls hold the payload
    # must be followed (a flat-disc rule skipped the level of casting's carriers)
    V, F = _two_sheets()
    g = geometry(V, F)
    search = scan_search(search_for((0.1, 0.22)), (0.1, 0.22))
    held = g.area > 0
    density = held.sum() / g.area[held].sum()
    r = 0.125 * g.diagonal
    half = np.sqrt(search.radius_step)
    disc = density * np.pi * (half * r) ** 2
    C, radii = scan_starts(g, search, min_capacity=1.5 * disc)
    at = np.isclose(radii, r)
    assert at.any()
    cap, _ = ball_capacities(g, C[at], half * r)
    assert (cap >= 1.5 * disc).all()
