"""Tests of meshmark.spectral: eq. 1-3 against analytic truths."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from meshmark.errors import MeshmarkError
from meshmark.spectral import cotan_stiffness, eigenpairs, lumped_mass


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=5)  # 10242 vertices, unit radius
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    lam, H = eigenpairs(V, F, 16)
    return V, F, lam, H


def test_sphere_eigenvalues_l_l_plus_1(sphere):
    V, F, lam, _ = sphere
    assert len(V) >= 10000
    # multiplicities 1, 3, 5, 7 of l(l+1) = 0, 2, 6, 12
    expect = np.repeat([0.0, 2.0, 6.0, 12.0], [1, 3, 5, 7])
    assert abs(lam[0]) < 1e-8
    np.testing.assert_allclose(lam[1:], expect[1:], rtol=0.01)
    # the gap between groups is real (the multiplicity is not 2 or 4)
    assert lam[4] > 1.5 * lam[3] and lam[9] > 1.5 * lam[8]


def test_sphere_d_orthonormal_and_sign(sphere):
    V, F, lam, H = sphere
    D = lumped_mass(V, F)
    np.testing.assert_allclose(H.T @ (D @ H), np.eye(H.shape[1]), atol=1e-10)
    piv = np.argmax(np.abs(H), axis=0)
    assert np.all(H[piv, np.arange(H.shape[1])] > 0)
    assert np.all(np.diff(lam) >= 0)


def test_stiffness_symmetric_zero_rows_nsd():
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    Q = cotan_stiffness(V, F)
    assert abs(Q - Q.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(Q.sum(axis=1)).ravel(), 0.0, atol=1e-10)
    x = np.random.default_rng(1).normal(size=len(V))
    assert x @ (Q @ x) < 0  # negative semi-definite (sign convention of eq. 3)
    assert Q.diagonal().max() <= 0


def test_hand_computed_triangle():
    # right triangle (0,0,0), (2,0,0), (0,1,0): area 1
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    D = lumped_mass(V, F).diagonal()
    np.testing.assert_allclose(D, [1 / 3] * 3)  # eq. 2: |t| / 3
    Q = cotan_stiffness(V, F).toarray()
    # angle at v0 is 90 deg (cot 0), at v1: cot = 2/1, at v2: cot = 1/2
    # edge (1,2) is opposite v0, (0,2) opposite v1, (0,1) opposite v2; boundary: one angle each
    np.testing.assert_allclose(Q[1, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(Q[0, 2], 2.0 / 2)
    np.testing.assert_allclose(Q[0, 1], 0.5 / 2)
    np.testing.assert_allclose(np.diag(Q), [-1.25, -0.25, -1.0])


def test_lumped_mass_is_the_faces_thirds_bit_for_bit():
    # the kernel adds each face's sixth of its doubled area to its corners in np.bincount's
    # order over F.ravel(): the same bits as the array formula, and a third of the areas in sum
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    V = np.asarray(m.vertices) + np.random.default_rng(2).normal(scale=0.01, size=m.vertices.shape)
    F = np.asarray(m.faces, dtype=np.int64)
    P0 = V[F[:, 0]]
    dbl = np.linalg.norm(np.cross(V[F[:, 1]] - P0, V[F[:, 2]] - P0), axis=1)
    ref = np.bincount(F.ravel(), weights=np.repeat(dbl / 6.0, 3), minlength=len(V))
    assert np.array_equal(lumped_mass(V, F).diagonal(), ref)
    assert lumped_mass(V, F).diagonal().sum() == pytest.approx(0.5 * dbl.sum())


def test_deterministic_bitwise(sphere):
    V, F, lam, H = sphere
    lam2, H2 = eigenpairs(V, F, 16)
    assert np.array_equal(lam, lam2) and np.array_equal(H, H2)


def test_components_and_open_mesh():
    a = trimesh.creation.icosphere(subdivisions=3)
    b = trimesh.creation.icosphere(subdivisions=3)
    V = np.vstack([a.vertices, b.vertices * 2 + [5, 0, 0]])
    F = np.vstack([a.faces, b.faces + len(a.vertices)]).astype(np.int64)
    lam, _ = eigenpairs(V, F, 6)
    assert np.sum(lam < 1e-8) == 2
    assert lam[2] > 1e-3
    # open mesh: a hemisphere-like cap has a zero eigenvalue once and finite spectrum
    keep = a.vertices[:, 2] > 0
    Fo = a.faces[keep[a.faces].all(1)]
    lam_o, H_o = eigenpairs(a.vertices, Fo, 5)
    assert np.sum(lam_o < 1e-8) == 1 and np.all(np.isfinite(H_o))
    # unreferenced vertices get zero rows, not spurious zero eigenvalues
    assert np.all(H_o[~np.isin(np.arange(len(a.vertices)), Fo)] == 0)


def test_near_degenerate_triangles_no_nan():
    m = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(m.vertices).copy()
    F = np.asarray(m.faces, dtype=np.int64)
    # collapse one vertex almost onto its neighbour, and add an exactly degenerate sliver
    V[F[0, 0]] = V[F[0, 1]] + 1e-13
    F = np.vstack([F, [F[5, 0], F[5, 0], F[5, 1]]])
    Q = cotan_stiffness(V, F)
    assert np.all(np.isfinite(Q.data))
    lam, H = eigenpairs(V, F, 8)
    assert np.all(np.isfinite(lam)) and np.all(np.isfinite(H))


def test_bad_input():
    m = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(MeshmarkError):
        eigenpairs(m.vertices, m.faces, len(m.vertices))
    with pytest.raises(MeshmarkError):
        cotan_stiffness(m.vertices, m.faces + 1000)
    V = np.asarray(m.vertices).copy()
    V[0, 0] = np.nan
    with pytest.raises(MeshmarkError):
        lumped_mass(V, m.faces)
