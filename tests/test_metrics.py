"""Surface distances against analytic truths; correlation (eq. 15) and BER."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from meshmark import attacks, metrics
from meshmark.errors import MeshmarkError

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _sphere(subdivisions=4, radius=1.0):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


# --- sampling -------------------------------------------------------------------------------------


def test_samples_lie_on_surface_and_are_area_weighted():
    # two triangles, areas 1:3 (the second is three times larger)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [5, 0, 0], [8, 0, 0], [5, 2, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    P, face = metrics.sample_surface(V, F, 40_000, seed=1, return_faces=True)
    assert np.mean(face == 1) == pytest.approx(0.75, abs=0.01)
    np.testing.assert_allclose(P[:, 2], 0.0)
    # uniform inside a triangle: the centroid of the samples is the triangle's centroid
    np.testing.assert_allclose(P[face == 0].mean(0), V[:3].mean(0), atol=0.01)
    # every sample is inside its triangle (distance to the mesh is 0)
    d = metrics._point_distances(P, V, F)
    assert d.max() < 1e-12
    np.testing.assert_array_equal(P, metrics.sample_surface(V, F, 40_000, seed=1))


# --- distances ------------------------------------------------------------------------------------


def test_hausdorff_of_mesh_with_itself_is_zero():
    V, F = _sphere(3)
    assert metrics.hausdorff_distance(V, F, V, F, n_samples=20_000) < 1e-12
    # and re-ordering does not change the surface
    V2, F2 = attacks.reorder(V, F, seed=1)
    d = metrics.surface_distances(V, F, V2, F2, n_samples=20_000)
    assert d.hausdorff < 1e-12 and d.rms < 1e-12


@pytest.mark.parametrize("scale", [1.02, 1.1, 0.8])
def test_sphere_vs_scaled_sphere_is_radius_difference(scale):
    # Fine icosphere: vertices on the unit sphere, chord sag ~ 1e-3, so both surfaces are spheres
    # up to 1e-3 and the Hausdorff distance is |r2 - r1| within that.
    V, F = _sphere(5)
    d = metrics.surface_distances(V, F, scale * V, F, n_samples=50_000, seed=3)
    assert d.hausdorff == pytest.approx(abs(scale - 1.0), abs=2e-3)
    assert d.rms == pytest.approx(abs(scale - 1.0), abs=2e-3)
    assert d.mean <= d.rms <= d.hausdorff
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert d.diagonal == pytest.approx(diag) and 3.2 < diag <= 2 * np.sqrt(3) + 1e-9
    assert d.hausdorff_relative == pytest.approx(d.hausdorff / diag)


def test_hausdorff_detects_one_moved_vertex():
    # Metro's point: a single spike is found because vertices are sampled too
    V, F = _sphere(3)
    V2 = V.copy()
    V2[17] *= 1.5
    d_with = metrics.hausdorff_distance(V, F, V2, F, n_samples=2_000, include_vertices=True)
    assert d_with == pytest.approx(0.5, rel=0.05)  # the spike tip is ~0.5 from the unit sphere mesh
    d_without = metrics.hausdorff_distance(V, F, V2, F, n_samples=2_000, include_vertices=False)
    assert d_without < d_with


def test_one_sided_distances_differ_for_a_sub_surface():
    V, F = _sphere(3)
    V2, F2 = attacks.crop_plane(V, F, 0.5, direction=[0, 0, 1.0])
    d = metrics.surface_distances(V, F, V2, F2, n_samples=20_000)
    # every point of the half lies on the whole: backward ~0; the cut-away cap is far: forward large
    assert d.backward.max < 1e-12
    assert d.forward.max > 0.9
    assert d.hausdorff == d.forward.max


def test_hausdorff_matches_noise_bound_on_real_mesh():
    path = MESHES / "bunny_npm.ply"
    if not path.exists():
        pytest.skip("shared meshes not available")
    m = trimesh.load(path, process=False)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    V2, F2 = attacks.noise(V, F, 0.5, seed=0)
    a = 0.005 * np.linalg.norm(V - V.mean(0), axis=1).mean()
    hd = metrics.hausdorff_distance(V, F, V2, F2, n_samples=20_000)
    # each vertex moves by at most a*sqrt(3); the surface can't get farther than that
    assert 0.3 * a < hd <= np.sqrt(3) * a * (1 + 1e-9)
    assert hd <= metrics.max_displacement(V, V2) * (1 + 1e-9)


def test_max_displacement():
    V = np.zeros((4, 3))
    W = V.copy()
    W[2] = [3.0, 4.0, 0.0]
    assert metrics.max_displacement(V, W) == 5.0
    with pytest.raises(MeshmarkError):
        metrics.max_displacement(V, W[:3])


def test_distance_bad_input():
    V, F = _sphere(1)
    with pytest.raises(MeshmarkError):
        metrics.hausdorff_distance(V, F, V, F, n_samples=0)
    with pytest.raises(MeshmarkError):
        metrics.hausdorff_distance(V, F + 1000, V, F)
    with pytest.raises(MeshmarkError):
        metrics.sample_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 10)


def _grid(n=24):
    """A flat unit square in z = 0, triangulated on an n × n grid; the interior vertices' mask."""
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    F = np.concatenate([np.column_stack([a, a + n + 1, a + 1]),
                        np.column_stack([a + 1, a + n + 1, a + n + 2])])
    inner = (x.ravel() > 0) & (x.ravel() < 1) & (y.ravel() > 0) & (y.ravel() < 1)
    return V, F, inner


