"""Attacks that resample the surface: quadric simplification, subdivision, vertex clustering."""

from __future__ import annotations

import numpy as np

from meshmark.attacks._common import _check_fraction, _keep_faces, _unique_edges, _whole_number
from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays


def simplify(V, F, fraction_removed, *, method="fast", seed=0):
    """Quadric-error edge-collapse simplification removing ``fraction_removed`` of the faces.

    The target face count is ``round(m · (1 − fraction_removed))``.

    * ``"fast"``: fast-simplification (Garland–Heckbert quadrics, Fast-Quadric-Mesh-Simplification);
      fastest, but its result can lie farther from the input than a careful decimator's.
    * ``"qslim"``: libigl's ``qslim`` (needs the ``libigl`` package), slower, higher quality.

    Both implementations are deterministic; ``seed`` is accepted for a uniform attack signature.
    Returns new (V', F') with unreferenced vertices removed.
    """
    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_removed, "simplification fraction")
    del seed  # deterministic algorithms
    m = F.shape[0]
    target = int(round(m * (1.0 - f)))
    if target >= m:
        return V.copy(), F.copy()
    if target < 4:
        raise MeshmarkError(f"simplification would leave {target} faces; at least 4 are needed")
    if method == "fast":
        import fast_simplification

        # fresh writable copies: the extension rejects read-only views
        V2, F2 = fast_simplification.simplify(
            np.array(V, dtype=np.float64, order="C"), np.array(F, dtype=np.int32, order="C"),
            target_count=target,
        )
    elif method == "qslim":
        try:
            import igl
        except ImportError:  # pragma: no cover - libigl is a dependency of meshmark
            raise MeshmarkError("method 'qslim' needs the libigl package") from None
        res = igl.qslim(
            np.array(V, dtype=np.float64, order="F"), np.array(F, dtype=np.int32, order="F"), target
        )
        # libigl >= 2.6 returns (U, G, J, I); the older pybind11 bindings prepend a success flag
        V2, F2 = (res[1], res[2]) if len(res) == 5 else (res[0], res[1])
    else:
        raise MeshmarkError(f"simplification method must be 'fast' or 'qslim', got {method!r}")
    V2 = np.ascontiguousarray(V2, dtype=np.float64)
    F2 = np.ascontiguousarray(F2, dtype=np.int64)
    if F2.shape[0] == 0:
        raise MeshmarkError("simplification removed every face")
    V2, F2, _ = _keep_faces(V2, F2, np.ones(F2.shape[0], dtype=bool))
    return V2, F2


def subdivide(V, F, *, scheme="midpoint", return_map=False):
    """One step of 1-to-4 subdivision.

    * ``"midpoint"``: a new vertex at each edge midpoint; the surface does not move.
    * ``"loop"``: Loop subdivision (libigl's ``loop``); the original vertices move too.

    The input vertices keep their indices 0..n−1 and the edge vertices follow, so ``vertex_map``
    (with ``return_map=True``) is ``[0, 1, …, n−1, −1, …, −1]``.
    """
    V, F = check_arrays(V, F)
    n = V.shape[0]
    if scheme == "midpoint":
        edges, he_edge = _unique_edges(F)
        Vn = np.vstack([V, 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])])
        e = (he_edge + n).reshape(-1, 3)  # e[:,k] = vertex on edge (corner k, corner k+1)
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        ab, bc, ca = e[:, 0], e[:, 1], e[:, 2]
        Fn = np.concatenate(
            [
                np.stack([a, ab, ca], axis=1),
                np.stack([ab, b, bc], axis=1),
                np.stack([ca, bc, c], axis=1),
                np.stack([ab, bc, ca], axis=1),
            ]
        )
    elif scheme == "loop":
        import igl

        Vn, Fn = igl.loop(np.ascontiguousarray(V), np.ascontiguousarray(F))
        Vn = np.ascontiguousarray(Vn, dtype=np.float64)
        Fn = np.ascontiguousarray(Fn, dtype=np.int64)
    else:
        raise MeshmarkError(f"subdivision scheme must be 'midpoint' or 'loop', got {scheme!r}")
    if not return_map:
        return Vn, Fn
    vmap = np.full(Vn.shape[0], -1, dtype=np.int64)
    vmap[:n] = np.arange(n)
    return Vn, Fn, vmap


def cluster(V, F, cells):
    """Vertex-clustering decimation (Rossignac & Borrel 1993): the bounding box cut into cubes,
    ``cells`` along its longest side; the vertices of each cube merged into their mean, faces
    that collapse (two corners in one cube) dropped, and so are repeated faces. A re-sampling
    quite unlike quadric simplification — positions are averaged, not optimised, and the result
    may be non-manifold where a cube merges two sheets. Output vertices are ordered by the first
    input vertex of their cube. Returns new (V', F')."""
    V, F = check_arrays(V, F)
    cells = _whole_number(cells, "clustering cells along the longest side", minimum=1)
    lo = V.min(axis=0)
    size = float((V.max(axis=0) - lo).max()) / cells
    if size <= 0.0:
        raise MeshmarkError("clustering needs a mesh with some extent")
    idx = np.minimum(np.floor((V - lo) / size).astype(np.int64), cells - 1)
    _, first, label = np.unique(idx, axis=0, return_index=True, return_inverse=True)
    label = label.ravel()
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)   # clusters in first-vertex order
    label = rank[label]
    k = first.size
    count = np.bincount(label, minlength=k).astype(np.float64)
    P = np.column_stack([np.bincount(label, weights=V[:, j], minlength=k) for j in range(3)])
    P /= count[:, None]
    G = label[F]
    keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])
    G = G[keep]
    if G.shape[0] == 0:
        raise MeshmarkError(f"clustering into {cells} cells along the longest side collapsed every face")
    _, once = np.unique(np.sort(G, axis=1), axis=0, return_index=True)
    G = G[np.sort(once)]       # repeated faces once, in their first order
    P2, G2, _ = _keep_faces(P, G, np.ones(G.shape[0], dtype=bool))
    return P2, G2
