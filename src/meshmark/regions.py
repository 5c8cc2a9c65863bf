"""Geodesic Voronoi regions around the salient points (paper sec. II-B-2b).

The paper splits the surface into the geodesic Voronoi cells
``VC(p_i) = {q in M | d(p_i, q) <= d(p_j, q) for all j != i}`` of its salient points, with ``d`` the
Fast Marching distance of eq. 6. :func:`voronoi_regions` computes them on the vertices with one
multi-source march (:func:`meshmark.geodesic.fast_marching`): vertex ``i`` belongs to the cell of
the seed whose front reached it first, i.e. the nearest seed; exact ties go to the seed listed first.

Face rule
---------
A face whose three vertices lie in one cell belongs to that cell. A face straddling cells goes to
the cell holding the *majority* of its (reachable) vertices; when its reachable vertices are all in
different cells, to the cell of the vertex nearest to its own seed (smallest ``distance``; equal
distances: the smaller region id). Faces with no reachable vertex get ``-1``. The rule uses only
labels and distances, never vertex numbers, so it is as independent of the file's vertex order as
the labels themselves.

Neighbours: two regions are adjacent when a mesh edge joins a vertex of one to a vertex of the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmark.geodesic import _check_mesh, _check_sources, fast_marching


@dataclass(frozen=True)
class Regions:
    """Geodesic Voronoi diagram of a mesh (see the module docstring for the face rule).

    Attributes
    ----------
    label : (n,) int64
        Region id per vertex (= index into ``seeds``); ``-1`` for vertices no seed can reach.
    distance : (n,) float64
        Fast Marching distance to the vertex's own seed (``inf`` where unreachable).
    seeds : (p,) int64
        Seed vertex indices, in the caller's order.
    face_label : (m,) int64
        Region id per face.
    vertices : tuple of (k,) int64 arrays
        Per region, its sorted vertex indices.
    faces : tuple of int64 arrays
        Per region, its sorted face indices.
    neighbours : tuple of int64 arrays
        Per region, the sorted ids of the regions sharing a mesh edge with it.
    """

    label: np.ndarray
    distance: np.ndarray
    seeds: np.ndarray
    face_label: np.ndarray
    vertices: tuple[np.ndarray, ...]
    faces: tuple[np.ndarray, ...]
    neighbours: tuple[np.ndarray, ...]

    @property
    def n_regions(self) -> int:
        return int(self.seeds.shape[0])


def _face_labels(F: np.ndarray, label: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Majority label per face; three different labels -> label of the nearest vertex."""
    if F.shape[0] == 0:
        return np.empty(0, np.int64)
    L = label[F]  # (m, 3)
    D = distance[F]
    out = np.full(F.shape[0], -1, np.int64)
    # majority: a label carried by at least two (reachable) corners
    for i, j in ((0, 1), (0, 2), (1, 2)):
        hit = (out < 0) & (L[:, i] == L[:, j]) & (L[:, i] >= 0)
        out[hit] = L[hit, i]
    rest = np.flatnonzero(out < 0)
    if rest.size:
        Lr = L[rest]
        Dr = np.where(Lr >= 0, D[rest], np.inf)
        Kr = np.where(Lr >= 0, Lr, np.iinfo(np.int64).max)
        rows = np.arange(rest.size)
        best = np.zeros(rest.size, np.int64)
        for k in (1, 2):  # lexicographic (distance, label) minimum over the three corners
            db = Dr[rows, best]
            better = (Dr[:, k] < db) | ((Dr[:, k] == db) & (Kr[:, k] < Kr[rows, best]))
            best[better] = k
        out[rest] = Lr[rows, best]  # stays -1 if no corner is reachable
    return out


def voronoi_regions(V, F, seeds) -> Regions:
    """Geodesic Voronoi regions of ``seeds`` on the mesh (paper sec. II-B-2b, distances of eq. 6).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    seeds : sequence of int
        Distinct seed vertex indices (e.g. the salient points); region ``r`` is the cell of
        ``seeds[r]``.

    Returns
    -------
    Regions
        Per-vertex labels and distances, per-face labels (rule in the module docstring) and the
        per-region vertex, face and neighbour lists.

    Raises
    ------
    MeshmarkError
        Malformed mesh or empty / out-of-range / duplicated seeds.
    """
    V, F_all = _check_mesh(V, F)
    # keep the caller's face numbering (``_check_mesh`` drops faces repeating a vertex)
    F = np.asarray(F).astype(np.int64, copy=False).reshape(-1, 3)
    seeds = _check_sources(seeds, V.shape[0])
    distance, label = fast_marching(V, F_all, seeds)
    p = seeds.shape[0]
    face_label = _face_labels(F, label, distance)

    vorder = np.argsort(label, kind="stable")
    vcuts = np.searchsorted(label[vorder], np.arange(p + 1))
    vertices = tuple(np.sort(vorder[vcuts[r] : vcuts[r + 1]]) for r in range(p))
    forder = np.argsort(face_label, kind="stable")
    fcuts = np.searchsorted(face_label[forder], np.arange(p + 1))
    faces = tuple(np.sort(forder[fcuts[r] : fcuts[r + 1]]) for r in range(p))

    # region adjacency from the labels at the two ends of every edge
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    la = label[E[:, 0]]
    lb = label[E[:, 1]]
    cross = (la != lb) & (la >= 0) & (lb >= 0)
    pairs = np.concatenate([np.stack([la[cross], lb[cross]], 1), np.stack([lb[cross], la[cross]], 1)])
    pairs = np.unique(pairs, axis=0) if pairs.size else np.empty((0, 2), np.int64)
    pcuts = np.searchsorted(pairs[:, 0], np.arange(p + 1))
    neighbours = tuple(pairs[pcuts[r] : pcuts[r + 1], 1].astype(np.int64) for r in range(p))

    return Regions(
        label=label,
        distance=distance,
        seeds=seeds,
        face_label=face_label,
        vertices=vertices,
        faces=faces,
        neighbours=neighbours,
    )
