"""Tests of meshmark.embedding: the per-vertex joint step and the local embedding."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import given
from hypothesis import strategies as st
from shapes import bumpy

from meshmark.balls import mean_shift
from meshmark.embedding import (
    CarrierSpec,
    _sorted_union,
    _sym3_inverse,
    clip_slides,
    embed_local,
    measure,
    move_directions,
    push,
    read_carrier,
    slide_limits,
    solve_step,
)
from meshmark.search import choose_carriers, find_pairs
from meshmark.smoothing import analysis_surface
from meshmark.surface import geometry

KW = dict(gamma=1.0, beta=1.0, taper_start=0.7, range_quantiles=(0.02, 0.9))


@pytest.fixture(scope="module")
def mesh_and_pairs():
    V, F = bumpy(5)
    g = geometry(V, F)
    c, p, R = find_pairs(g)
    order = np.argsort(-R)
    return V, F, g, c[order], p[order], R[order]


def test_solve_step_is_cho_radial_move_for_one_carrier(mesh_and_pairs):
    V, F, g, c, p, R = mesh_and_pairs
    car, _ = measure(g, CarrierSpec(c[0], p[0], R[0]), **KW)
    bits = np.random.default_rng(1).integers(0, 2, 16)
    d, u = push(V, car, bits, 0.1, min_count=3, variant="mean")
    assert np.abs(d).max() > 0
    # one carrier: Cho's radial move, scaled by 1/(1 + ε); vertices of no carrier stay put
    x = solve_step(len(V), [(car.vertices, u, d, np.ones(d.size))], eps=0.02)
    assert np.allclose(x[car.vertices], (d / 1.02)[:, None] * u, atol=1e-15)
    others = np.setdiff1d(np.arange(len(V)), car.vertices)
    assert not x[others].any()


def test_the_per_vertex_inverses_are_the_matrices_inverses():
    # cofactors instead of LAPACK's batched LU: the metric εI + Σ t u uᵀ (u unit, tapers t ≤ 1,
    # up to a dozen overlapping carriers) is symmetric positive definite with a condition number
    # of at most (ε + 12)/ε, where the two agree to rounding
    rng = np.random.default_rng(4)
    for eps, k in ((0.02, 3), (0.2, 12), (0.02, 12)):
        u = rng.normal(size=(500, k, 3))
        u /= np.linalg.norm(u, axis=2)[..., None]
        t = rng.uniform(size=(500, k))
        M = eps * np.eye(3) + np.einsum("nk,nki,nkj->nij", t, u, u)
        X = _sym3_inverse(M)
        assert np.abs(np.einsum("nij,njk->nik", M, X) - np.eye(3)).max() < 1e-12
        np.testing.assert_allclose(X, np.linalg.inv(M), rtol=0, atol=1e-12 * np.abs(X).max())
        assert np.array_equal(X, np.swapaxes(X, 1, 2))


def test_solve_step_meets_independent_demands_with_least_norm():
    # per vertex, two carriers in independent directions: u_j·x = d_j for both (ε → 0), and x lies
    # in span(u_1, u_2) — the least-norm solution, no motion along u_1 × u_2 (to ε·cond rounding)
    rng = np.random.default_rng(2)
    n = 50
    u1, u2 = rng.normal(size=(2, n, 3))
    u1 /= np.linalg.norm(u1, axis=1)[:, None]
    u2 /= np.linalg.norm(u2, axis=1)[:, None]
    d1, d2 = rng.normal(size=(2, n))
    idx = np.arange(n)
    x = solve_step(n, [(idx, u1, d1, np.ones(n)), (idx, u2, d2, np.ones(n))], eps=1e-8)
    np.testing.assert_allclose(np.einsum("ij,ij->i", u1, x), d1, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", u2, x), d2, atol=1e-6)
    normal = np.cross(u1, u2)
    assert np.abs(np.einsum("ij,ij->i", normal, x)).max() < 1e-6


def _unit(x):
    return x / np.linalg.norm(x, axis=1)[:, None]


@pytest.mark.parametrize("tau", [1.0, 0.5, 0.1, 0.01])
def test_move_directions_change_the_norm_as_asked_at_least_cost(tau):
    rng = np.random.default_rng(7)
    u, n = _unit(rng.normal(size=(200, 3))), _unit(rng.normal(size=(200, 3)))
    u[:5] = n[:5]                      # along the normal: nothing to slide along
    w = move_directions(u, n, tau)
    np.testing.assert_allclose(np.einsum("ij,ij->i", u, w), 1.0, rtol=1e-12)

    def cost(x):                       # xᵀ (n nᵀ + τ (I − n nᵀ)) x
        across = np.einsum("ij,ij->i", n, x)
        return across**2 + tau * (np.einsum("ij,ij->i", x, x) - across**2)

    # any other move with the same norm change costs more: w + z, u·z = 0
    for _ in range(5):
        z = rng.normal(size=(200, 3))
        z -= np.einsum("ij,ij->i", z, u)[:, None] * u
        assert (cost(w + 1e-3 * z) >= cost(w) - 1e-12).all()
    assert np.linalg.norm(w, axis=1).max() <= (1 + tau) / (2 * np.sqrt(tau)) + 1e-12
    np.testing.assert_allclose(w[:5], u[:5], atol=1e-12)
    if tau == 1.0:
        assert w is u or np.array_equal(w, u)          # Cho's radial move
    else:                                               # the surface moves less across
        across = np.abs(np.einsum("ij,ij->i", n, w))
        assert (across <= np.abs(np.einsum("ij,ij->i", n, u)) + 1e-12).all()
    # a vertex without a normal (isolated) moves radially
    np.testing.assert_allclose(move_directions(u[:3], np.zeros((3, 3)), tau), u[:3], atol=1e-12)


def test_slide_limits_are_a_fraction_of_the_smallest_triangle_height():
    # a right triangle with legs 1 and 2 (twice its area: 2): the corner at the right angle sees
    # the hypotenuse √5 at height 2/√5, the other two the legs 2 and 1 at heights 1 and 2
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [5, 5, 5]])
    F = np.array([[0, 1, 2]])
    lim = slide_limits(V, F, fraction=1.0)
    np.testing.assert_allclose(lim[:3], [2 / np.sqrt(5), 1.0, 2.0])
    assert np.isinf(lim[3])                     # a vertex of no face is not limited


def test_clipped_slides_keep_the_move_across_and_flip_no_triangle():
    V, F = bumpy(3)
    normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    from meshmark.surface import vertex_areas_normals
    n = vertex_areas_normals(V, F)[1]
    rng = np.random.default_rng(4)
    slide = rng.normal(size=V.shape)
    slide -= np.einsum("ij,ij->i", slide, n)[:, None] * n
    slide *= 0.2                                # far more than an edge: flips many triangles
    across = 1e-3 * rng.normal(size=len(V))[:, None] * n
    W = clip_slides(V + slide + across, V, n, slide_limits(V, F))
    d = W - V
    np.testing.assert_allclose(np.einsum("ij,ij->i", d, n)[:, None] * n, across, atol=1e-15)
    after = np.cross(W[F[:, 1]] - W[F[:, 0]], W[F[:, 2]] - W[F[:, 0]])
    assert (np.einsum("ij,ij->i", normals, after) > 0).all()
    unclipped = V + slide + across
    flipped = np.cross(unclipped[F[:, 1]] - unclipped[F[:, 0]],
                       unclipped[F[:, 2]] - unclipped[F[:, 0]])
    assert (np.einsum("ij,ij->i", normals, flipped) < 0).any()   # the test's slides did flip


def test_embed_local_reads_back_every_bin_of_every_kept_carrier():
    V, F = bumpy(5, seed=5)
    g = geometry(analysis_surface(V, F), F)
    D = g.diagonal
    c, p, R = find_pairs(g)
    sel = choose_carriers(g, c, p, R, radius_band=(0.1, 0.25), separation=1.2)
    assert len(sel) >= 2
    specs = [CarrierSpec(c[i], p[i], R[i]) for i in sel[:3]]
    bits = np.random.default_rng(2).integers(0, 2, 32)
    stages = []
    res = embed_local(V, F, bits, specs, strength=0.1, min_count=5, progress=stages.append)
    assert len(res.specs) >= 2, f"kept {len(res.specs)} of {len(specs)}"
    # the progress callback hears every joint step, counted
    assert len(stages) >= res.steps and stages[0].endswith("step 1")
    assert res.V.shape == V.shape and not np.shares_memory(res.V, V)
    g2 = geometry(analysis_surface(res.V, F), F)
    for spec in res.specs:
        car, again = measure(g2, spec, **KW)
        # the spec is a fixed point of the marked mesh: the extractor lands on it
        assert np.linalg.norm(again.centre - spec.centre) < 1e-7 * D
        r = read_carrier(res.V, car, 32, min_count=5, variant="mean", strength=0.1)
        signed = np.where(bits == 1, r.margin, -r.margin)[~r.erased]
        assert (~r.erased).sum() >= 24
        assert signed.min() >= 0.5
    # unmarked, the same carriers read about half their bits wrong
    car0, _ = measure(g, specs[0], **KW)
    r0 = read_carrier(V, car0, 32, min_count=5, variant="mean", strength=0.1)
    assert 4 <= int((r0.bits != bits)[~r0.erased].sum()) <= 28
    assert np.linalg.norm(res.V - V, axis=1).max() < 0.01 * D
    # local carriers move radially whatever the tangent cost (it turns the global carrier's moves)
    again = embed_local(V, F, bits, specs, strength=0.1, min_count=5, tangent_cost=0.1)
    np.testing.assert_array_equal(again.V, res.V)


def test_an_unpaired_carrier_is_measured_at_its_own_radius(mesh_and_pairs):
    V, F, g, c, p, R = mesh_and_pairs
    r = float(R[0])
    spec = CarrierSpec(c[0] + 0.05 * r, c[0] + 0.05 * r, r, paired=False)
    car, again = measure(g, spec, **KW)
    # the mean-shift fixed point of B(c, r), re-solved from the spec's centre, at the same radius
    assert not again.paired and again.radius == r
    np.testing.assert_array_equal(again.partner, again.centre)
    shifted = mean_shift(g, again.centre[None], r, iters=1)[0]
    assert np.linalg.norm(shifted - again.centre) < 1e-9 * r
    np.testing.assert_array_equal(car.centre, again.centre)
    assert car.radius == r and car.vertices.size > 0


def _ball_mean(geom, c, R, taper_start=0.7):
    d = np.linalg.norm(geom.V - c, axis=1) / R
    w = geom.area * np.clip((1.0 - d) / (1.0 - taper_start), 0.0, 1.0)
    return (w[:, None] * geom.V).sum(0) / w.sum()


def test_mean_rows_are_the_first_order_change_of_the_ball_mean(mesh_and_pairs):
    # δm = Σ_v J_v δv_v against central differences of the tapered ball mean (areas held), for a
    # random small field: the rim band's weight change included (without it the error is ~100×)
    from dataclasses import replace as dc_replace

    from meshmark.embedding import mean_rows

    V, F, g, c, p, R = mesh_and_pairs
    idx, J = mean_rows(g, c[0], R[0], 0.7)
    assert idx.size > 50
    X = np.random.default_rng(5).normal(size=V.shape) * 1e-6 * R[0]
    predicted = np.einsum("vij,vj->i", J, X[idx])
    plus = _ball_mean(dc_replace(g, V=g.V + X), c[0], R[0])
    minus = _ball_mean(dc_replace(g, V=g.V - X), c[0], R[0])
    numeric = (plus - minus) / 2
    assert np.linalg.norm(predicted - numeric) <= 1e-4 * np.linalg.norm(numeric)
    band_free = np.einsum("vj->j", (np.asarray([np.trace(j) / 3 for j in J])[:, None] * X[idx]))
    assert np.linalg.norm(band_free - numeric) > 10 * np.linalg.norm(predicted - numeric)


def test_held_solve_keeps_the_ball_means_and_is_the_least_change(mesh_and_pairs):
    # with holds, Σ_v J_v x_v = 0 for each held ball, and x is the M-weighted least change to the
    # free step that does so: against a dense KKT solve of the same problem
    from meshmark.embedding import mean_rows

    V, F, g, c, p, R = mesh_and_pairs
    car, _ = measure(g, CarrierSpec(c[0], p[0], R[0]), **KW)
    bits = np.random.default_rng(1).integers(0, 2, 16)
    d, u = push(V, car, bits, 0.1, min_count=3, variant="mean")
    pushes = [(car.vertices, u, d, np.ones(d.size))]
    holds = [mean_rows(g, c[0], R[0], 0.7), mean_rows(g, p[0], R[0], 0.7)]
    n = len(V)
    free = solve_step(n, pushes, eps=0.2)
    x = solve_step(n, pushes, eps=0.2, holds=holds)
    for idx, J in holds:
        assert np.abs(np.einsum("vij,vj->i", J, x[idx])).max() < 1e-12 * np.abs(x).max()
        assert np.abs(np.einsum("vij,vj->i", J, free[idx])).max() > 1e-6 * np.abs(free).max()
    # dense KKT on the held vertices (elsewhere x = free): min (x − free)ᵀ M (x − free), A x = 0
    S = np.unique(np.concatenate([idx for idx, _ in holds]))
    pos = {v: i for i, v in enumerate(S)}
    k = len(S)
    blocks = np.broadcast_to(0.2 * np.eye(3), (k, 3, 3)).copy()
    for v, uu in zip(car.vertices, u, strict=True):
        if v in pos:
            blocks[pos[v]] += np.outer(uu, uu)
    M = sp.block_diag(list(blocks), format="csr")
    A = sp.lil_matrix((6, 3 * k))
    for j, (idx, J) in enumerate(holds):
        for v, Jv in zip(idx, J, strict=True):
            A[3 * j:3 * j + 3, 3 * pos[v]:3 * pos[v] + 3] = Jv
    A = A.tocsr()
    K = sp.bmat([[M, A.T], [A, None]], format="csc")
    rhs = np.concatenate([M @ free[S].ravel(), np.zeros(6)])
    kkt = spla.spsolve(K, rhs)[:3 * k].reshape(k, 3)
    assert np.allclose(x[S], kkt, atol=1e-9 * np.abs(free).max())
    rest = np.setdiff1d(np.arange(n), S)
    assert np.array_equal(x[rest], free[rest])


@given(st.integers(1, 300).flatmap(lambda n: st.tuples(
    st.just(n), st.lists(st.lists(st.integers(0, n - 1), max_size=40), max_size=4))))
def test_the_sorted_union_is_numpys_unique(case):
    # solve_step's touched vertices by a mask: the same array np.unique returns, dtype included
    n, arrays = case
    got = _sorted_union(n, [np.asarray(a, dtype=np.int64) for a in arrays])
    want = np.unique(np.concatenate([np.asarray(a, dtype=np.int64) for a in arrays]
                                    + [np.empty(0, np.int64)]))
    assert got.dtype == want.dtype and np.array_equal(got, want)
