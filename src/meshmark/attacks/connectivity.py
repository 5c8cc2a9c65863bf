"""Attacks that describe the same surface differently: vertex and face order, face orientation, the
triangulation (edge flips) and vertex sharing (a triangle soup)."""

from __future__ import annotations

import numpy as np

from meshmark.attacks._common import _check_fraction, _unique_edges
from meshmark.mesh import check_arrays


def flip_faces(V, F):
    """Every face's orientation reversed (its corners in the opposite order), positions unchanged:
    what exporters between handedness conventions and "flip normals" / "recalculate normals
    inside" do."""
    V, F = check_arrays(V, F)
    return V.copy(), F[:, ::-1].copy()



def reorder(V, F, *, seed=0, roll_corners=True, return_map=False):
    """Random re-ordering of the vertices and of the faces (the geometry is unchanged).

    Vertices are permuted (``V' = V[vertex_map]``), faces are permuted and, with ``roll_corners``,
    each face's corners are rotated cyclically by a random amount (orientation is preserved).
    ``return_map=True`` also returns ``vertex_map``.
    """
    V, F = check_arrays(V, F)
    rng = np.random.default_rng(seed)
    n, m = V.shape[0], F.shape[0]
    vmap = rng.permutation(n)
    inverse = np.empty(n, dtype=np.int64)
    inverse[vmap] = np.arange(n)
    F2 = inverse[F[rng.permutation(m)]]
    if roll_corners:
        shift = rng.integers(0, 3, size=m)
        cols = (np.arange(3)[None, :] + shift[:, None]) % 3
        F2 = np.take_along_axis(F2, cols, axis=1)
    V2 = V[vmap].copy()
    return (V2, F2, vmap) if return_map else (V2, F2)


def unweld(V, F, *, return_map=False):
    """Every face given its own three vertices (a triangle soup), positions unchanged: what writing
    STL does, and what exporters that split vertices along UV seams and hard edges do everywhere.
    Output vertex ``3f + c`` is corner ``c`` of face ``f``; ``return_map=True`` also returns
    ``vertex_map`` (the input vertex of each output vertex). Returns new (V', F')."""
    V, F = check_arrays(V, F)
    vmap = F.ravel().copy()
    V2 = V[vmap].copy()
    F2 = np.arange(vmap.size, dtype=np.int64).reshape(-1, 3)
    return (V2, F2, vmap) if return_map else (V2, F2)


def flip_edges(V, F, fraction, *, seed=0):
    """Random edge flips: a ``fraction`` of the interior edges, drawn at random, each replaced by
    the other diagonal of its two faces (positions unchanged, the faces re-triangulated, as
    re-meshing and some exporters' triangulation of quads do).

    A flip is skipped where it would break the mesh or fold it: an edge that is not shared by
    exactly two faces, a face already flipped in this pass, a new diagonal that is already an
    edge, or a new face whose normal turns against the old faces' mean normal. So the result is
    as manifold and as consistently oriented as the input, with as many faces and vertices.
    Returns new (V', F')."""
    V, F = check_arrays(V, F)
    share = _check_fraction(fraction, "edge-flip fraction", allow_one=True)
    F2 = F.copy()
    rng = np.random.default_rng(seed)
    # every half-edge (a → b) of face f, face-major as _unique_edges numbers them; an interior
    # manifold edge has exactly two, one each way
    he = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    face_of = np.repeat(np.arange(len(F)), 3)
    pairs, he_edge = _unique_edges(F)
    order = np.argsort(he_edge, kind="stable")          # the half-edges of each edge, in order
    count = np.bincount(he_edge, minlength=len(pairs))
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    interior = np.flatnonzero(count == 2)
    picks = rng.permutation(interior)[: int(round(share * interior.size))]
    uniq = pairs[:, 0] * len(V) + pairs[:, 1]
    edges = set(uniq.tolist())
    flipped = np.zeros(len(F), dtype=bool)
    for u in picks:
        h1, h2 = order[first[u]], order[first[u] + 1]
        f, g = face_of[h1], face_of[h2]
        if flipped[f] or flipped[g] or f == g:
            continue
        a, b = he[h1]                       # a → b in f, so b → a in g if they agree in orientation
        if not (he[h2][0] == b and he[h2][1] == a):
            continue                        # inconsistently oriented pair: leave it
        c = next(int(v) for v in F2[f] if v != a and v != b)
        d = next(int(v) for v in F2[g] if v != a and v != b)
        if c == d or min(c, d) * len(V) + max(c, d) in edges:
            continue
        new_f, new_g = (a, d, c), (d, b, c)  # the quad a, d, b, c split along c–d
        n_old = np.cross(V[F2[f, 1]] - V[F2[f, 0]], V[F2[f, 2]] - V[F2[f, 0]]) + \
            np.cross(V[F2[g, 1]] - V[F2[g, 0]], V[F2[g, 2]] - V[F2[g, 0]])
        if any(np.dot(np.cross(V[t[1]] - V[t[0]], V[t[2]] - V[t[0]]), n_old) <= 0.0
               for t in (new_f, new_g)):
            continue
        F2[f], F2[g] = new_f, new_g
        edges.discard(int(uniq[u]))
        edges.add(min(c, d) * len(V) + max(c, d))
        flipped[f] = flipped[g] = True
    return V.copy(), F2
