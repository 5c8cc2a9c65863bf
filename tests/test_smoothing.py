"""Tests of meshmark.smoothing: the analysis surface's smoothing step and its solver routes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation
from shapes import bumpy, icosphere

import meshmark.smoothing as smoothing
from meshmark.smoothing import Smoother, analysis_surface
from meshmark.spectral import cotan_stiffness


def reference(V, F, lam):
    A = (sp.identity(len(V), format="csc") - lam * cotan_stiffness(V, F)).tocsc()
    return A, np.column_stack([spsolve(A, V[:, k]) for k in range(3)])


def test_analysis_surface_solves_the_smoothing_step_and_ignores_placement():
    V, F = bumpy(sub=3)
    S = analysis_surface(V, F, 0.7)
    A, ref = reference(V, F, 0.7)
    assert np.abs(A @ S - V).max() < 1e-10
    assert np.abs(S - ref).max() < 1e-10
    rot = Rotation.from_euler("xyz", [0.4, 1.0, -0.3]).as_matrix()
    moved = analysis_surface(3.0 * V @ rot.T + 50.0, F, 0.7)
    assert np.abs(moved - (3.0 * S @ rot.T + 50.0)).max() < 1e-9
    assert np.array_equal(analysis_surface(V, F, 0.0), V)


def test_the_fixed_pattern_holds_the_stiffness_matrix_exactly():
    V, F = bumpy(sub=2)
    U = Smoother(F, len(V), 0.5).matrix(V)
    full = (U + sp.triu(U, 1).T).toarray()
    A, _ = reference(V, F, 0.5)
    assert np.abs(full - A.toarray()).max() < 1e-12
    assert np.allclose(np.triu(full), U.toarray())


def test_refactoring_on_the_pattern_follows_the_moving_mesh():
    # one Smoother, many positions — as the embedder calls it — equals a fresh solve each time,
    # also when a cotangent becomes exactly zero (a right angle) or a face degenerates
    V, F = icosphere(3)
    sm = Smoother(F, len(V), 1.0)
    rng = np.random.default_rng(3)
    for trial in range(4):
        W = V + 0.02 * rng.normal(size=V.shape)
        if trial == 2:
            a, b, c = F[0]
            W[c] = W[a] + np.cross(W[b] - W[a], [0.3, 0.2, 0.9]) * 0.1  # a right angle at a
        if trial == 3:
            a, b, c = F[5]
            W[c] = 0.5 * (W[a] + W[b])  # a degenerate face (zero area, no stiffness)
        _, ref = reference(W, F, 1.0)
        assert np.abs(sm(W) - ref).max() < 1e-10


def test_conjugate_gradients_agree_with_the_factor_also_warm_started():
    V, F = bumpy(sub=3)
    direct = Smoother(F, len(V), 1.0, route="direct")
    cg = Smoother(F, len(V), 1.0, route="cg")
    assert np.abs(cg(V) - direct(V)).max() < 1e-9 * np.abs(V).max()
    # later calls start from the previous solution: as the embedder moves the mesh step by step
    rng = np.random.default_rng(5)
    W = V.copy()
    for _ in range(3):
        W = W + 1e-3 * rng.normal(size=V.shape)
        _, ref = reference(W, F, 1.0)
        assert np.abs(cg(W) - ref).max() < 1e-9 * np.abs(V).max()
    assert cg._last is not None and np.array_equal(cg._last[0], W)


def test_conjugate_gradients_solve_the_shape_wherever_it_lies():
    # a scan in site coordinates lies far from the origin: the residual is measured about the
    # centroid, so the surface comes out to the same tolerance of its own size as at the origin
    V, F = bumpy(sub=3)
    _, ref = reference(V, F, 1.0)
    far = np.array([3e4, -2e4, 1e4])
    S = Smoother(F, len(V), 1.0, route="cg")(V + far) - far
    size = np.linalg.norm(V.max(0) - V.min(0))
    assert np.abs(S - ref).max() < 1e-11 * size   # 2e-9 when solved about the origin


def test_conjugate_gradients_do_not_depend_on_the_thread_count():
    # the rows run in parallel in fixed blocks and every dot product is summed block by block in
    # order: one thread or two give the same bits (the embedder and the extractor must agree)
    import numba

    V, F = bumpy(sub=3)
    before = numba.get_num_threads()
    out = []
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            out.append(Smoother(F, len(V), 1.0, route="cg")(V))
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(out[0], out[1])
    _, ref = reference(V, F, 1.0)
    assert np.abs(out[0] - ref).max() < 1e-9 * np.abs(V).max()


def test_conjugate_gradients_that_do_not_converge_fall_back_to_the_factor(monkeypatch):
    V, F = bumpy(sub=2)
    direct = Smoother(F, len(V), 1.0)(V)
    monkeypatch.setattr(smoothing, "CG_MAX_ITERATIONS", 1)
    cg = Smoother(F, len(V), 1.0, route="cg")
    assert np.abs(cg(V) - direct).max() < 1e-10
    assert cg._solver is not None and cg._last is None   # the factor answered


def test_the_route_follows_the_size_unless_asked():
    V, F = icosphere(2)
    assert Smoother(F, len(V)).route == "direct"
    assert Smoother(F, smoothing.DIRECT_MAX_VERTICES + 1).route == "cg"
    assert Smoother(F, len(V), route="cg").route == "cg"
    with pytest.raises(ValueError, match="route"):
        Smoother(F, len(V), route="fast")


def test_a_smoother_built_for_another_mesh_is_not_used():
    V, F = icosphere(2)
    V2, F2 = icosphere(3)
    sm = Smoother(F, len(V), 1.0)
    _, ref = reference(V2, F2, 1.0)
    assert np.abs(analysis_surface(V2, F2, 1.0, smoother=sm) - ref).max() < 1e-10
    with pytest.raises(ValueError, match="built for"):
        sm(V2)
    # the same vertex count, other faces (the vertices relabelled): not used either
    perm = np.random.default_rng(0).permutation(len(V))
    V3, F3 = np.empty_like(V), perm[F]
    V3[perm] = V
    _, ref3 = reference(V3, F3, 1.0)
    assert np.abs(analysis_surface(V3, F3, 1.0, smoother=sm) - ref3).max() < 1e-10


@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, 3.0), st.integers(0, 2**31 - 1))
def test_smoothing_is_a_contraction_towards_the_centroid(lam, seed):
    # I − λQ with Q negative semi-definite and zero row sums: a constant field is a fixed point of
    # the step (so the centroid stays), and the spread of the vertices never grows
    V, F = icosphere(2)
    V = V + 0.05 * np.random.default_rng(seed).normal(size=V.shape)
    S = analysis_surface(V, F, lam)
    U = Smoother(F, len(V), lam).matrix(V)
    assert np.allclose(spsolve((U + sp.triu(U, 1).T).tocsc(), np.ones(len(V))), 1.0)
    assert np.allclose(S.mean(0), V.mean(0))
    dev = lambda X: np.linalg.norm(X - X.mean(0))  # noqa: E731
    assert dev(S) <= dev(V) * (1 + 1e-12)
