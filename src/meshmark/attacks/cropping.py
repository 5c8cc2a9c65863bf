"""Attacks that cut the surface: a plane cut and a geodesic ball kept."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from meshmark.attacks._common import (
    _check_fraction,
    _face_areas,
    _keep_faces,
    _random_unit_vector,
    _unique_edges,
)
from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays


def crop_plane(V, F, fraction_removed, *, direction=None, seed=0, return_map=False):
    """Cut away about ``fraction_removed`` of the surface area with a plane.

    The plane is normal to ``direction`` (random unit vector if ``None``); the faces whose centroid
    lies farthest along ``direction`` are removed until their area is closest to the requested
    fraction (the error is at most half a face's area). Whole faces are removed, no triangle is
    split. The kept part is renumbered as deleting faces and unreferenced vertices in a mesh editor
    would: kept vertices and faces in their original order. With ``return_map=True`` also returns
    ``vertex_map`` (kept original vertex indices, increasing).
    """
    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_removed, "crop fraction")
    rng = np.random.default_rng(seed)
    if direction is None:
        d = _random_unit_vector(rng)
    else:
        d = np.asarray(direction, dtype=np.float64).reshape(-1)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise MeshmarkError("crop direction must be a finite non-zero 3-vector")
        d = d / np.linalg.norm(d)
    area = _face_areas(V, F)
    total = area.sum()
    if not total > 0:
        raise MeshmarkError("mesh has zero surface area")
    height = V[F].mean(axis=1) @ d
    order = np.argsort(-height, kind="stable")  # highest first: these go
    # prefix[k] = area of the k highest faces; take the k closest to the target (keep >= 1 face)
    prefix = np.concatenate([[0.0], np.cumsum(area[order])])[: order.size]
    n_remove = int(np.argmin(np.abs(prefix - f * total)))
    keep = np.ones(F.shape[0], dtype=bool)
    keep[order[:n_remove]] = False
    V2, F2, vmap = _keep_faces(V, F, keep)
    return (V2, F2, vmap) if return_map else (V2, F2)



def crop_ball(V, F, fraction_kept, *, center=None, seed=0, return_map=False):
    """Keep one geodesic ball holding about ``fraction_kept`` of the surface area; drop the rest.

    Distances are shortest-path distances along mesh edges (Dijkstra) from the ``center`` vertex
    (an index, or a 3D point snapped to its nearest vertex; random vertex if ``None``). A face
    belongs to the ball when all its vertices do; faces are kept in order of their farthest vertex
    until their area is closest to the requested fraction. Faces not connected to the centre are
    never kept, so on a mesh with several components the kept fraction is at most the centre
    component's share. The kept part is renumbered as in :func:`crop_plane`; ``return_map=True``
    also returns ``vertex_map``.
    """
    from scipy.sparse.csgraph import dijkstra

    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_kept, "crop-ball kept fraction", allow_zero=False)
    rng = np.random.default_rng(seed)
    n = V.shape[0]
    if center is None:
        c = int(rng.choice(np.unique(F)))
    else:
        c_arr = np.asarray(center)
        if c_arr.ndim == 0 and np.issubdtype(c_arr.dtype, np.integer):
            c = int(c_arr)
            if not 0 <= c < n:
                raise MeshmarkError(f"crop-ball centre vertex {c} out of range [0, {n})")
        elif c_arr.shape == (3,) and np.all(np.isfinite(c_arr.astype(float))):
            used = np.unique(F)
            c = int(used[np.argmin(np.linalg.norm(V[used] - c_arr.astype(float), axis=1))])
        else:
            raise MeshmarkError("crop-ball centre must be a vertex index or a 3D point")
    edges, _ = _unique_edges(F)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    # zero-length edges would vanish from a sparse matrix; a tiny positive length keeps them
    length = np.maximum(length, 1e-300)
    G = sp.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    dist = dijkstra(G, directed=False, indices=c)
    face_key = dist[F].max(axis=1)
    area = _face_areas(V, F)
    total = area.sum()
    if not total > 0:
        raise MeshmarkError("mesh has zero surface area")
    order = np.argsort(face_key, kind="stable")
    reachable = np.isfinite(face_key[order])
    n_reach = int(reachable.sum())
    # prefix[k-1] = area of the k nearest faces; take the k closest to the target (k >= 1)
    prefix = np.cumsum(area[order[:n_reach]])
    k = int(np.argmin(np.abs(prefix - f * total))) + 1
    keep = np.zeros(F.shape[0], dtype=bool)
    keep[order[:k]] = True
    V2, F2, vmap = _keep_faces(V, F, keep)
    return (V2, F2, vmap) if return_map else (V2, F2)
