"""Tests of meshmark.saliency: ADF (eq. 5) and salient points."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from meshmark.errors import MeshmarkError
from meshmark.saliency import SalientPoints, adf, maxima_persistence, salient_points
from meshmark.spectral import eigenpairs

DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
AMPS = np.array([0.30, 0.32, 0.34, 0.36, 0.38, 0.40])


def bumpy_sphere(sub=5, sigma=0.25):
    m = trimesh.creation.icosphere(subdivisions=sub)
    V = np.asarray(m.vertices)
    rad = 1.0 + sum(a * np.exp(-np.sum((V - d) ** 2, axis=1) / (2 * sigma**2))
                    for a, d in zip(AMPS, DIRS, strict=True))
    return V * rad[:, None], np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def bumpy():
    V, F = bumpy_sphere()
    return V, F, salient_points(V, F)


def test_six_bumps_six_points_at_tips(bumpy):
    V, F, s = bumpy
    assert isinstance(s, SalientPoints)
    assert len(s.indices) == 6
    tips = DIRS * (1 + AMPS)[:, None]
    d = np.linalg.norm(s.positions[:, None, :] - tips[None], axis=2)
    # each point is at a distinct tip, within ~2 edge lengths (edge ~ 0.04 at subdivision 5)
    assert sorted(d.argmin(axis=1)) == list(range(6))
    assert d.min(axis=1).max() < 0.08
    assert np.all(np.diff(s.adf) <= 0)  # ordered by ADF descending
    assert s.indices.dtype == np.int64 and s.positions.shape == (6, 3)
    np.testing.assert_array_equal(s.positions, V[s.indices])


def test_rigid_motion_and_scale_invariance(bumpy):
    V, F, s = bumpy
    R = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    V2 = 3.7 * V @ R.T + np.array([10.0, -4.0, 2.5])
    s2 = salient_points(V2, F)
    assert set(s2.indices.tolist()) == set(s.indices.tolist())
    np.testing.assert_allclose(np.sort(s2.adf), np.sort(s.adf), rtol=1e-6)


def test_adf_sphere_is_constant_and_matches_heat_trace():
    m = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    lam, H = eigenpairs(V, F, 25)
    f = adf(lam, H, 0.5)
    # on the round sphere K_t(x, x) is the same everywhere: (1/4pi) sum (2l+1) exp(-l(l+1) t/2)
    l_ = np.arange(5)  # 25 eigenpairs = l <= 4
    expect = np.sum((2 * l_ + 1) * np.exp(-0.5 * l_ * (l_ + 1) / 2)) / (4 * np.pi)
    assert np.std(f) / np.mean(f) < 0.01
    np.testing.assert_allclose(np.mean(f), expect, rtol=0.005)


def test_adf_uses_first_nonzero_eigenvalue():
    lam = np.array([0.0, 1e-17, 2.0, 4.0])
    H = np.eye(4)
    np.testing.assert_allclose(adf(lam, H, 1.0), [1.0, 1.0, np.exp(-1.0), np.exp(-2.0)])
    with pytest.raises(MeshmarkError):
        adf(np.zeros(3), np.eye(3), 1.0)
    with pytest.raises(MeshmarkError):
        adf(lam, H, -1.0)


def test_persistence_on_a_path():
    # path graph 0-1-2-3-4 as degenerate triangles is awkward; use a triangle strip
    F = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4]])
    f = np.array([5.0, 1.0, 2.0, 0.0, 4.0, 3.0])  # maxima at 0 (global) and 4
    idx, pers = maxima_persistence(F, f)
    assert idx.tolist() == [0, 4]
    np.testing.assert_allclose(pers, [5.0, 2.0])  # 4 merges into 0's component at f=2


def test_plateau_gives_one_maximum():
    F = np.array([[0, 1, 2], [1, 3, 2]])
    f = np.array([1.0, 1.0, 0.0, 0.5])
    idx, _ = maxima_persistence(F, f)
    assert idx.tolist() == [0]


def test_count_parameter_and_json(bumpy):
    V, F, _ = bumpy
    s = salient_points(V, F, n_points=3)
    assert len(s.indices) == 3
    d = s.to_dict()
    assert len(d["points"]) == 3 and set(d["points"][0]) >= {"index", "position", "adf"}


def test_bad_params(bumpy):
    V, F, _ = bumpy
    with pytest.raises(MeshmarkError):
        salient_points(V, F, n_points=0)
    with pytest.raises(MeshmarkError):
        salient_points(V, F, t=0.0)


def grid_square(n=31):
    """Unit square [0, 1]^2 in the z = 0 plane, n x n vertices, alternating diagonals."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c, d = a + n, a + n + 1, a + 1
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return V, F.astype(np.int64)


