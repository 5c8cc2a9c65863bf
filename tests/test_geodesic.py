"""Fast Marching geodesics: analytic truths (sphere, plane), exact geodesics, labels, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from meshmark.errors import MeshmarkError
from meshmark.geodesic import fast_marching

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


@pytest.fixture(scope="module")
def sphere5():
    m = trimesh.creation.icosphere(subdivisions=5)
    V = np.asarray(m.vertices, dtype=np.float64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    F = np.asarray(m.faces, dtype=np.int64)
    assert V.shape[0] == 10242
    return V, F


def _sphere_errors(V, F, update, source=0):
    d, lab = fast_marching(V, F, [source], update=update)
    true = np.arccos(np.clip(V @ V[source], -1.0, 1.0))
    far = true > 0.05
    rel = np.abs(d[far] - true[far]) / true[far]
    assert np.all(np.isfinite(d)) and np.all(lab == 0)
    return rel.mean(), rel.max()


def test_sphere_default_update_accuracy(sphere5):
    V, F = sphere5
    mean, mx = _sphere_errors(V, F, "point")
    print(f"icosphere(5), point update: mean {100 * mean:.3f} %, max {100 * mx:.3f} %")
    assert mean <= 0.0025
    assert mx <= 0.03
    # the default is the point-source update
    d_default, _ = fast_marching(V, F, [0])
    d_point, _ = fast_marching(V, F, [0], update="point")
    np.testing.assert_array_equal(d_default, d_point)


def test_sphere_kimmel_sethian_matches_geometry_central(sphere5):
    import potpourri3d as pp3d  # a dev dependency: missing is a failure, not a silent skip
    V, F = sphere5
    ks_mean, ks_max = _sphere_errors(V, F, "kimmel-sethian")
    d = pp3d.MeshFastMarchingDistanceSolver(V, F).compute_distance([[(0, [])]])
    true = np.arccos(np.clip(V @ V[0], -1.0, 1.0))
    far = true > 0.05
    rel = np.abs(d[far] - true[far]) / true[far]
    print(f"KS mean {100 * ks_mean:.3f} % max {100 * ks_max:.3f} %; "
          f"geometry-central FMM mean {100 * rel.mean():.3f} % max {100 * rel.max():.3f} %")
    assert ks_mean <= rel.mean() * 1.01
    assert ks_max <= rel.max() * 1.01
    pt_mean, pt_max = _sphere_errors(V, F, "point")
    assert pt_mean < ks_mean / 3 and pt_max < ks_max / 3


def _obtuse_grid(nx, ny, width=2.0):
    """Flat lattice with every other row shifted by half a step: all triangles are isosceles with
    an apex angle of 2 * atan(0.5 / 0.3) = 118 degrees (obtuse)."""
    h = width / nx
    k = 0.3 * h
    pts, index = [], {}
    for j in range(ny + 1):
        for i in range(nx + 1):
            index[i, j] = len(pts)
            pts.append(((i + 0.5 * (j % 2)) * h - width / 2, j * k - ny * k / 2, 0.0))
    faces = []
    for j in range(ny):
        for i in range(nx):
            a, b = index[i, j], index[i + 1, j]
            c, d = index[i, j + 1], index[i + 1, j + 1]
            if j % 2 == 0:  # row j+1 shifted right
                faces += [(a, b, c), (b, d, c)]
            else:  # row j shifted right
                faces += [(a, d, c), (a, b, d)]
    return np.array(pts), np.array(faces, dtype=np.int64)


def _grid_errors(V, F, update):
    src = int(np.argmin(np.linalg.norm(V, axis=1)))
    d, _ = fast_marching(V, F, [src], update=update)
    true = np.linalg.norm(V - V[src], axis=1)
    far = true > 0.1
    rel = np.abs(d[far] - true[far]) / true[far]
    return rel.mean(), rel.max()


@pytest.mark.parametrize("update", ["point", "kimmel-sethian"])
def test_flat_obtuse_grid_euclidean_and_converges(update):
    V, F = _obtuse_grid(40, 134)
    # sanity: the triangulation really is obtuse
    e = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F[:, [2, 0, 1]]], axis=2) ** 2
    assert np.all(np.max(e, 1) > np.sum(e, 1) - np.max(e, 1))
    mean1, max1 = _grid_errors(V, F, update)
    V2, F2 = _obtuse_grid(80, 268)
    mean2, max2 = _grid_errors(V2, F2, update)
    print(f"{update}: mean {100 * mean1:.3f} -> {100 * mean2:.3f} %, "
          f"max {100 * max1:.3f} -> {100 * max2:.3f} %")
    if update == "point":  # the default: exact for a planar point source up to the edge fallbacks
        assert max1 <= 0.01 and max2 <= 0.01
    else:  # first-order planar fronts: within 1 % on average, worst near the source
        assert mean1 <= 0.01 and mean2 <= 0.01
        assert max2 < max1
    assert mean2 < mean1


def test_bunny_against_exact_geodesics():
    import pygeodesic.geodesic as pygeodesic  # a dev dependency: missing fails, not skips
    path = MESHES / "bunny_12942v.ply"
    if not path.exists():
        pytest.skip("shared test mesh missing")
    m = trimesh.load(path, process=False)
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    src = 0
    exact, _ = pygeodesic.PyGeodesicAlgorithmExact(V, F.astype(np.int32)).geodesicDistances(
        np.array([src]), None)
    diag = np.linalg.norm(V.max(0) - V.min(0))
    far = exact > 0.02 * diag
    for update in ("point", "kimmel-sethian"):
        d, _ = fast_marching(V, F, [src], update=update)
        rel = np.abs(d[far] - exact[far]) / exact[far]
        print(f"bunny {update}: mean {100 * rel.mean():.3f} %, max {100 * rel.max():.3f} %")
        assert np.all(np.isfinite(d))
        assert rel.mean() < (0.01 if update == "point" else 0.02)


def test_multi_source_is_min_of_single_sources(sphere5):
    V, F = sphere5
    sources = [0, 500, 7000, 9000]
    d, lab = fast_marching(V, F, sources)
    singles = np.stack([fast_marching(V, F, [s])[0] for s in sources])
    assert np.array_equal(d[sources], np.zeros(4)) and np.array_equal(lab[sources], np.arange(4))
    srt = np.sort(singles, axis=0)
    clear = (srt[1] - srt[0]) > 0.02  # not near a Voronoi boundary
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(lab[clear], np.argmin(singles, axis=0)[clear])
    np.testing.assert_allclose(d[clear], srt[0][clear], rtol=1e-5)
    # near boundaries the per-label fronts may lose their triangle updates: bounded by edge paths
    assert np.all(d >= srt[0] - 1e-9) and np.all(d <= srt[0] * 1.01 + 1e-9)


@pytest.mark.parametrize("update", ["point", "kimmel-sethian"])
def test_independent_of_vertex_and_face_order(sphere5, update):
    V, F = sphere5
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(V))  # new vertex i is old vertex perm[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    F2 = inv[F][rng.permutation(len(F))]
    F2 = np.roll(F2, 1, axis=1)  # rotate corners, orientation kept
    sources = [10, 2000, 5000]
    d1, l1 = fast_marching(V, F, sources, update=update)
    d2, l2 = fast_marching(V[perm], F2, inv[sources], update=update)
    np.testing.assert_array_equal(l2[inv], l1)
    np.testing.assert_allclose(d2[inv], d1, rtol=1e-12, atol=0)


def test_max_distance_truncates():
    m = trimesh.creation.icosphere(subdivisions=3)
    V, F = m.vertices, m.faces
    full, _ = fast_marching(V, F, [0])
    d, lab = fast_marching(V, F, [0], max_distance=1.0)
    inside = full <= 1.0
    np.testing.assert_array_equal(d[inside], full[inside])
    assert np.all(np.isinf(d[~inside])) and np.all(lab[~inside] == -1)
    assert np.all(lab[inside] == 0)


def test_unreachable_component_and_isolated_vertex():
    a = trimesh.creation.icosphere(subdivisions=2)
    V = np.vstack([a.vertices, a.vertices + 5.0, [[10.0, 10.0, 10.0]]])
    F = np.vstack([a.faces, a.faces + len(a.vertices)])
    d, lab = fast_marching(V, F, [0])
    n0 = len(a.vertices)
    assert np.all(np.isfinite(d[:n0])) and np.all(lab[:n0] == 0)
    assert np.all(np.isinf(d[n0:])) and np.all(lab[n0:] == -1)
    d, lab = fast_marching(V, F, [len(V) - 1, 0])  # the isolated vertex as a source
    assert d[-1] == 0.0 and lab[-1] == 0 and np.all(lab[:n0] == 1)


@pytest.mark.parametrize(
    "sources, msg",
    [([], "non-empty"), ([0, 10**6], "out of range"), ([-1], "out of range"),
     ([3, 5, 3], "duplicate"), ([0.5], "integer"), ([[0, 1]], "1-D")],
)
def test_bad_sources(sources, msg):
    m = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(MeshmarkError, match=msg):
        fast_marching(m.vertices, m.faces, sources)


def test_bad_arguments():
    m = trimesh.creation.icosphere(subdivisions=1)
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    with pytest.raises(MeshmarkError, match="update"):
        fast_marching(V, F, [0], update="heat")
    with pytest.raises(MeshmarkError, match="max_distance"):
        fast_marching(V, F, [0], max_distance=np.nan)
    Vn = V.copy()
    Vn[3, 1] = np.nan
    with pytest.raises(MeshmarkError, match="NaN"):
        fast_marching(Vn, F, [0])
    with pytest.raises(MeshmarkError, match="out of range"):
        fast_marching(V, F + 1000, [0])
    with pytest.raises(MeshmarkError, match="shape"):
        fast_marching(V[:, :2], F, [0])


@pytest.mark.parametrize("update", ["point", "kimmel-sethian"])
def test_zero_length_edges_and_zero_area_faces(update):
    m = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(m.vertices).copy()
    F = np.asarray(m.faces)
    # collapse an edge geometrically: zero-length edge, two zero-area faces
    a, b = F[0, 0], F[0, 1]
    V[b] = V[a]
    # and flatten a further triangle onto a line: its third corner at the midpoint of an edge
    c0, c1, c2 = F[100]
    V[c2] = 0.5 * (V[c0] + V[c1])
    # plus a face that repeats a vertex index
    F = np.vstack([F, [[a, a, c0]]])
    d, lab = fast_marching(V, F, [a], update=update)
    assert not np.any(np.isnan(d))
    assert np.all(np.isfinite(d)) and np.all(lab == 0)
    assert d[b] == 0.0
    d2, _ = fast_marching(V, F, [c0], update=update)
    assert np.isfinite(d2).all()
    assert d2[c2] == pytest.approx(np.linalg.norm(V[c2] - V[c0]), rel=1e-12)


def test_collinear_strip():
    # A, B, C on a line (zero-area face A B C) and D above B
    V = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0]])
    F = np.array([[0, 1, 3], [1, 2, 3], [0, 1, 2]])
    for update in ("point", "kimmel-sethian"):
        d, lab = fast_marching(V, F, [0], update=update)
        np.testing.assert_allclose(d, [0, 1, 2, np.sqrt(2)], rtol=1e-12)
        assert np.all(lab == 0)
