"""Messy real-world input (issue 11): several components, non-manifold edges, unreferenced
vertices, holes, repeated faces. Each mesh is marked with the default method and must be detected
after 0.1 % noise — and after the clean-up a pipeline would apply to it (dropping unreferenced
vertices or repeated faces, adding junk far away), since that is what a suspect copy looks like."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from shapes import bumpy

from meshmark.attacks import noise
from meshmark.mesh import check_mesh, surface_diagonal
from meshmark.params import Params
from meshmark.seams import weld
from meshmark.watermark import detect_arrays, embed_arrays

PAYLOAD = np.random.default_rng(11).integers(0, 2, 64)
KEY = "messy"


def _three_components():
    parts, faces, off = [], [], 0
    for sub, seed, scale, shift in ((4, 1, 1.0, 0.0), (4, 2, 0.7, 3.0), (2, 3, 0.1, 5.0)):
        V, F = bumpy(sub, seed=seed)
        parts.append(V * scale + [shift, 0.0, 0.0])
        faces.append(F + off)
        off += len(V)
    return np.vstack(parts), np.vstack(faces)


def _fin():
    """A bumpy sphere with a third face on one edge (a non-manifold edge)."""
    V, F = bumpy(4, seed=4)
    a, b = F[0, :2]
    tip = 1.05 * V[[a, b]].mean(0) + 0.02
    return np.vstack([V, tip]), np.vstack([F, [[a, b, len(V)]]])


def _unreferenced():
    """30 % of the vertices referenced by no face, shuffled among the others."""
    V, F = bumpy(4, seed=5)
    rng = np.random.default_rng(5)
    extra = rng.normal(size=(int(len(V) * 3 / 7), 3)) * 3
    W = np.vstack([V, extra])
    perm = rng.permutation(len(W))
    return W[perm], np.argsort(perm)[F]


def _holes():
    V, F = bumpy(4, seed=6)
    c = V[F].mean(1)
    c /= np.linalg.norm(c, axis=1)[:, None]
    keep = np.ones(len(F), bool)
    for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)):   # four holes, well apart
        keep &= c @ np.asarray(d, float) < 0.97
    return V, F[keep]


def _repeated_faces():
    """10 % of the faces written twice, the copy reversed."""
    V, F = bumpy(4, seed=7)
    dup = F[np.random.default_rng(7).choice(len(F), len(F) // 10, replace=False)]
    return V, np.vstack([F, dup[:, ::-1]])


CASES = {"three components": _three_components, "non-manifold edge": _fin,
         "30 % unreferenced": _unreferenced, "holes": _holes, "repeated faces": _repeated_faces}


@functools.cache
def _marked(name):
    V, F = CASES[name]()
    W, report = embed_arrays(V, F, PAYLOAD, key=KEY)
    return V, F, W, report


def _detected(V, F) -> bool:
    return detect_arrays(V, F, PAYLOAD, key=KEY).detected


def test_the_cases_are_what_they_say():
    reports = {name: check_mesh(*make()) for name, make in CASES.items()}
    assert reports["three components"].n_components == 3
    assert reports["non-manifold edge"].n_nonmanifold_edges == 1
    r = reports["30 % unreferenced"]
    assert r.n_unreferenced_vertices / r.n_vertices == pytest.approx(0.3, abs=0.01)
    assert reports["holes"].n_boundary_loops == 4
    assert weld(*_repeated_faces()).n_duplicate_faces == len(bumpy(4, seed=7)[1]) // 10


@pytest.mark.parametrize("name", list(CASES))
def test_marked_within_the_bound_and_detected_after_noise(name):
    V, F, W, report = _marked(name)
    assert report.n_marked_regions >= 1
    assert np.array_equal(W.shape, V.shape)
    moved = np.linalg.norm(W - V, axis=1).max()
    assert moved <= Params().max_distortion * surface_diagonal(V, F)
    Wn, _ = noise(W, F, 0.1, seed=1)
    assert _detected(Wn, F), name


def test_unreferenced_vertices_do_not_move_and_can_be_dropped():
    V, F, W, _ = _marked("30 % unreferenced")
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    assert np.array_equal(W[~used], V[~used])
    # the suspect as a clean-up leaves it: unreferenced vertices removed, faces renumbered
    index = np.cumsum(used) - 1
    assert _detected(W[used], index[F])


def test_repeated_faces_count_once():
    V, F, W, _ = _marked("repeated faces")
    cleaned = weld(W, F).faces
    assert len(cleaned) < len(F)
    assert _detected(W, cleaned)


def test_junk_far_away_does_not_hide_the_local_carriers():
    """A tiny triangle added ten diagonals away (or a stray vertex) does not rescale the surface:
    the same carriers are found."""
    V, F, W, _ = _marked("three components")
    before = detect_arrays(W, F, PAYLOAD, key=KEY)
    n_local = sum(r.detected and r.kind == "local" for r in before.regions)
    assert n_local >= 1
    diag = surface_diagonal(W, F)
    tri = W.max(0) + 10 * diag + 1e-3 * diag * np.eye(3)
    n = len(W)
    after = detect_arrays(np.vstack([W, tri]), np.vstack([F, [[n, n + 1, n + 2]]]), PAYLOAD,
                          key=KEY)
    assert sum(r.detected and r.kind == "local" for r in after.regions) == n_local
