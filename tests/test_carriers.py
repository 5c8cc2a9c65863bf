"""Tests of meshmark.carriers: per-mesh geometry, partner pairs, local and global carriers, tail
weights (the tapered-ball kernels themselves: test_balls.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from shapes import bumpy, icosphere

from meshmark.balls import mean_shift, pair_fixed_point
from meshmark.carriers import (
    global_carrier,
    local_carrier,
    tail_mean,
    tail_weights,
)
from meshmark.errors import MeshmarkError
from meshmark.mesh import component_labels, surface_diagonal
from meshmark.search import (
    LocalSearch,
    find_pairs,
    pair_stability,
)
from meshmark.surface import face_normals_areas, geometry, vertex_areas_normals


def test_geometry_areas_and_normals_on_the_sphere():
    V, F = icosphere(4)
    g = geometry(V, F)
    assert g.total_area == pytest.approx(4 * np.pi, rel=5e-3)
    assert np.allclose(np.linalg.norm(g.normal, axis=1), 1.0)
    # outward: the vertex normal of a unit sphere is the position itself
    assert np.min(np.einsum("ij,ij->i", g.normal, V)) > 0.999
    assert g.diagonal == pytest.approx(2 * np.sqrt(3), rel=1e-2)


def test_vertex_sums_are_bit_for_bit_those_of_bincount():
    # the one-pass kernel against the numpy definition, with a degenerate face and an
    # unreferenced vertex: the embedder's steps must not depend on which computed them
    V, F = bumpy(sub=3)
    V = np.vstack([V, [[9.0, 9.0, 9.0]]])          # unreferenced
    F = F.copy()
    F[7] = [F[7, 0], F[7, 1], F[7, 1]]              # degenerate (zero area)
    n = len(V)
    fn, fa = face_normals_areas(V, F)
    area = np.bincount(F.ravel(), weights=np.repeat(fa / 3.0, 3), minlength=n)
    vec = np.repeat(fn * fa[:, None], 3, axis=0)
    acc = np.column_stack([np.bincount(F.ravel(), weights=vec[:, k], minlength=n)
                           for k in range(3)])
    a, normal, va = vertex_areas_normals(V, F, vector=True)
    assert np.array_equal(a, area) and np.array_equal(va, acc / 3.0)
    assert a[-1] == 0 and np.array_equal(normal[-1], np.zeros(3))
    assert np.allclose(np.linalg.norm(normal[:-1], axis=1), 1.0)
    labels = component_labels(F, n)
    assert surface_diagonal(V, F, labels=labels) == surface_diagonal(V, F)


def test_zero_area_mesh_is_refused():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    with pytest.raises(MeshmarkError, match="zero surface area"):
        geometry(V, np.array([[0, 1, 2]]))


def test_packed_kernels_sum_the_same_vertices_in_the_same_order(bumpy_pair):
    # the kernels read the grid's vertices in cell order (Geometry.packed); through the original
    # arrays and the grid's order they must give the same fixed points, bit for bit
    from meshmark.balls import _mean_shift_many, _pair_many

    _, _, g, (c, p, R) = bumpy_pair
    lo, cell, dims, start, order = g.grid
    starts = g.V[:: max(len(g.V) // 40, 1)]
    plain = _mean_shift_many(g.V, g.area, lo, cell, dims, start, order, starts, 0.3 * R, 0.7,
                             50, 1e-9)
    assert np.array_equal(mean_shift(g, starts, 0.3 * R, iters=50), plain, equal_nan=True)
    jitter = np.random.default_rng(1).normal(scale=0.05 * R, size=(8, 3))
    ref = _pair_many(g.V, g.area, lo, cell, dims, start, order, c + jitter, p + jitter, 1.0,
                     1.0, 0.7, 40, 1e-11, 10)
    got = pair_fixed_point(g, c + jitter, p + jitter, gamma=1.0, beta=1.0, iters=40, plain=10)
    assert all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True))
    assert ref[3].any()


def _some_pair(g):
    c, p, R = find_pairs(g)
    assert len(c) > 0
    st = pair_stability(g, c, p, R)
    i = int(np.argmax(st - 1e-3 * R / g.diagonal))  # the most stable, then the smallest
    return c[i], p[i], R[i]


@pytest.fixture(scope="module")
def bumpy_pair():
    V, F = bumpy()
    g = geometry(V, F)
    return V, F, g, _some_pair(g)


def test_pair_is_a_joint_fixed_point(bumpy_pair):
    V, F, g, (c, p, R) = bumpy_pair
    s = LocalSearch()
    assert R == pytest.approx(s.gamma * np.linalg.norm(c - p), rel=1e-9)
    C = mean_shift(g, np.array([c, p]), R, tol=1e-13, iters=5)
    assert np.linalg.norm(C[0] - c) < 1e-8 * R
    assert np.linalg.norm(C[1] - p) < 1e-8 * R


def test_pair_follows_rotation_scaling_and_translation(bumpy_pair):
    V, F, g, (c, p, R) = bumpy_pair
    rot = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    s, shift = 3.7, np.array([5.0, -2.0, 11.0])

    def tf(x):
        return s * (x @ rot.T) + shift

    g2 = geometry(tf(V), F)
    c2, p2, R2, ok = pair_fixed_point(g2, tf(c)[None] + 0.02 * s, tf(p)[None] - 0.02 * s,
                                      gamma=1.0, beta=1.0)
    assert ok[0]
    assert R2[0] == pytest.approx(s * R, rel=1e-7)
    assert np.linalg.norm(c2[0] - tf(c)) < 1e-7 * s * R


def test_pair_is_untouched_by_a_crop_that_leaves_both_balls_whole(bumpy_pair):
    V, F, g, (c, p, R) = bumpy_pair
    # keep only the faces inside a ball that holds both carrier balls with a margin
    m = 0.5 * (c + p)
    keep = np.linalg.norm(V - m, axis=1) < 0.5 * np.linalg.norm(c - p) + 1.2 * R
    faces = keep[F].all(axis=1)
    assert 0.05 < 1 - faces.mean()  # the crop removes a real part of the mesh
    used = np.unique(F[faces])
    remap = np.full(len(V), -1)
    remap[used] = np.arange(used.size)
    g2 = geometry(V[used], remap[F[faces]])
    c2, p2, R2, ok = pair_fixed_point(g2, c[None] + 0.05 * R, p[None] - 0.05 * R, gamma=1.0,
                                      beta=1.0)
    assert ok[0]
    assert abs(R2[0] - R) < 1e-9 * R
    assert np.linalg.norm(c2[0] - c) < 1e-9 * R
    # and the carrier itself (vertices, weights, origin, range) is the same
    a, b = local_carrier(g, c, p, R), local_carrier(g2, c2[0], p2[0], R2[0])
    assert np.array_equal(V[a.vertices], V[used][b.vertices])
    assert np.allclose(a.origin, b.origin, atol=1e-9 * R)
    assert np.allclose(a.rho_range, b.rho_range, rtol=1e-9)


def test_core_anchored_carrier_keeps_its_geometry_when_a_crop_takes_part_of_its_reading_ball(
        bumpy_pair):
    # reach 2: the bins are read over B(c, 2R), the axis, origin and range come from B(c, R) alone
    V, F, g, (c, p, R) = bumpy_pair
    full = local_carrier(g, c, p, R, reach=2.0)
    d = np.linalg.norm(V[full.vertices] - c, axis=1)
    assert d.max() > 1.5 * R                      # it reads beyond its core
    assert np.array_equal(full.movable, d <= 0.7 * 2 * R)
    # a plane through the reading ball, outside the core and the partner's ball: drops real weight
    n = np.cross(c - p, [0.3, 0.7, 0.1])
    n /= np.linalg.norm(n)
    keep = (V - c) @ n < 1.15 * R
    faces = keep[F].all(axis=1)
    used = np.unique(F[faces])
    remap = np.full(len(V), -1)
    remap[used] = np.arange(used.size)
    g2 = geometry(V[used], remap[F[faces]])
    cut = local_carrier(g2, c, p, R, reach=2.0)
    lost = 1 - full.weights[np.isin(full.vertices, used)].sum() / full.weights.sum()
    assert lost > 0.03
    assert np.allclose(cut.origin, full.origin, atol=1e-12 * R)
    assert np.allclose(cut.axis, full.axis, atol=1e-12)
    assert np.allclose(cut.rho_range, full.rho_range, rtol=1e-12)
    assert set(map(tuple, V[used][cut.vertices])) < set(map(tuple, V[full.vertices]))
    # reach 1 (the ball is the core): the same cut moves its geometry — what reach is for
    one, one_cut = local_carrier(g, c, p, 2 * R), local_carrier(g2, c, p, 2 * R)
    assert not np.allclose(one.rho_range, one_cut.rho_range, rtol=1e-6)


def test_local_carrier_weights_taper_and_origin_is_behind_the_surface():
    V, F = icosphere(5)
    g = geometry(V, F)
    c = mean_shift(g, np.array([[0.0, 0.0, 1.0]]), 0.5, tol=1e-12, iters=2000)[0]
    car = local_carrier(g, c, c + [0.5, 0, 0], 0.5)
    d = np.linalg.norm(V[car.vertices] - c, axis=1) / 0.5
    assert d.max() < 1.0
    core = d <= 0.7
    assert np.array_equal(car.movable, core)
    assert np.all(car.weights[~core] < car.weights[core].max())
    assert car.axis @ [0, 0, 1] > 0.999          # the mean normal of a polar cap points up
    assert car.origin[2] < c[2] - 0.49            # o = c − h·R·n̂ with h = 1
    lo, hi = car.rho_range
    rho = car.norms(V)
    assert rho.min() <= lo < hi <= rho.max()


def test_global_carrier_is_the_area_centroid():
    V, F = icosphere(4)
    g = geometry(V + [1.0, 2.0, 3.0], F)
    car = global_carrier(g)
    assert np.allclose(car.origin, [1, 2, 3], atol=1e-3)
    assert car.capacity == pytest.approx(len(V), rel=0.05)


def test_tail_weights_reproduce_tail_mean():
    rng = np.random.default_rng(0)
    x, w = rng.normal(size=200), rng.uniform(0.1, 2.0, 200)
    for q in (0.02, 0.1, 0.5, 1.0):
        for upper in (False, True):
            take = tail_weights(x, w, q, upper)
            assert take.sum() == pytest.approx(q * w.sum())
            assert tail_mean(x, w, q, upper) == pytest.approx((take * x).sum() / take.sum())
    assert tail_mean(x, w, 1.0, False) == pytest.approx((w * x).sum() / w.sum())
    assert tail_mean(x, w, 0.1, True) > tail_mean(x, w, 0.1, False)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 2000), seed=st.integers(0, 2**32 - 1), ties=st.booleans(),
       q=st.sampled_from([0.0, 0.02, 0.1, 0.5, 1.0]), upper=st.booleans())
def test_tail_weights_sort_only_the_tail_as_a_full_stable_sort_would(n, seed, ties, q, upper):
    # the tail is selected by a partition and only it is sorted: the weights taken are those of
    # a stable sort of every element (equal values in index order), also with ties and zeros
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n)
    if ties:
        x = np.round(x, 1)
    w = rng.uniform(0.0, 2.0, n) * (rng.uniform(size=n) > 0.1)
    order = np.argsort(-x if upper else x, kind="stable")
    ws = w[order]
    cum = np.cumsum(ws)
    ref = np.zeros(n)
    ref[order] = np.minimum(ws, np.maximum(q * w.sum() - (cum - ws), 0.0))
    assert np.array_equal(tail_weights(x, w, q, upper), ref)
