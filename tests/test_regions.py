"""Geodesic Voronoi regions: bisecting great circle, permutation invariance, full coverage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from meshmark.errors import MeshmarkError
from meshmark.regions import Regions, _face_labels, voronoi_regions

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


@pytest.fixture(scope="module")
def sphere4():
    m = trimesh.creation.icosphere(subdivisions=4)
    V = np.asarray(m.vertices, dtype=np.float64)
    return V / np.linalg.norm(V, axis=1, keepdims=True), np.asarray(m.faces, dtype=np.int64)


@pytest.mark.parametrize("angle_deg", [180.0, 90.0, 40.0])
def test_two_seeds_split_sphere_along_bisecting_great_circle(sphere4, angle_deg):
    V, F = sphere4
    s0 = 0
    # the vertex closest to the requested angular distance from s0
    ang = np.degrees(np.arccos(np.clip(V @ V[s0], -1, 1)))
    s1 = int(np.argmin(np.abs(ang - angle_deg)))
    r = voronoi_regions(V, F, [s0, s1])
    # the bisector of two points on the unit sphere is the great circle normal to p0 - p1
    side = V @ (V[s0] - V[s1])
    clear = np.abs(side) > 0.02  # a few edge lengths (~0.038) off the boundary circle
    np.testing.assert_array_equal(r.label[clear], np.where(side[clear] > 0, 0, 1))
    assert set(np.unique(r.label)) == {0, 1}
    np.testing.assert_array_equal(r.neighbours[0], [1])
    np.testing.assert_array_equal(r.neighbours[1], [0])


def _permuted(V, F, seed):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))  # new vertex i is old vertex perm[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    fperm = rng.permutation(len(F))  # new face j is old face fperm[j]
    F2 = np.roll(inv[F][fperm], 1, axis=1)
    return V[perm], F2, perm, inv, fperm


def _check_same(r1: Regions, r2: Regions, inv, fperm):
    np.testing.assert_array_equal(r2.label[inv], r1.label)
    np.testing.assert_allclose(r2.distance[inv], r1.distance, rtol=1e-12)
    finv = np.empty_like(fperm)
    finv[fperm] = np.arange(len(fperm))
    np.testing.assert_array_equal(r2.face_label[finv], r1.face_label)
    for a, b in zip(r1.vertices, r2.vertices, strict=True):
        np.testing.assert_array_equal(np.sort(inv[a]), b)
    for a, b in zip(r1.faces, r2.faces, strict=True):
        np.testing.assert_array_equal(np.sort(finv[a]), b)
    for a, b in zip(r1.neighbours, r2.neighbours, strict=True):
        np.testing.assert_array_equal(a, b)


def test_regions_invariant_under_vertex_permutation(sphere4):
    V, F = sphere4
    seeds = np.array([5, 700, 1500, 2400, 31])
    r1 = voronoi_regions(V, F, seeds)
    V2, F2, perm, inv, fperm = _permuted(V, F, 7)
    r2 = voronoi_regions(V2, F2, inv[seeds])
    _check_same(r1, r2, inv, fperm)


def test_regions_invariant_under_permutation_real_mesh():
    path = MESHES / "bunny_npm.ply"
    if not path.exists():
        pytest.skip("shared test mesh missing")
    m = trimesh.load(path, process=False)
    V, F = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    seeds = np.array([0, 400, 800, 1200, 1600, 1838])
    r1 = voronoi_regions(V, F, seeds)
    V2, F2, perm, inv, fperm = _permuted(V, F, 11)
    r2 = voronoi_regions(V2, F2, inv[seeds])
    _check_same(r1, r2, inv, fperm)


def test_every_vertex_and_face_of_connected_mesh_gets_a_region():
    path = MESHES / "bunny_npm.ply"
    if not path.exists():
        pytest.skip("shared test mesh missing")
    m = trimesh.load(path, process=False)
    V, F = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    seeds = np.array([10, 300, 900, 1500])
    r = voronoi_regions(V, F, seeds)
    assert r.n_regions == 4
    assert np.all(r.label >= 0) and np.all(np.isfinite(r.distance))
    assert np.all(r.face_label >= 0)
    np.testing.assert_array_equal(np.sort(np.concatenate(r.vertices)), np.arange(len(V)))
    np.testing.assert_array_equal(np.sort(np.concatenate(r.faces)), np.arange(len(F)))
    for k, s in enumerate(seeds):
        assert s in r.vertices[k] and r.label[s] == k and r.distance[s] == 0.0
        assert np.all(r.label[r.vertices[k]] == k)
        assert np.all(r.face_label[r.faces[k]] == k)
        for j in r.neighbours[k]:  # symmetric adjacency, never itself
            assert j != k and k in r.neighbours[j]


def test_face_rule_majority_then_nearest():
    F = np.array([[0, 1, 2], [0, 1, 3], [2, 3, 4], [5, 6, 7]])
    label = np.array([0, 0, 1, 2, 1, -1, -1, 3])
    dist = np.array([0.5, 0.4, 0.3, 0.2, 0.9, np.inf, np.inf, 0.7])
    out = _face_labels(F, label, dist)
    # [0,0,1] -> majority 0; [0,0,2] -> 0; [1,2,1] -> 1; [-1,-1,3] -> only reachable corner 3
    np.testing.assert_array_equal(out, [0, 0, 1, 3])
    F = np.array([[0, 2, 3], [5, 6, 5]])
    out = _face_labels(F, label, dist)
    # all different -> the corner nearest its own seed (vertex 3, d=0.2, label 2); none reachable
    np.testing.assert_array_equal(out, [2, -1])


def test_unreachable_component_is_labelled_minus_one():
    a = trimesh.creation.icosphere(subdivisions=2)
    V = np.vstack([a.vertices, a.vertices + 3.0])
    F = np.vstack([a.faces, a.faces + len(a.vertices)])
    r = voronoi_regions(V, F, [0, 1])
    n0 = len(a.vertices)
    assert np.all(r.label[n0:] == -1) and np.all(r.face_label[len(a.faces):] == -1)
    assert np.all(r.label[:n0] >= 0)


@pytest.mark.parametrize("seeds", [[], [0, 0], [10**7]])
def test_bad_seeds(sphere4, seeds):
    V, F = sphere4
    with pytest.raises(MeshmarkError):
        voronoi_regions(V, F, seeds)


def test_ring_note_names_tessellations_the_norm_histogram_cannot_mark():
    from shapes import bumpy

    from meshmark.params import Params
    from meshmark.regional import ring_note

    def note(m):
        return ring_note(np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), Params())

    # a torus of 120 × 48 rings: its vertex norms take 25 values for 64 bins
    assert "few distinct distances" in note(trimesh.creation.torus(1.0, 0.3, major_sections=120,
                                                                   minor_sections=48))
    assert "few distinct distances" in note(trimesh.creation.cylinder(1.0, 3.0, sections=64))
    assert "same distance" in note(trimesh.creation.icosphere(4))
    V, F = bumpy(4)
    assert ring_note(V, F, Params()) == ""   # an irregular surface: nothing to say
