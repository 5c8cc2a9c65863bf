"""Per-mesh geometry, computed once and passed down: positions, faces, lumped vertex areas (eq. 2),
vertex normals and vector areas, the surface's diagonal and a spatial hash of the vertices.

Every stage after the analysis surface (the carrier search, the carriers, the joint embedding and its
verification) works on a :class:`Geometry`; the embedder computes one per joint step, so its sums run
in one numba pass (:func:`vertex_areas_normals`) and what depends on the faces alone (their connected
components) can be passed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays, surface_diagonal


@dataclass(frozen=True)
class Geometry:
    """What every stage needs of one mesh: positions, faces, vertex areas and normals, a grid.

    Attributes
    ----------
    V : (n, 3) float64, F : (m, 3) int64
    area : (n,) lumped vertex area (eq. 2; 0 for unreferenced vertices)
    normal : (n, 3) unit area-weighted vertex normals (0 where undefined)
    diagonal : the surface's size, :func:`meshmark.mesh.surface_diagonal` (tiny parts left out)
    grid : spatial hash of the vertices (see :func:`build_grid`)
    vector_area : (n, 3) a third of the adjacent faces' vector areas ``½(b − a)×(c − a)``
    """

    V: np.ndarray
    F: np.ndarray
    area: np.ndarray
    normal: np.ndarray
    diagonal: float
    grid: tuple
    vector_area: np.ndarray | None = None

    @property
    def total_area(self) -> float:
        return float(self.area.sum())

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(V[order], area[order], arange)``: the grid's vertices stored in cell order, for the
        ball kernels (:mod:`meshmark.carriers`), which then read memory in sequence instead of
        jumping through ``order`` — the same vertices summed in the same order, so the same
        floating-point results."""
        order = self.grid[4]
        return (np.ascontiguousarray(self.V[order]), np.ascontiguousarray(self.area[order]),
                np.arange(order.size, dtype=np.int64))


def face_normals_areas(V, F):
    """Unit face normals (m, 3) and face areas (m,)."""
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    dbl = np.linalg.norm(c, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = np.where(dbl[:, None] > 0, c / np.where(dbl > 0, dbl, 1.0)[:, None], 0.0)
    return nrm, 0.5 * dbl


def vertex_areas_normals(V, F, *, vector: bool = False):
    """Lumped vertex areas (n,) (eq. 2) and unit area-weighted vertex normals (n, 3); with
    ``vector`` also the vertex vector areas (n, 3), a third of the adjacent faces' vector areas."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    area, acc = _corner_sums(V, F)
    length = np.linalg.norm(acc, axis=1)
    normal = np.where(length[:, None] > 0, acc / np.where(length > 0, length, 1.0)[:, None], 0.0)
    return (area, normal, acc / 3.0) if vector else (area, normal)


@njit(cache=True)
def _corner_sums(V, F):
    """Per vertex, the sums over its corners of a third of the face area and of the face's vector
    area ``unit normal × area`` — in one pass, in the order (and with the operations) of
    ``np.bincount`` over ``F.ravel()`` of :func:`face_normals_areas`' values, so bit for bit the
    same (a test compares them); the embedder computes them at every joint step."""
    n = V.shape[0]
    area = np.zeros(n)
    acc = np.zeros((n, 3))
    for f in range(F.shape[0]):
        i, j, k = F[f, 0], F[f, 1], F[f, 2]
        a0 = V[j, 0] - V[i, 0]
        a1 = V[j, 1] - V[i, 1]
        a2 = V[j, 2] - V[i, 2]
        b0 = V[k, 0] - V[i, 0]
        b1 = V[k, 1] - V[i, 1]
        b2 = V[k, 2] - V[i, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        dbl = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        fa = 0.5 * dbl
        if dbl > 0:
            v0 = c0 / dbl * fa
            v1 = c1 / dbl * fa
            v2 = c2 / dbl * fa
        else:
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
        third = fa / 3.0
        for q in (i, j, k):
            area[q] += third
            acc[q, 0] += v0
            acc[q, 1] += v1
            acc[q, 2] += v2
    return area, acc


def geometry(V, F, *, cell: float | None = None, labels=None) -> Geometry:
    """Compute the per-mesh data once (see :class:`Geometry`).

    ``cell`` is the spatial-hash cell size (default 4 % of the diagonal); ``labels``: the faces'
    connected components, :func:`meshmark.mesh.component_labels`, if the caller has them (they
    depend on F only; the embedder computes a geometry at every joint step).
    """
    V, F = check_arrays(V, F)
    area, normal, vector_area = vertex_areas_normals(V, F, vector=True)
    used = area > 0
    if not used.any():
        raise MeshmarkError("mesh has zero surface area")
    diag = surface_diagonal(V, F, area=area, labels=labels)
    cell = 0.04 * diag if cell is None else float(cell)
    return Geometry(V=V, F=F, area=area, normal=normal, diagonal=diag,
                    grid=build_grid(V, area, cell), vector_area=vector_area)


# --- spatial hash ----------------------------------------------------------------------------------


def build_grid(V, area, cell):
    """Sort the vertices of positive area into cubic cells of side ``cell``.

    Returns ``(lo, cell, dims, start, order)``: cell ``(i, j, k)`` holds the vertices
    ``order[start[q]:start[q + 1]]`` with ``q = (i·dims[1] + j)·dims[2] + k``.
    """
    idx = np.flatnonzero(area > 0)
    P = V[idx]
    lo = P.min(0) - 1e-9 * max(cell, 1e-300)
    cell = max(cell, 1e-300)
    ijk = np.floor((P - lo) / cell).astype(np.int64)
    dims = ijk.max(0) + 1
    # keep the table small on needle-shaped meshes: at most ~64 cells per vertex
    while np.prod(dims) > 64 * max(len(idx), 1):
        cell *= 2.0
        ijk = np.floor((P - lo) / cell).astype(np.int64)
        dims = ijk.max(0) + 1
    q = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(q, kind="stable")
    start = np.searchsorted(q[order], np.arange(int(np.prod(dims)) + 1))
    return (lo.astype(np.float64), float(cell), dims.astype(np.int64), start.astype(np.int64),
            idx[order].astype(np.int64))
