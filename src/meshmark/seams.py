"""Seams: one surface point stored as several vertices, welded for the analysis (issue 10).

glTF, OBJ and game assets split vertices along UV seams and normal creases, so the surface the
watermark should see has fewer vertices than the file. Unwelded, a seam is a cut: the Laplacian,
the geodesic distances and the carriers' balls would see two boundaries there, and the two copies
of a seam vertex would move apart — a crack in the marked asset. So the watermark welds vertices
whose positions are exactly equal (bit for bit, as an exporter writes the copies of one point),
works on the welded mesh, and gives every copy its welded vertex's new position: formerly
coincident vertices stay coincident (zero gap), and nothing else about the file changes.

Repeated faces (the same three vertices, in any order or orientation — CAD exports and careless
merges write them) are dropped too: kept, they would count their area twice in every carrier's
weights, and a clean-up that removes them would change what the detector reads.

Exact equality, not a tolerance: a tolerance would also weld distinct vertices of a fine mesh, and
exporters write seam copies from one value. Meshes without duplicates pass through untouched
(same arrays, same order), so welding changes no result on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Welded:
    """A welded mesh and the map back to the input's vertices.

    ``vertices`` (k, 3) and ``faces`` (m', 3) are the welded mesh (faces that collapse onto a
    repeated vertex are dropped: they have no area; so are repeated faces); ``index`` (n,) gives
    each input vertex's welded vertex, in first-appearance order; ``identity`` is True when
    nothing was welded or dropped (then the arrays are the input's).
    """

    vertices: np.ndarray
    faces: np.ndarray
    index: np.ndarray
    identity: bool
    n_duplicate_faces: int = 0

    @property
    def n_merged(self) -> int:
        return int(self.index.size - self.vertices.shape[0])

    def input_vertex(self, i: int) -> int:
        """The first input vertex welded into vertex ``i`` (−1 stays −1: "no vertex")."""
        if self.identity or i < 0:
            return int(i)
        return int(np.flatnonzero(self.index == i)[0])

    def unweld(self, W) -> np.ndarray:
        """Positions of the input's vertices from welded positions ``W`` (k, 3)."""
        W = np.asarray(W)
        return W if self.identity else W[self.index]


def weld(V, F) -> Welded:
    """Weld the vertices of ``(V, F)`` whose positions are exactly equal (see the module notes)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    # +0.0 for -0.0, so that the two zeros weld (they are the same point)
    key = np.ascontiguousarray(V + 0.0).view(np.dtype((np.void, V.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if first.size == V.shape[0]:
        keep = _first_faces(F)
        if keep.all():
            return Welded(V, F, np.arange(V.shape[0]), True)
        return Welded(V, F[keep], np.arange(V.shape[0]), False, int((~keep).sum()))
    # renumber the unique vertices in order of first appearance (stable, readable results)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    index = rank[inverse.ravel()]
    Fw = index[F]
    keep = (Fw[:, 0] != Fw[:, 1]) & (Fw[:, 1] != Fw[:, 2]) & (Fw[:, 0] != Fw[:, 2])
    Fw = Fw[keep]
    first_faces = _first_faces(Fw)
    return Welded(V[first[order]], Fw[first_faces], index, False, int((~first_faces).sum()))


def _first_faces(F) -> np.ndarray:
    """Mask of the faces whose vertex set has not appeared in an earlier face."""
    if F.shape[0] == 0:
        return np.ones(0, bool)
    S = np.ascontiguousarray(np.sort(F, axis=1))
    _, first = np.unique(S.view(np.dtype((np.void, S.dtype.itemsize * 3))).ravel(),
                         return_index=True)
    keep = np.zeros(F.shape[0], bool)
    keep[first] = True
    return keep
