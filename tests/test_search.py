"""Tests of meshmark.search: the blind search for local carriers (on the proxy, finished on the
mesh), its stability checks and the embedder's choice."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
from shapes import bumpy

from meshmark import attacks
from meshmark.balls import ball, mean_shift, pair_fixed_point
from meshmark.carriers import local_carrier
from meshmark.detection import search_for
from meshmark.search import (
    LocalSearch,
    _mirrored_pairs,
    choose_carriers,
    find_pairs,
    most_separated,
    pair_stability,
    proxy_geometry,
    readable_floor,
    search_stability,
)
from meshmark.surface import geometry


def test_mirrored_pairs_solve_each_pair_once_and_match_the_full_solve():
    # the search starts every pair of modes both ways; with β = 1 the track from (c', c) mirrors
    # the one from (c, c'), so half the rows are derived — the rows, their order and the fixed
    # points must be those of solving every row (to rounding)
    V, F = bumpy(sub=4)
    g = geometry(V, F)
    D = g.diagonal
    C = mean_shift(g, V[::97], 0.12 * D, tol=1e-6, iters=100)
    C = C[np.all(np.isfinite(C), axis=1)][:12]
    ii, jj = np.nonzero(~np.eye(len(C), dtype=bool))       # every ordered pair, both ways
    a, b = C[ii], C[jj]
    a, b = np.vstack([a, a[:3] + 1e-3 * D]), np.vstack([b, b[:3]])   # rows without a mirror too
    kw = dict(gamma=1.0, beta=1.0, plain=20, iters=35)
    full = pair_fixed_point(g, a, b, **kw)
    half = _mirrored_pairs(g, a, b, **kw)
    assert np.array_equal(full[3], half[3]) and full[3].sum() >= 10
    ok = full[3]
    for x, y in zip(full[:3], half[:3], strict=True):
        assert np.allclose(x[ok], y[ok], rtol=0, atol=1e-12 * D)
    # a row and its mirror get mirrored results exactly
    n = len(C)
    k, m = 1 * (n - 1), 0        # rows (1, 0) and (0, 1)
    assert np.array_equal(half[0][k], half[1][m]) and np.array_equal(half[1][k], half[0][m])
    # β ≠ 1 is not symmetric: every row solved
    assert np.array_equal(_mirrored_pairs(g, a, b, gamma=1.0, beta=1.2, plain=20, iters=35)[0],
                          pair_fixed_point(g, a, b, gamma=1.0, beta=1.2, plain=20, iters=35)[0],
                          equal_nan=True)


def test_find_pairs_recovers_whole_carriers_after_a_plane_cut():
    # Blind recovery is not complete (see benchmarks/bench_carriers.py for the rates on real
    # meshes); what must hold is that carriers a cut leaves whole are found again exactly.
    V, F = bumpy(sub=4)
    g = geometry(V, F)
    c, p, R = find_pairs(g)
    st = pair_stability(g, c, p, R)
    stable = st >= 0.875
    assert stable.sum() >= 3
    V2, F2, vmap = attacks.crop_plane(V, F, 0.3, direction=[0, 0, 1], return_map=True)
    kept = np.zeros(len(V), bool)
    kept[vmap] = True
    g2 = geometry(V2, F2)
    c2, p2, R2 = find_pairs(g2)
    whole = found = 0
    for i in np.flatnonzero(stable):
        if kept[ball(g, c[i], R[i])].all() and kept[ball(g, p[i], R[i])].all():
            whole += 1
            err = np.min(np.linalg.norm(c2 - c[i], axis=1) + np.abs(R2 - R[i]))
            found += err < 1e-7 * g.diagonal
    assert whole >= 1
    assert found >= 1


@pytest.fixture(scope="module")
def bumpy_search():
    V, F = bumpy(sub=4)
    g = geometry(V, F)
    s = LocalSearch()
    return (g, s, *find_pairs(g, s))


def test_search_stability_finds_its_own_pairs_and_not_arbitrary_points(bumpy_search):
    g, s, c, p, R = bumpy_search
    # phase 1.0 is the search itself: every pair it returns is found again
    assert np.all(search_stability(g, c[:20], R[:20], s, phases=(1.0,)) == 1.0)
    # a point that is no fixed point is found by no search
    assert search_stability(g, c[:1] + 0.05 * g.diagonal, R[:1], s).item() == 0.0
    st = search_stability(g, c, R, s)
    assert st.shape == R.shape and np.all((st >= 0) & (st <= 1))
    assert (st == 1.0).sum() >= 3  # the wide shell reaches most pairs whatever the grid's phase


def test_search_stability_keeps_its_shifted_searches_for_the_next_call(bumpy_search, monkeypatch):
    g, s, c, p, R = bumpy_search
    import meshmark.search as search_module
    calls = []
    real = search_module.find_pairs
    monkeypatch.setattr(search_module, "find_pairs",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    found: dict = {}
    first = search_stability(g, c[:10], R[:10], s, found=found)
    second = search_stability(g, c[10:20], R[10:20], s, found=found)
    assert len(calls) == 1 and len(found) == 1   # one shifted search for both calls
    np.testing.assert_array_equal(np.concatenate([first, second]),
                                  search_stability(g, c[:20], R[:20], s))


def test_choose_carriers_orders_filters_and_separates(bumpy_search):
    g, s, c, p, R = bumpy_search
    band = (0.1, 0.3)
    for order in ("smallest", "largest"):
        sel = choose_carriers(g, c, p, R, s, radius_band=band, separation=1.2, order=order,
                              min_capacity=200)
        assert sel.size >= 2
        r = R[sel]
        assert np.all(np.diff(r) >= 0) if order == "smallest" else np.all(np.diff(r) <= 0)
        assert np.all((r > band[0] * g.diagonal) & (r < band[1] * g.diagonal))
        for i in sel:
            assert local_carrier(g, c[i], p[i], float(R[i])).capacity >= 200
        for a in range(sel.size):
            for b in range(a):
                assert (np.linalg.norm(c[sel[a]] - c[sel[b]])
                        > 1.2 * min(R[sel[a]], R[sel[b]]))


def test_choose_carriers_keeps_away_from_carriers_chosen_before(bumpy_search):
    g, s, c, p, R = bumpy_search
    kw = dict(radius_band=(0.1, 0.3), separation=1.2, min_capacity=200)
    first = choose_carriers(g, c, p, R, s, **kw)
    assert first.size >= 2
    taken = first[:1]
    # the avoided carrier's radius as given (here its own): candidates within 1.2 × the smaller
    # of the two radii of its centre are out, itself included
    sel = choose_carriers(g, c, p, R, s, avoid=(c[taken], R[taken]), **kw)
    assert taken[0] not in sel and sel.size >= 1
    for i in sel:
        assert np.linalg.norm(c[i] - c[taken[0]]) > 1.2 * min(R[i], R[taken[0]])
    # an avoided carrier far away changes nothing
    far = (c[taken] + 10 * g.diagonal, R[taken])
    assert np.array_equal(choose_carriers(g, c, p, R, s, avoid=far, **kw), first)


def test_readable_floor_and_choose_carriers_min_bins(bumpy_search):
    # 2^-b below 1e-6 / readings, 2 bits spare, never above the payload
    assert readable_floor(1, 64, 1e-6) == 20 + 2
    assert readable_floor(500, 64, 1e-6) == 29 + 2
    assert readable_floor(10**9, 32, 1e-6) == 32
    g, s, c, p, R = bumpy_search
    kw = dict(radius_band=(0.1, 0.3), separation=1.2, min_capacity=200, n_bins=32)
    first = choose_carriers(g, c, p, R, s, **kw)
    assert first.size >= 1
    assert np.array_equal(choose_carriers(g, c, p, R, s, min_bins=1, **kw), first)
    assert choose_carriers(g, c, p, R, s, min_bins=33, **kw).size == 0   # more bins than exist


def test_two_reaches_read_each_pair_at_the_reaches_whose_radii_hold_it():
    band = (0.1, 0.25)
    both = search_for(band, (2.0, 1.0))
    # one search spans both reaches' pair radii; each reach's reading radii are the band's
    assert both.radius_min == search_for(band, 2.0).radius_min
    assert both.radius_max == search_for(band, 1.0).radius_max
    for r in (1.0, 2.0):
        lo, hi = both.pair_radii(r)
        assert (lo * r, hi * r) == pytest.approx((0.7 * band[0], 1.7 * band[1]))
    D = 2.0
    R = D * np.array([0.01, 0.05, 0.08, 0.15, 0.3, 0.5])
    split = dict(both.readings(R, D))
    # reach 2 reads pair radii up to 1.7 × 0.25 / 2, and every smaller one; reach 1 from
    # 0.7 × 0.1 up, and every larger one; the radii both hold are read twice
    assert split[2.0].tolist() == [0, 1, 2, 3]
    assert split[1.0].tolist() == [2, 3, 4, 5]
    # one reach reads every pair
    assert [i.tolist() for _, i in search_for(band, 1.0).readings(R, D)] == [list(range(6))]


def test_radii_only_a_larger_reach_reads_are_skipped_when_too_small_for_a_carrier(bumpy_search):
    g, s, c, p, R = bumpy_search
    # pair radii from radius_min read at reach 2, from 2 × radius_min at reach 1 too
    two = replace(s, reaches=(2.0, 1.0))
    held = g.area > 0
    density = held.sum() / g.area[held].sum()
    radii = g.diagonal * s.radius_min * s.radius_step ** np.arange(4)
    assert radii[3] < 2 * radii[0] < radii[3] * s.radius_step   # the 4th radius reach 2 only
    # a vertex count that the reach-2 balls of the first three grid radii hold under a quarter of
    need = 4 * density * np.pi * (2 * radii[2]) ** 2 * 0.99
    stages = []
    c2, _, R2 = find_pairs(g, two, min_vertices=need, progress=stages.append)
    assert 0 < len(R2) < len(R)
    # the radii searched give the full search's pairs (the grid's radii are independent)
    for ci, ri in zip(c2, R2, strict=True):
        assert (np.linalg.norm(c - ci, axis=1) + np.abs(R - ri)).min() < 1e-9 * g.diagonal
    n_r = int(np.floor(np.log(s.radius_max / s.radius_min) / np.log(s.radius_step))) + 1
    assert [st for st in stages if st.startswith("radius ")] == [
        f"radius {k}/{n_r}" for k in range(1, n_r + 1)]          # every radius is still counted
    # the radii the smallest reach reads are searched however many vertices a carrier needs
    c3, _, R3 = find_pairs(g, two, min_vertices=1e12)
    assert 0 < len(R3) < len(R2)


def test_the_search_reports_its_progress_counted(bumpy_search):
    g, s, c, p, R = bumpy_search
    stages = []
    c2, _, R2 = find_pairs(g, s, progress=stages.append)
    n_r = int(np.floor(np.log(s.radius_max / s.radius_min) / np.log(s.radius_step))) + 1
    assert stages[:n_r] == [f"radius {k}/{n_r}" for k in range(1, n_r + 1)]
    assert re.fullmatch(r"finishing \d+ pairs on the mesh", stages[-1])
    assert np.array_equal(R2, R)                     # listening changes nothing
    heard = []
    choose_carriers(g, c, p, R, s, radius_band=(0.1, 0.3), min_search_stability=1.0,
                    progress=heard.append)
    assert re.fullmatch(r"restarting \d+ candidates", heard[0])
    assert any(h.startswith("searching again for") and "radius 1/" in h for h in heard[1:])


def test_proxy_keeps_area_and_first_moment_and_ball_means():
    V, F = bumpy(sub=5)
    g = geometry(V, F)
    h = 0.02 * g.diagonal
    pg = proxy_geometry(g, h)
    assert len(pg.V) < len(V) / 3
    assert pg.total_area == pytest.approx(g.total_area, rel=1e-12)
    assert np.allclose((pg.area[:, None] * pg.V).sum(0), (g.area[:, None] * g.V).sum(0),
                       atol=1e-10)
    # a ball of radius R ≫ h: its tapered mean moves by a small fraction of h only
    starts = V[::997]
    R = 0.15 * g.diagonal
    one = mean_shift(g, starts, R, iters=1)
    two = mean_shift(pg, starts, R, iters=1)
    assert np.nanmax(np.linalg.norm(one - two, axis=1)) < 0.1 * h


def test_proxy_search_returns_exact_fixed_points_of_the_mesh(bumpy_search):
    g, s, c, p, R = bumpy_search
    assert s.proxy_cell > 0 and len(R) > 10
    for i in range(len(R)):
        C = mean_shift(g, np.array([c[i], p[i]]), float(R[i]), tol=1e-13, iters=1)
        assert np.linalg.norm(C[0] - c[i]) < 1e-8 * R[i]
        assert np.linalg.norm(C[1] - p[i]) < 1e-8 * R[i]


def test_proxy_search_finds_the_stable_pairs_the_full_search_finds(bumpy_search):
    g, s, c, p, R = bumpy_search

    full = replace(s, proxy_cell=0.0)
    c0, p0, R0 = find_pairs(g, full)
    band = np.flatnonzero((R0 > 0.1 * g.diagonal) & (R0 < 0.3 * g.diagonal))
    stable = band[pair_stability(g, c0[band], p0[band], R0[band], full) >= 0.875]
    assert stable.size >= 5
    d = np.linalg.norm(c0[stable][:, None] - c[None], axis=2) + np.abs(R0[stable][:, None] - R[None])
    assert (d.min(axis=1) < 1e-6 * g.diagonal).mean() >= 0.8


def _brute_most_separated(conflict):
    n = conflict.shape[0]
    best = ()
    for mask in range(1 << n):
        idx = [i for i in range(n) if mask >> i & 1]
        if len(idx) > len(best) and not conflict[np.ix_(idx, idx)].any():
            best = tuple(idx)
    return len(best)


@pytest.mark.parametrize("seed", range(30))
def test_most_separated_is_a_maximum_independent_set(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 13))
    A = rng.random((n, n)) < rng.uniform(0.1, 0.7)
    conflict = np.triu(A, 1)
    conflict = conflict | conflict.T
    sel = most_separated(conflict)
    assert not conflict[np.ix_(sel, sel)].any()
    assert sel.size == _brute_most_separated(conflict)
    assert np.all(np.diff(sel) > 0)


def test_most_separated_prefers_the_first_among_equals_and_beats_greedy():
    # a path 0-1-2-3: greedy from 0 takes {0, 2}; {1, 3} is as large, {0, 2} comes first
    path = np.zeros((4, 4), bool)
    for a in range(3):
        path[a, a + 1] = path[a + 1, a] = True
    assert most_separated(path).tolist() == [0, 2]
    # a star with its centre first: greedy takes the centre alone, the best is the 4 leaves
    star = np.zeros((5, 5), bool)
    star[0, 1:] = star[1:, 0] = True
    assert most_separated(star).tolist() == [1, 2, 3, 4]
    # out of budget: the greedy answer, still conflict-free
    assert most_separated(star, budget=0).tolist() == [0]