def test_moved_surface_rms_is_exact_where_the_surface_is_flat():
    """A plane moved along its normal by t is at distance |t| both ways; vertices slid within the
    plane leave the surface where it was (distance 0, whatever the slide)."""
    V, F, inner = _grid()
    W = V + [0.0, 0.0, 0.003]
    assert metrics.moved_surface_rms(V, W, F) == pytest.approx(0.003, rel=1e-12)
    rng = np.random.default_rng(4)
    slid = V.copy()
    slid[inner, :2] += rng.uniform(-0.01, 0.01, (inner.sum(), 2))
    assert metrics.moved_surface_rms(V, slid, F) == 0.0
    assert metrics.surface_distances(V, F, slid, F, n_samples=20_000).rms < 1e-12


def test_moved_surface_rms_agrees_with_metro_on_moves_across_and_along_the_surface():
    """Small moves of a plane (random heights and slides) and of a bumpy sphere (random moves in
    every direction, as noise): within Metro's sampling error of its estimate (400k samples a
    side). On the plane the samples of the moved surface are at exactly the first-order distance
    from the original, so that side agrees to sampling error alone."""
    from shapes import bumpy

    rng = np.random.default_rng(5)
    V, F, inner = _grid()
    W = V.copy()
    W[:, 2] += rng.normal(0.0, 1e-3, V.shape[0])
    W[inner, :2] += rng.normal(0.0, 3e-3, (inner.sum(), 2))
    metro = metrics.surface_distances(V, F, W, F, n_samples=400_000, seed=2)
    from meshmark.surface import face_normals_areas

    area = face_normals_areas(W, F)[1]
    normal = face_normals_areas(V, F)[0]
    assert metrics._normal_rms(W - V, F, area, normal) == pytest.approx(metro.backward.rms, rel=0.01)
    assert metrics.moved_surface_rms(V, W, F) == pytest.approx(metro.rms, rel=0.03)

    V, F = bumpy(4, seed=6)
    size = float(np.linalg.norm(V.max(0) - V.min(0)))
    W = V + rng.normal(0.0, 2e-4 * size, V.shape)
    metro = metrics.surface_distances(V, F, W, F, n_samples=400_000, seed=3)
    assert metrics.moved_surface_rms(V, W, F) == pytest.approx(metro.rms, rel=0.03)


def test_moved_surface_rms_refuses_arrays_of_another_shape():
    V, F, _ = _grid(4)
    with pytest.raises(MeshmarkError, match="moved vertices of shape"):
        metrics.moved_surface_rms(V, V[:-1], F)
    with pytest.raises(MeshmarkError, match="moved vertices"):
        metrics.moved_surface_rms(V, np.full_like(V, np.nan), F)


# --- correlation and BER --------------------------------------------------------------------------


def test_correlation_eq15():
    rng = np.random.default_rng(0)
    w = rng.integers(0, 2, size=64)
    assert metrics.correlation(w, w) == pytest.approx(1.0)
    assert metrics.correlation(w, 1 - w) == pytest.approx(-1.0)
    # invariant to the {0,1} -> {-1,+1} relabelling
    assert metrics.correlation(w, 2 * w - 1) == pytest.approx(1.0)
    w2 = w.copy()
    w2[:8] = 1 - w2[:8]
    expect = np.corrcoef(w, w2)[0, 1]
    assert metrics.correlation(w, w2) == pytest.approx(expect)
    # independent random bits: near 0
    r = [metrics.correlation(w, rng.integers(0, 2, size=64)) for _ in range(200)]
    assert abs(np.mean(r)) < 0.05


def test_correlation_zero_variance_is_zero():
    w = np.array([1, 0, 1, 1, 0])
    assert metrics.correlation(w, np.ones(5)) == 0.0
    assert metrics.correlation(np.ones(5), w) == 0.0
    assert metrics.correlation(np.ones(5), np.ones(5)) == 0.0
    assert metrics.correlation(np.full(5, 0.1), np.full(5, 0.1)) == 0.0
    with pytest.raises(MeshmarkError):
        metrics.correlation(w, w[:4])
    with pytest.raises(MeshmarkError):
        metrics.correlation([np.nan, 1.0], [1.0, 0.0])


def test_bit_error_rate():
    w = np.array([1, 0, 1, 1, 0, 0, 1, 0])
    assert metrics.bit_error_rate(w, w) == 0.0
    assert metrics.bit_error_rate(w, 1 - w) == 1.0
    w2 = w.copy()
    w2[[0, 3]] ^= 1
    assert metrics.bit_error_rate(w, w2) == 0.25
    erased = np.zeros(8, dtype=bool)
    erased[[5, 6]] = True
    assert metrics.bit_error_rate(w, w2, erased) == 0.5
    assert metrics.bit_error_rate(w, w2, erased, erasure_cost=0.5) == pytest.approx(3 / 8)
    with pytest.raises(MeshmarkError):
        metrics.bit_error_rate(w, w2, [0, 1])
