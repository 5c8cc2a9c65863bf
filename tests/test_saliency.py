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
