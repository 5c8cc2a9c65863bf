"""meshmark.seams: coincident vertices are welded for the watermark and move identically (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from shapes import bumpy, icosphere

from meshmark.params import Params
from meshmark.seams import weld
from meshmark.watermark import detect_arrays, embed_arrays, extract_arrays


def split_along_seam(V, F, side):
    """Cut (V, F) open along the boundary of the faces where ``side`` is True, as a UV seam does:
    the vertices on that boundary are duplicated for those faces (same positions, new indices)."""
    F = F.copy()
    inside = np.unique(F[side])
    outside = np.unique(F[~side])
    shared = np.intersect1d(inside, outside)
    new = {int(v): len(V) + i for i, v in enumerate(shared)}
    rows = F[side]
    F[side] = np.vectorize(lambda v: new.get(int(v), int(v)))(rows)
    return np.vstack([V, V[shared]]), F, shared, np.array([new[int(v)] for v in shared])


def test_weld_merges_exact_duplicates_in_first_appearance_order():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [-0.0, 0, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [4, 3, 5], [1, 3, 2]])
    w = weld(V, F)
    assert np.array_equal(w.index, [0, 1, 2, 1, 0, 3])           # −0.0 welds with 0.0
    assert np.array_equal(w.vertices, V[[0, 1, 2, 5]])
    assert np.array_equal(w.faces, [[0, 1, 2], [0, 1, 3]])        # [1, 3, 2] collapsed: dropped
    assert w.n_merged == 2 and not w.identity
    assert w.input_vertex(3) == 5 and w.input_vertex(-1) == -1
    assert np.array_equal(w.unweld(w.vertices), V + 0.0)


def test_weld_leaves_meshes_without_duplicates_untouched():
    V, F = icosphere(2)
    w = weld(V, F)
    assert w.identity and np.array_equal(w.vertices, V) and np.array_equal(w.faces, F)
    assert w.unweld(V) is V


@given(st.integers(0, 2**32 - 1))
def test_weld_of_a_split_mesh_restores_the_mesh(seed):
    V, F = icosphere(1)
    rng = np.random.default_rng(seed)
    side = rng.random(len(F)) < 0.5
    Vs, Fs, shared, copies = split_along_seam(V, F, side)
    w = weld(Vs, Fs)
    assert w.vertices.shape == V.shape
    assert np.array_equal(w.index[copies], w.index[shared])
    # the same triangles, as sets of positions
    key = lambda P, T: sorted(map(tuple, np.sort(P[T].reshape(len(T), -1), axis=1)))  # noqa: E731
    assert key(w.vertices, w.faces) == key(V, F)


@pytest.fixture(scope="module")
def seamed():
    V, F = bumpy(sub=5, seed=4, n=16)
    cx = V[F].mean(axis=1)
    Vs, Fs, shared, copies = split_along_seam(V, F, cx[:, 0] > 0.1)   # a closed seam around x = 0.1
    bits = np.random.default_rng(2).integers(0, 2, 64)
    W, report = embed_arrays(Vs, Fs, bits, key="seam", params=Params())
    return Vs, Fs, shared, copies, bits, W, report


def test_marking_opens_no_crack_at_the_seam(seamed):
    Vs, Fs, shared, copies, bits, W, report = seamed
    assert len(shared) > 50 and report.n_marked_regions >= 2
    moved = np.linalg.norm(W[shared] - Vs[shared], axis=1) > 0
    assert moved.any()                                  # the seam is inside marked surface
    assert np.abs(W[shared] - W[copies]).max() == 0.0   # and its copies moved identically


def test_the_seamed_mesh_reads_like_the_welded_one(seamed):
    Vs, Fs, _, _, bits, W, _ = seamed
    assert detect_arrays(W, Fs, bits, key="seam").detected
    w = weld(W, Fs)
    a = extract_arrays(W, Fs, key="seam")
    b = extract_arrays(w.vertices, w.faces, key="seam")
    assert [r.bits.tolist() for r in a.regions] == [r.bits.tolist() for r in b.regions]
    # seed vertices are reported in the caller's numbering
    for r in a.regions:
        if r.seed_vertex >= 0:
            assert r.seed_vertex < len(W)


def test_info_reports_the_surface_the_watermark_sees(tmp_path, capsys):
    import json

    from meshmark.cli import main
    from meshmark.mesh import mesh_from_arrays, save_mesh

    V, F = icosphere(3)
    Vs, Fs, shared, _ = split_along_seam(V, F, V[F].mean(axis=1)[:, 0] > 0)
    save_mesh(mesh_from_arrays(Vs, Fs), tmp_path / "seamed.ply")
    assert main(["info", str(tmp_path / "seamed.ply"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_components"] == 2 and info["n_boundary_loops"] == 2     # as stored: cut open
    assert info["n_coincident_vertices"] == len(shared)
    surface = info["watermark_surface"]
    assert {k: surface[k] for k in ("n_vertices", "n_components", "n_boundary_loops")} == {
        "n_vertices": len(V), "n_components": 1, "n_boundary_loops": 0}    # as marked: closed
    assert surface["n_duplicate_faces_dropped"] == 0 and surface["n_nonmanifold_edges"] == 0
    assert surface["diagonal"] == pytest.approx(np.linalg.norm(V.max(0) - V.min(0)))
