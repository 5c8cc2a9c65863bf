"""Meshes: the public home of mesh I/O, and a topological check of a mesh.

:class:`Mesh`, :func:`load_mesh`, :func:`save_mesh`, :func:`mesh_from_arrays` and :func:`atomic_write`
live in :mod:`meshmark.io` (one module per format; the module docstring there says how files are kept
as they are) and are re-exported here, the import path the rest of meshmark uses. This module holds
what is not I/O: :func:`check_arrays`, the validation every algorithm module shares, and
:func:`check_mesh` with its :class:`MeshReport`.
"""

from __future__ import annotations

import os  # noqa: F401  (kept as an attribute: tests patch os.fsync/os.replace through meshmark.mesh.os)
from dataclasses import dataclass

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.io import Mesh, load_mesh, mesh_from_arrays, save_mesh, stored_vertices
from meshmark.io import atomic_write as atomic_write
from meshmark.io import file_sha256 as file_sha256
from meshmark.io.core import _check_arrays

__all__ = [
    "Mesh",
    "MeshReport",
    "check_arrays",
    "check_mesh",
    "load_mesh",
    "mesh_from_arrays",
    "save_mesh",
    "stored_vertices",
]


@dataclass(frozen=True)
class MeshReport:
    """Result of :func:`check_mesh`; ``to_dict()`` is JSON-able (no NaN)."""

    n_vertices: int
    n_faces: int
    n_edges: int
    n_components: int
    n_boundary_edges: int
    n_boundary_loops: int
    n_nonmanifold_edges: int
    n_nonmanifold_vertices: int
    n_unreferenced_vertices: int
    n_degenerate_faces: int
    euler_characteristic: int
    genus: int | None
    is_closed: bool
    is_manifold: bool
    is_oriented: bool
    bbox_diagonal: float

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def check_arrays(
    V, F, *, name: str | None = None, allow_no_faces: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Validate the computation arrays of a triangle mesh (the check every algorithm module shares).

    Parameters
    ----------
    V : (n, 3) array-like — vertex positions, n ≥ 1, all finite.
    F : (m, 3) array-like of integers — vertex indices in ``[0, n)``; m ≥ 1 unless ``allow_no_faces``.
    name : str, optional — prefixed to the error messages (``"mesh 1: faces must …"``).
    allow_no_faces : bool — accept m = 0 (then the dtype of ``F`` is not checked).

    Returns
    -------
    V : (n, 3) float64, C-contiguous; F : (m, 3) int64, C-contiguous. The inputs themselves when
    they already are so (no copy): callers must not write to them.

    Raises
    ------
    MeshmarkError
        One line naming the problem: shape, dtype, NaN / inf coordinates, index out of range.
    """
    pre = f"{name}: " if name else ""
    try:
        V = np.asarray(V, dtype=np.float64)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{pre}vertices must be a numeric (n, 3) array") from None
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise MeshmarkError(f"{pre}vertices must be a non-empty (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.shape[0] == 0 and not allow_no_faces):
        what = "an" if allow_no_faces else "a non-empty"
        raise MeshmarkError(f"{pre}faces must be {what} (m, 3) array, got shape {F.shape}")
    if F.size and not np.issubdtype(F.dtype, np.integer):
        raise MeshmarkError(f"{pre}faces must be integer vertex indices, got dtype {F.dtype}")
    if not np.all(np.isfinite(V)):
        raise MeshmarkError(f"{pre}vertices contain NaN or infinite coordinates")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise MeshmarkError(f"{pre}face index out of range [0, {V.shape[0]})")
    return np.ascontiguousarray(V), F


#: components with less than this share of the surface area do not count for its size
TINY_PART = 0.01


def component_labels(F, n: int) -> np.ndarray:
    """The connected component of each of ``n`` vertices, edges taken from the faces F."""
    F = np.asarray(F)
    return _components(n, np.concatenate([F[:, 0], F[:, 1]]),
                       np.concatenate([F[:, 1], F[:, 2]]))[1]


def surface_diagonal(V, F, *, area=None, labels=None) -> float:
    """Bounding-box diagonal of the surface: the vertices of the connected components that hold at
    least ``TINY_PART`` of its area (all of them when none does).

    The size every relative figure is measured against (carrier radii, the distortion bound).
    Unreferenced vertices are not part of the surface, and tiny parts are left out so that neither
    can rescale it: one small triangle added ten diagonals away would otherwise change the radii the
    detector searches and hide every local carrier. ``area``: the lumped vertex areas, ``labels``:
    :func:`component_labels` of F, if known.
    """
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F)
    if F.size == 0:
        return 0.0
    n = len(V)
    if area is None:
        e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
        fa = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        area = np.bincount(F.ravel(), weights=np.repeat(fa / 3.0, 3), minlength=n)
    if labels is None:
        labels = component_labels(F, n)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    share = np.bincount(labels, weights=area)
    share = share / share.sum() if share.sum() > 0 else share
    keep = used & (share[labels] >= TINY_PART)
    if not keep.any():
        keep = used
    P = V[keep]
    return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))


# --- checking ----------------------------------------------------------------------------------


def _components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph on ``n`` nodes with edges ``(a[i], b[i])``:
    ``(count, label per node)``, labels numbered in order of each component's smallest node (as
    scipy.sparse.csgraph.connected_components numbers them; a test compares the two).

    Union–find in whole-array steps: every edge between two trees hooks the larger root under the
    smaller, then pointer jumping makes every node point at its root, until no edge joins two trees;
    the root is then each component's smallest node. In numpy because importing scipy.sparse's
    graph module took half of ``meshmark info`` (0.47 of ~1.0 s on bunny, issue 9)."""
    parent = np.arange(n, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64).ravel()
    b = np.asarray(b, dtype=np.int64).ravel()
    while a.size:
        ra, rb = parent[a], parent[b]
        join = ra != rb
        if not join.any():
            break
        a, b, ra, rb = a[join], b[join], ra[join], rb[join]  # edges inside a tree stay inside
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    roots, labels = np.unique(parent, return_inverse=True)
    return int(roots.size), labels.reshape(-1)


def check_mesh(V, F) -> MeshReport:
    """Topological and geometric summary of a triangle mesh (V (n,3) float64, F (m,3) int64).

    * components: connected components of the vertices referenced by faces;
    * edges: unique undirected edges of faces without a repeated index; an edge in one face is a
      boundary edge, in more than two a non-manifold edge;
    * boundary loops: cycle rank E_b − V_b + C_b of the boundary-edge graph, which counts two loops
      touching at a vertex as two;
    * non-manifold vertices: referenced vertices whose incident faces form more than one edge-connected
      fan (a bow-tie); vertices only on non-manifold edges are counted by the edge count instead;
    * degenerate faces: a repeated vertex index or (near-)zero area, |e1 × e2| ≤ 1e-12·(longest edge)²;
      faces with a repeated index are left out of the edge / Euler analysis;
    * genus: per component χ = V − E + F = 2 − 2g − b, summed over components. It is ``None`` when the
      mesh has non-manifold edges or vertices, or 2 − χ − b is odd or negative for a component (e.g. a
      Möbius strip). The formula assumes an orientable surface; ``is_oriented`` says whether every
      interior edge is used once in each direction.
    """
    V, F = _check_arrays(V, F)
    n, m = len(V), len(F)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if n else 0.0
    referenced = np.zeros(n, bool)
    referenced[F.ravel()] = True
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    T = V[F]
    e = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]], axis=1)
    longest2 = (e**2).sum(axis=2).max(axis=1)
    area2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
    degenerate = rep | (area2 <= 1e-12 * longest2)

    Fg = F[~rep]
    mg = len(Fg)
    he = np.concatenate([Fg[:, [0, 1]], Fg[:, [1, 2]], Fg[:, [2, 0]]])  # directed half-edges
    und = np.sort(he, axis=1)
    if mg:
        # 1-D integer keys: much faster than np.unique(axis=0)
        ukey, ecount = np.unique(und[:, 0] * n + und[:, 1], return_counts=True)
        uedges = np.stack([ukey // n, ukey % n], axis=1)
        _, dcount = np.unique(he[:, 0] * n + he[:, 1], return_counts=True)
    else:
        uedges = np.zeros((0, 2), np.int64)
        ecount = dcount = np.zeros(0, np.int64)
    boundary = ecount == 1
    n_nm_edges = int((ecount > 2).sum())
    is_oriented = bool((dcount <= 1).all())

    # components over all faces (a repeated-index face still connects its vertices)
    _, labels = _components(n, np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1],
                                                                                  F[:, 2]]))
    comp_ids, comp = np.unique(labels[referenced], return_inverse=True)
    n_comp = len(comp_ids)
    comp_of = np.full(n, -1, np.int64)
    comp_of[referenced] = comp.ravel()

    # non-manifold vertices: count edge-connected fans of corners around each vertex
    n_nm_verts = 0
    if mg:
        cv = Fg.ravel()  # corner c = 3*f + k has vertex Fg[f, k]
        nxt = Fg[:, [1, 2, 0]].ravel()
        prv = Fg[:, [2, 0, 1]].ravel()
        corner = np.arange(3 * mg)
        key = np.concatenate([cv * n + nxt, cv * n + prv])
        cid = np.concatenate([corner, corner])
        o = np.argsort(key, kind="stable")
        key, cid = key[o], cid[o]
        same = key[1:] == key[:-1]
        _, clab = _components(3 * mg, cid[:-1][same], cid[1:][same])
        fans = np.unique(cv * (3 * mg) + clab)  # distinct (vertex, fan) pairs
        nfan = np.bincount(fans // (3 * mg), minlength=n)
        n_nm_verts = int((nfan > 1).sum())

    # Euler characteristic and boundary loops per component
    refg = np.zeros(n, bool)
    refg[Fg.ravel()] = True
    Vc = np.bincount(comp_of[refg], minlength=n_comp)
    Ec = np.bincount(comp_of[uedges[:, 0]], minlength=n_comp)
    Fc = np.bincount(comp_of[Fg[:, 0]], minlength=n_comp)
    chi_c = Vc - Ec + Fc
    bed = uedges[boundary]
    if len(bed):
        bverts = np.unique(bed)
        _, blab = _components(n, bed[:, 0], bed[:, 1])
        Eb = np.bincount(comp_of[bed[:, 0]], minlength=n_comp)
        Vb = np.bincount(comp_of[bverts], minlength=n_comp)
        _, first = np.unique(blab[bverts], return_index=True)  # one vertex per boundary graph part
        Cb = np.bincount(comp_of[bverts[first]], minlength=n_comp)
        b_c = Eb - Vb + Cb
    else:
        b_c = np.zeros(n_comp, np.int64)
    genus = None
    if n_nm_edges == 0 and n_nm_verts == 0:
        g2 = 2 - chi_c - b_c
        has_faces = Fc > 0
        if np.all(g2[has_faces] >= 0) and np.all(g2[has_faces] % 2 == 0):
            genus = int(g2[has_faces].sum() // 2)
    return MeshReport(
        n_vertices=n,
        n_faces=m,
        n_edges=len(uedges),
        n_components=n_comp,
        n_boundary_edges=int(boundary.sum()),
        n_boundary_loops=int(b_c.sum()),
        n_nonmanifold_edges=n_nm_edges,
        n_nonmanifold_vertices=n_nm_verts,
        n_unreferenced_vertices=int((~referenced).sum()),
        n_degenerate_faces=int(degenerate.sum()),
        euler_characteristic=int(chi_c.sum()),
        genus=genus,
        is_closed=bool(len(bed) == 0 and n_nm_edges == 0),
        is_manifold=bool(n_nm_edges == 0 and n_nm_verts == 0),
        is_oriented=is_oriented,
        bbox_diagonal=diag,
    )
