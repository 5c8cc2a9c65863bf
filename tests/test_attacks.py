"""Each attack does what it says, returns new arrays and is deterministic for a seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from meshmark import attacks
from meshmark.errors import MeshmarkError

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _sphere(subdivisions=4):
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _torus():
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=48,
                               minor_sections=24)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _area(V, F):
    return float(attacks._face_areas(V, F).sum())


def _canonical_faces(F):
    """Faces as a set-comparable array: each face rolled so its smallest index is first."""
    F = np.asarray(F)
    k = np.argmin(F, axis=1)
    cols = (np.arange(3)[None, :] + k[:, None]) % 3
    R = np.take_along_axis(F, cols, axis=1)
    return R[np.lexsort(R.T[::-1])]


@pytest.fixture(scope="module")
def sphere():
    return _sphere()


ALL_ATTACKS = [
    ("similarity", lambda V, F, s: attacks.similarity(V, F, seed=s)),
    ("noise", lambda V, F, s: attacks.noise(V, F, 0.5, seed=s)),
    ("noise_g", lambda V, F, s: attacks.noise(V, F, 0.5, distribution="gaussian", seed=s)),
    ("smooth", lambda V, F, s: attacks.smooth(V, F, 5)),
    ("quantize", lambda V, F, s: attacks.quantize(V, F, 8)),
    ("simplify", lambda V, F, s: attacks.simplify(V, F, 0.3, seed=s)),
    ("simplify_q", lambda V, F, s: attacks.simplify(V, F, 0.3, method="qslim", seed=s)),
    ("midpoint", lambda V, F, s: attacks.subdivide(V, F)),
    ("loop", lambda V, F, s: attacks.subdivide(V, F, scheme="loop")),
    ("crop_plane", lambda V, F, s: attacks.crop_plane(V, F, 0.3, seed=s)),
    ("crop_ball", lambda V, F, s: attacks.crop_ball(V, F, 0.5, seed=s)),
    ("reorder", lambda V, F, s: attacks.reorder(V, F, seed=s)),
    ("mirror", lambda V, F, s: attacks.mirror(V, F, axis=s % 3)),
    ("flip_faces", lambda V, F, s: attacks.flip_faces(V, F)),
    ("stretch", lambda V, F, s: attacks.stretch(V, F, 2.0, axis=s % 3)),
    ("taubin", lambda V, F, s: attacks.taubin(V, F, 3)),
    ("cluster", lambda V, F, s: attacks.cluster(V, F, 40)),
    ("unweld", lambda V, F, s: attacks.unweld(V, F)),
    ("flip_edges", lambda V, F, s: attacks.flip_edges(V, F, 0.3, seed=s)),
]


@pytest.mark.parametrize("name,fn", ALL_ATTACKS, ids=[a[0] for a in ALL_ATTACKS])
def test_pure_deterministic_and_well_formed(sphere, name, fn):
    V, F = sphere
    V0, F0 = V.copy(), F.copy()
    V.flags.writeable = False  # any in-place write would raise
    F.flags.writeable = False
    try:
        Va, Fa = fn(V, F, 7)
        Vb, Fb = fn(V, F, 7)
    finally:
        V.flags.writeable = True
        F.flags.writeable = True
    np.testing.assert_array_equal(V, V0)
    np.testing.assert_array_equal(F, F0)
    np.testing.assert_array_equal(Va, Vb)
    np.testing.assert_array_equal(Fa, Fb)
    assert Va.dtype == np.float64 and Va.ndim == 2 and Va.shape[1] == 3
    assert Fa.dtype == np.int64 and Fa.ndim == 2 and Fa.shape[1] == 3
    assert Fa.min() >= 0 and Fa.max() < len(Va)
    assert np.all(np.isfinite(Va))
    assert not np.shares_memory(Va, V) and not np.shares_memory(Fa, F)
    # every output vertex is referenced (no orphan vertices)
    assert np.unique(Fa).size == len(Va)


@pytest.mark.parametrize("name", ["similarity", "noise", "crop_plane", "crop_ball", "reorder",
                                  "flip_edges"])
def test_seed_matters(sphere, name):
    fn = dict(ALL_ATTACKS)[name]
    V, F = sphere
    Va, Fa = fn(V, F, 1)
    Vb, Fb = fn(V, F, 2)
    assert Va.shape != Vb.shape or not np.array_equal(Va, Vb) or not np.array_equal(Fa, Fb)


# --- similarity -----------------------------------------------------------------------------------


def test_similarity_explicit_and_random_preserve_shape(sphere):
    V, F = sphere
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    V2, F2 = attacks.similarity(V, F, rotation=R, translation=[1, 2, 3], scale=2.0)
    np.testing.assert_allclose(V2, 2.0 * V @ R.T + [1, 2, 3], atol=1e-12)
    np.testing.assert_array_equal(F2, F)
    # random: pairwise distances scale uniformly by one factor (a similarity)
    V3, _ = attacks.similarity(V, F, seed=3)
    i, j = np.random.default_rng(0).integers(0, len(V), size=(2, 500))
    ok = i != j
    ratio = np.linalg.norm(V3[i] - V3[j], axis=1)[ok] / np.linalg.norm(V[i] - V[j], axis=1)[ok]
    assert np.ptp(ratio) < 1e-9 and 0.5 <= ratio[0] <= 2.0
    # and orientation is kept (proper rotation, no mirror): signed volume keeps its sign
    assert trimesh.Trimesh(V3, F, process=False).volume > 0


def test_similarity_rejects_non_rotation(sphere):
    V, F = sphere
    with pytest.raises(MeshmarkError):
        attacks.similarity(V, F, rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(MeshmarkError):
        attacks.similarity(V, F, scale=0.0)


# --- noise ----------------------------------------------------------------------------------------


def test_uniform_noise_amplitude_statistics(sphere):
    V, F = sphere
    d_mean = np.linalg.norm(V - V.mean(0), axis=1).mean()
    A = 1.0  # percent
    V2, _ = attacks.noise(V, F, A, seed=11)
    off = (V2 - V).ravel()
    a = A / 100 * d_mean
    assert np.abs(off).max() <= a * (1 + 1e-12)
    assert np.abs(off).max() > 0.99 * a  # 7686 draws nearly reach the bound
    # uniform on [-a, a]: mean 0, std a / sqrt(3)
    n = off.size
    assert abs(off.mean()) < 4 * a / np.sqrt(3) / np.sqrt(n)
    assert off.std() == pytest.approx(a / np.sqrt(3), rel=0.03)


def test_gaussian_noise_std(sphere):
    V, F = sphere
    d_mean = np.linalg.norm(V - V.mean(0), axis=1).mean()
    V2, _ = attacks.noise(V, F, 0.5, distribution="gaussian", seed=5)
    off = (V2 - V).ravel()
    assert off.std() == pytest.approx(0.005 * d_mean, rel=0.03)
    assert np.abs(off).max() > 0.005 * d_mean * 2.5  # has Gaussian tails, not a uniform box


def test_noise_scales_with_model_size(sphere):
    V, F = sphere
    Va, _ = attacks.noise(V, F, 0.3, seed=1)
    Vb, _ = attacks.noise(10 * V, F, 0.3, seed=1)
    np.testing.assert_allclose(Vb - 10 * V, 10 * (Va - V), rtol=1e-9, atol=1e-15)


# --- smoothing ------------------------------------------------------------------------------------


def test_smoothing_shrinks_noisy_sphere_toward_sphere():
    V, F = _sphere(4)
    Vn, _ = attacks.noise(V, F, 2.0, seed=0)

    def radial_spread(X):
        r = np.linalg.norm(X - X.mean(0), axis=1)
        return r.std() / r.mean()

    spreads = [radial_spread(attacks.smooth(Vn, F, k)[0]) for k in (0, 5, 10, 30)]
    assert all(b < a for a, b in zip(spreads, spreads[1:], strict=False))
    assert spreads[-1] < 0.5 * spreads[0]
    # umbrella smoothing also shrinks the radius (a known side effect), but only slightly here
    Vs, _ = attacks.smooth(Vn, F, 30)
    r = np.linalg.norm(Vs, axis=1).mean()
    assert 0.95 < r < np.linalg.norm(Vn, axis=1).mean()


def test_smoothing_one_step_matches_formula():
    V, F = _sphere(1)
    V = V + np.random.default_rng(0).normal(scale=0.05, size=V.shape)
    V1, _ = attacks.smooth(V, F, 1, step=0.03)
    edges = trimesh.Trimesh(V, F, process=False).edges_unique
    nb = [[] for _ in range(len(V))]
    for a, b in edges:
        nb[a].append(b)
        nb[b].append(a)
    expect = np.array([v + 0.03 * (V[n].mean(0) - v) for v, n in zip(V, nb, strict=True)])
    np.testing.assert_allclose(V1, expect, atol=1e-14)
    np.testing.assert_array_equal(attacks.smooth(V, F, 0)[0], V)


# --- quantization ---------------------------------------------------------------------------------


def test_quantize_levels_and_error(sphere):
    V, F = sphere
    bits = 6
    Vq, _ = attacks.quantize(V, F, bits)
    lo, hi = V.min(0), V.max(0)
    step = (hi - lo) / (2**bits - 1)
    assert np.all(np.abs(Vq - V) <= step / 2 + 1e-12)
    k = (Vq - lo) / step
    np.testing.assert_allclose(k, np.rint(k), atol=1e-9)
    for axis in range(3):
        assert np.unique(Vq[:, axis]).size <= 2**bits
    # more bits, less error
    e = [np.abs(attacks.quantize(V, F, b)[0] - V).max() for b in (4, 8, 12)]
    assert e[0] > e[1] > e[2]


def test_quantize_flat_axis_unchanged():
    V = np.array([[0, 0, 1.0], [1, 0, 1.0], [0, 1, 1.0]])
    F = np.array([[0, 1, 2]])
    Vq, _ = attacks.quantize(V, F, 3)
    np.testing.assert_array_equal(Vq[:, 2], 1.0)


# --- simplification -------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["fast", "qslim"])
@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.7])
def test_simplify_hits_face_count(method, fraction):
    V, F = _torus()
    V2, F2 = attacks.simplify(V, F, fraction, method=method)
    target = round(len(F) * (1 - fraction))
    assert abs(len(F2) - target) <= 0.01 * len(F)
    # the simplified surface stays close to the original
    from meshmark.metrics import hausdorff_distance

    assert hausdorff_distance(V, F, V2, F2, n_samples=5000) < 0.1


def test_simplify_real_mesh_face_count():
    path = MESHES / "bunny_npm.ply"
    if not path.exists():
        pytest.skip("shared meshes not available")
    m = trimesh.load(path, process=False)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    for method in ("fast", "qslim"):
        _, F2 = attacks.simplify(V, F, 0.3, method=method)
        assert abs(len(F2) - round(0.7 * len(F))) <= 0.01 * len(F)


def test_simplify_zero_fraction_is_copy(sphere):
    V, F = sphere
    V2, F2 = attacks.simplify(V, F, 0.0)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


# --- subdivision ----------------------------------------------------------------------------------


def test_midpoint_subdivision_keeps_surface():
    V, F = _sphere(2)
    V2, F2, vmap = attacks.subdivide(V, F, return_map=True)
    n_edges = len(trimesh.Trimesh(V, F, process=False).edges_unique)
    assert len(F2) == 4 * len(F) and len(V2) == len(V) + n_edges
    np.testing.assert_array_equal(V2[: len(V)], V)
    np.testing.assert_array_equal(vmap[: len(V)], np.arange(len(V)))
    assert np.all(vmap[len(V):] == -1)
    assert _area(V2, F2) == pytest.approx(_area(V, F), rel=1e-12)
    m2 = trimesh.Trimesh(V2, F2, process=False)
    assert m2.is_watertight and m2.is_winding_consistent
    assert m2.volume == pytest.approx(trimesh.Trimesh(V, F, process=False).volume, rel=1e-12)


def test_loop_subdivision_moves_toward_limit_surface():
    V, F = _sphere(1)
    V2, F2 = attacks.subdivide(V, F, scheme="loop")
    assert len(F2) == 4 * len(F)
    m2 = trimesh.Trimesh(V2, F2, process=False)
    assert m2.is_watertight and m2.volume > 0
    # Loop smooths: original vertices move inward, radii become more uniform than midpoint's
    r_loop = np.linalg.norm(V2, axis=1)
    r_mid = np.linalg.norm(attacks.subdivide(V, F)[0], axis=1)
    assert np.linalg.norm(V2[: len(V)], axis=1).max() < 1.0 - 1e-3
    assert np.ptp(r_loop) < np.ptp(r_mid)


# --- cropping -------------------------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
def test_crop_plane_removes_requested_area(fraction):
    V, F = _torus()
    total = _area(V, F)
    for seed in range(3):
        V2, F2, vmap = attacks.crop_plane(V, F, fraction, seed=seed, return_map=True)
        removed = 1 - _area(V2, F2) / total
        assert removed == pytest.approx(fraction, abs=0.02)
        # kept vertices are original ones, in their original order, unmoved
        assert np.all(np.diff(vmap) > 0)
        np.testing.assert_array_equal(V2, V[vmap])
        # the kept faces are original faces (renumbered), in original order
        kept = vmap[F2]
        orig = {tuple(f) for f in F}
        assert all(tuple(f) in orig for f in kept)


def test_crop_plane_cuts_with_a_plane():
    V, F = _sphere(4)
    d = np.array([0.0, 0.0, 1.0])
    V2, F2 = attacks.crop_plane(V, F, 0.3, direction=d)
    # a sphere cap of area fraction f above the plane z = 1 - 2f (Archimedes)
    assert V2[:, 2].max() < 1 - 2 * 0.3 + 0.05
    assert V2[:, 2].min() == pytest.approx(-1.0)


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.8])
def test_crop_ball_keeps_requested_area_as_one_piece(fraction):
    V, F = _torus()
    total = _area(V, F)
    V2, F2, vmap = attacks.crop_ball(V, F, fraction, seed=4, return_map=True)
    assert _area(V2, F2) / total == pytest.approx(fraction, abs=0.02)
    np.testing.assert_array_equal(V2, V[vmap])
    assert np.all(np.diff(vmap) > 0)
    from meshmark.mesh import check_mesh

    assert check_mesh(V2, F2).n_components == 1


def test_crop_ball_centre_by_point():
    V, F = _sphere(3)
    V2, F2 = attacks.crop_ball(V, F, 0.2, center=np.array([0.0, 0.0, 1.0]))
    # a geodesic ball around the north pole: kept points are all in the upper cap
    assert V2[:, 2].min() > 0.3
    with pytest.raises(MeshmarkError):
        attacks.crop_ball(V, F, 0.2, center=len(V))


# --- reordering -----------------------------------------------------------------------------------


def test_reorder_is_a_permutation(sphere):
    V, F = sphere
    V2, F2, vmap = attacks.reorder(V, F, seed=3, return_map=True)
    assert sorted(vmap.tolist()) == list(range(len(V)))
    assert not np.array_equal(vmap, np.arange(len(V)))
    np.testing.assert_array_equal(V2, V[vmap])
    # same faces (mapped back), as a set, same orientation
    np.testing.assert_array_equal(_canonical_faces(vmap[F2]), _canonical_faces(F))
    assert not np.array_equal(vmap[F2], F)
    assert trimesh.Trimesh(V2, F2, process=False).volume == pytest.approx(
        trimesh.Trimesh(V, F, process=False).volume
    )


# --- orientation ----------------------------------------------------------------------------------


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_mirror_reflects_and_reverses_the_winding(sphere, axis):
    V, F = sphere
    V2, F2 = attacks.mirror(V, F, axis=axis)
    keep = [k for k in range(3) if k != axis]
    np.testing.assert_array_equal(V2[:, keep], V[:, keep])
    np.testing.assert_array_equal(V2[:, axis], -V[:, axis])
    np.testing.assert_array_equal(F2, F)
    vol = trimesh.Trimesh(V, F, process=False).volume
    assert vol > 0 and trimesh.Trimesh(V2, F2, process=False).volume == pytest.approx(-vol)
    # mirror then flip: a reflection with the orientation kept outward
    V3, F3 = attacks.flip_faces(V2, F2)
    assert trimesh.Trimesh(V3, F3, process=False).volume == pytest.approx(vol)
    with pytest.raises(MeshmarkError):
        attacks.mirror(V, F, axis=3)


def test_stretch_scales_one_axis_about_the_box_centre(sphere):
    V, F = sphere
    V2, F2 = attacks.stretch(V + [3.0, 0.0, 0.0], F, 5.0, axis=0)
    np.testing.assert_allclose(np.ptp(V2, axis=0), np.ptp(V, axis=0) * [1.05, 1.0, 1.0])
    mid = lambda X: 0.5 * (X.min(0) + X.max(0))  # noqa: E731
    np.testing.assert_allclose(mid(V2), mid(V + [3.0, 0.0, 0.0]), atol=1e-12)
    np.testing.assert_array_equal(F2, F)
    for bad in (-100.0, float("nan")):
        with pytest.raises(MeshmarkError):
            attacks.stretch(V, F, bad)


def test_flip_faces_reverses_each_face_and_nothing_else(sphere):
    V, F = sphere
    V2, F2 = attacks.flip_faces(V, F)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(_canonical_faces(F2[:, ::-1]), _canonical_faces(F))
    assert trimesh.Trimesh(V2, F2, process=False).volume == pytest.approx(
        -trimesh.Trimesh(V, F, process=False).volume)


# --- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda V, F: attacks.noise(V, F, -1),
        lambda V, F: attacks.noise(V, F, 1, distribution="pink"),
        lambda V, F: attacks.smooth(V, F, -2),
        lambda V, F: attacks.smooth(V, F, 2.5),
        lambda V, F: attacks.quantize(V, F, 0),
        lambda V, F: attacks.simplify(V, F, 1.0),
        lambda V, F: attacks.simplify(V, F, 0.3, method="magic"),
        lambda V, F: attacks.subdivide(V, F, scheme="sqrt3"),
        lambda V, F: attacks.crop_plane(V, F, 1.5),
        lambda V, F: attacks.crop_ball(V, F, 0.0),
        lambda V, F: attacks.noise(V[:, :2], F, 1),
        lambda V, F: attacks.noise(V, F + len(V), 1),
        lambda V, F: attacks.noise(np.where(V > 0.9, np.nan, V), F, 1),
        lambda V, F: attacks.taubin(V, F, -1),
        lambda V, F: attacks.taubin(V, F, 3, lam=0.5, mu=-0.4),
        lambda V, F: attacks.cluster(V, F, 0),
        lambda V, F: attacks.cluster(V, F, 1),
        lambda V, F: attacks.flip_edges(V, F, 1.5),
    ],
)
def test_bad_input_raises(sphere, call):
    V, F = sphere
    with pytest.raises(MeshmarkError):
        call(V, F)


# --- Taubin smoothing, clustering, triangle soup, edge flips ------------------------------------


def test_taubin_smooths_noise_away_without_shrinking():
    """On a noisy unit sphere, Taubin's λ|μ steps take the noise away and keep the radius, where
    plain umbrella steps of the same λ shrink it (the reason for the μ step)."""
    V, F = _sphere(4)
    noisy, _ = attacks.noise(V, F, 2.0, seed=3)
    T, G = attacks.taubin(noisy, F, 10)
    S, _ = attacks.smooth(noisy, F, 10, step=0.5)
    np.testing.assert_array_equal(G, F)
    r_noisy, r_t, r_s = (np.linalg.norm(X, axis=1) for X in (noisy, T, S))
    assert r_t.std() < 0.5 * r_noisy.std()              # most of the noise is gone …
    assert abs(r_t.mean() - 1.0) < 0.01                 # … and the sphere is as large
    assert r_s.mean() < r_t.mean() - 0.01               # plain smoothing of that strength shrinks


def test_taubin_one_iteration_is_a_shrinking_then_an_inflating_step():
    V, F = _torus()
    W, _ = attacks.umbrella_operator(len(V), F)
    X1 = V + 0.5 * (W @ V - V)
    X2 = X1 - 0.53 * (W @ X1 - X1)
    np.testing.assert_allclose(attacks.taubin(V, F, 1)[0], X2, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(attacks.taubin(V, F, 0)[0], V)


def test_clustering_merges_the_vertices_of_each_cube_into_their_mean():
    V, F = _sphere(4)
    V2, F2 = attacks.cluster(V, F, 12)
    assert len(V2) < 0.5 * len(V) and len(F2) < 0.5 * len(F)
    # every output vertex is the mean of the input vertices of one cube
    size = 2.0 / 12
    cube = np.minimum(np.floor((V - V.min(0)) / size).astype(int), 11)
    for p in V2[:: max(1, len(V2) // 40)]:
        near = np.linalg.norm(V - p, axis=1) < size * np.sqrt(3)
        groups = {tuple(c) for c in cube[near]}
        assert any(np.allclose(V[(cube == g).all(axis=1)].mean(0), p, atol=1e-12) for g in groups)
    # no face collapsed or repeated
    assert (F2[:, 0] != F2[:, 1]).all() and (F2[:, 1] != F2[:, 2]).all() and (F2[:, 0] != F2[:, 2]).all()
    assert len(np.unique(np.sort(F2, axis=1), axis=0)) == len(F2)


def test_clustering_finer_than_the_vertices_changes_nothing():
    V, F = _sphere(3)
    V2, F2 = attacks.cluster(V, F, 2000)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_unweld_gives_every_face_its_own_corners():
    V, F = _torus()
    V2, F2, vmap = attacks.unweld(V, F, return_map=True)
    assert V2.shape == (3 * len(F), 3)
    np.testing.assert_array_equal(V2[F2], V[F])
    np.testing.assert_array_equal(V2, V[vmap])
    assert np.bincount(F2.ravel()).max() == 1


def _directed_edges(F):
    return np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)


@pytest.mark.parametrize("mesh", [_sphere, _torus], ids=["sphere", "torus"])
def test_edge_flips_retriangulate_a_closed_surface_and_keep_it_closed_and_oriented(mesh):
    V, F = mesh()
    V2, F2 = attacks.flip_edges(V, F, 0.3, seed=5)
    np.testing.assert_array_equal(V2, V)
    assert F2.shape == F.shape
    before = {tuple(f) for f in np.sort(F, axis=1).tolist()}
    changed = np.mean([tuple(f) not in before for f in np.sort(F2, axis=1).tolist()])
    assert changed > 0.2   # a fifth of the faces are new triangles
    # closed and consistently oriented: every directed edge once, and its reverse once
    d = _directed_edges(F2)
    codes = d[:, 0] * len(V) + d[:, 1]
    assert np.unique(codes).size == codes.size
    assert np.isin(d[:, 1] * len(V) + d[:, 0], codes).all()
    # the same surface, no face folded: the area stays, the normals still point outwards (a
    # sphere's and a torus's faces all face away from the centre line)
    assert _area(V2, F2) == pytest.approx(_area(V, F), rel=0.02)
    n = np.cross(V2[F2[:, 1]] - V2[F2[:, 0]], V2[F2[:, 2]] - V2[F2[:, 0]])
    n0 = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert (np.einsum("ij,ij->i", n, V2[F2].mean(1)) > 0).mean() == \
        pytest.approx((np.einsum("ij,ij->i", n0, V[F].mean(1)) > 0).mean(), abs=0.01)
    np.testing.assert_array_equal(attacks.flip_edges(V, F, 0.0)[1], F)


# --- CLI ------------------------------------------------------------------------------------------


def test_cli_attack_round_trip(tmp_path):
    from meshmark.cli import main
    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh

    V, F = _sphere(2)
    src = tmp_path / "in.ply"
    save_mesh(mesh_from_arrays(V, F), src)
    out = tmp_path / "out.ply"
    assert main(["attack", str(src), str(out), "--noise", "0.5", "--seed", "4", "--quiet"]) == 0
    expect, _ = attacks.noise(V, F, 0.5, seed=4)
    np.testing.assert_allclose(load_mesh(out).vertices, expect, atol=1e-12)
    assert main(["attack", str(src), str(out), "--crop", "30", "--quiet"]) == 0
    V2, F2 = attacks.crop_plane(V, F, 0.3)
    got = load_mesh(out)
    np.testing.assert_allclose(got.vertices, V2, atol=1e-12)
    np.testing.assert_array_equal(got.faces, F2)
    assert main(["attack", str(src), str(out), "--simplify", "30", "--quiet"]) == 0
    assert abs(load_mesh(out).n_faces - round(0.7 * len(F))) <= 0.01 * len(F)
    assert main(["attack", str(src), str(out), "--taubin", "3", "--quiet"]) == 0
    np.testing.assert_allclose(load_mesh(out).vertices, attacks.taubin(V, F, 3)[0], atol=1e-12)
    assert main(["attack", str(src), str(out), "--unweld", "--quiet"]) == 0
    soup = load_mesh(out)
    assert soup.n_vertices == 3 * len(F)
    np.testing.assert_allclose(soup.vertices[soup.faces], V[F], atol=1e-12)
    assert main(["attack", str(src), str(out), "--flip-edges", "30", "--seed", "2", "--quiet"]) == 0
    flipped = load_mesh(out)
    np.testing.assert_allclose(flipped.vertices, V, atol=1e-12)
    np.testing.assert_array_equal(flipped.faces, attacks.flip_edges(V, F, 0.3, seed=2)[1])
    assert main(["attack", str(src), str(out), "--cluster", "4", "--quiet"]) == 0
    P, G = attacks.cluster(V, F, 4)
    assert len(P) < len(V)
    np.testing.assert_allclose(load_mesh(out).vertices, P, atol=1e-12)
    np.testing.assert_array_equal(load_mesh(out).faces, G)
    # bad input: exit status 2, no traceback
    assert main(["attack", str(src), str(out), "--flip-edges", "150"]) == 2
    assert main(["attack", str(src), str(out), "--cluster", "0"]) == 2
    assert main(["attack", str(src), str(out), "--crop", "150"]) == 2
    assert main(["attack", str(src), str(out)]) == 2