def test_dirichlet_eigenvalues_of_unit_square():
    from meshmark.saliency import _boundary_vertices

    V, F = grid_square(31)
    lam, H = eigenpairs(V, F, 6, dirichlet=_boundary_vertices(F))
    expect = np.pi**2 * np.array([2, 5, 5, 8, 10, 10])  # pi^2 (m^2 + n^2), m, n >= 1
    np.testing.assert_allclose(lam, expect, rtol=0.03)
    bnd = _boundary_vertices(F)
    assert np.all(H[bnd] == 0.0)
    # the same call with a boolean mask gives the same spectrum
    mask = np.zeros(len(V), bool)
    mask[bnd] = True
    np.testing.assert_allclose(eigenpairs(V, F, 6, dirichlet=mask)[0], lam, rtol=1e-8)


def test_mixed_kernel_cancels_the_cut():
    # Flat square: K_N(x,x) = K0 + K0(x, x*) rises to ~2 K0 at a straight edge, K_D falls to 0;
    # their mean is ~K0 = 1 / (4 pi tau) everywhere away from the corners (method of images).
    from meshmark.saliency import _boundary_vertices, heat_diagonal

    V, F = grid_square(31)
    tau = 0.004
    kn = heat_diagonal(*eigenpairs(V, F, 150), tau)
    kd = heat_diagonal(*eigenpairs(V, F, 150, dirichlet=_boundary_vertices(F)), tau)
    mixed = 0.5 * (kn + kd)
    k0 = 1.0 / (4 * np.pi * tau)
    mid = np.abs(V[:, 1] - 0.5) < 1e-9  # a line across the square, from edge to edge
    edge, centre = mid & (V[:, 0] < 1e-9), mid & (np.abs(V[:, 0] - 0.5) < 1e-9)
    assert kn[edge][0] / kn[centre][0] > 1.6  # Neumann: the cut is a strong maximum
    line = mixed[mid]
    assert np.max(np.abs(line / k0 - 1)) < 0.12  # mixed: flat across the edge


def test_crop_of_bumpy_sphere_keeps_the_surviving_tips(bumpy):
    V, F, s = bumpy
    keep_v = V[:, 2] < 0.35  # cut off the +z bump and part of the four side bumps' upper halves
    keep_f = keep_v[F].all(1)
    used = np.unique(F[keep_f])
    remap = np.full(len(V), -1)
    remap[used] = np.arange(used.size)
    V2, F2 = V[used], remap[F[keep_f]]
    tips = DIRS * (1 + AMPS)[:, None]
    alive = tips[:, 2] < 0.35
    for boundary in ("mixed", "neumann"):
        s2 = salient_points(V2, F2, boundary=boundary, n_points=5)
        d = np.linalg.norm(s2.positions[:, None, :] - tips[None, alive], axis=2)
        found = (d.min(axis=0) < 0.1).sum()
        if boundary == "mixed":
            assert found == alive.sum()  # all five surviving tips, nothing on the cut
            assert np.all(s2.positions[:, 2] < 0.25)
        else:
            # Neumann spends most of its five points on the cut's rim (measured: 1 tip of 5)
            assert found < alive.sum()
            assert (s2.positions[:, 2] > 0.3).sum() >= 2
    # eq. 5 as written (Neumann) puts points on the cut rim, which the mixed kernel avoids
    s_n = salient_points(V2, F2, boundary="neumann", n_points=6, min_persistence=0.0)
    assert np.any(s_n.positions[:, 2] > 0.3)


def test_snap_gives_same_vertex_after_small_ripple(bumpy):
    V, F, s = bumpy
    import trimesh as _t

    N = _t.Trimesh(V, F, process=False).vertex_normals
    e = np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).mean()
    r = np.linalg.norm(V - V.mean(0), axis=1)
    dg = np.linalg.norm(V.max(0) - V.min(0))
    V2 = V + N * (0.0015 * dg * np.sin(2 * np.pi * r / (2 * e)))[:, None]
    s2 = salient_points(V2, F)
    assert set(s2.indices.tolist()) == set(s.indices.tolist())
    # argmax rule still returns the raw maxima (a different path): points near the centroid ones
    sa = salient_points(V, F, snap="argmax")
    d = np.linalg.norm(sa.positions[:, None] - s.positions[None], axis=2).min(1)
    assert d.max() < 0.1


def test_bad_boundary_and_snap(bumpy):
    V, F, _ = bumpy
    with pytest.raises(MeshmarkError):
        salient_points(V, F, boundary="robin")
    with pytest.raises(MeshmarkError):
        salient_points(V, F, snap="nearest")
    with pytest.raises(MeshmarkError):
        salient_points(V, F, snap_radius=0.0)
