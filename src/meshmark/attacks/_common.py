"""Input checks and helpers the attacks share: fractions, face areas, edges, the umbrella operator."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from meshmark.errors import MeshmarkError


def _check_fraction(x, name: str, *, allow_zero: bool = True, allow_one: bool = False) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{name} must be a number, got {x!r}") from None
    lo_ok = x >= 0.0 if allow_zero else x > 0.0
    hi_ok = x <= 1.0 if allow_one else x < 1.0
    if not (np.isfinite(x) and lo_ok and hi_ok):
        rng = ("[" if allow_zero else "(") + "0, 1" + ("]" if allow_one else ")")
        raise MeshmarkError(f"{name} must lie in {rng}, got {x}")
    return x


def _whole_number(x, name: str, *, minimum: int = 0) -> int:
    """``x`` as an int of at least ``minimum`` (iterations, cells), or a one-line error."""
    try:
        n = int(x)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{name} must be an integer: {x!r}") from None
    if n < minimum or n != x:
        least = "a non-negative integer" if minimum == 0 else f"an integer of at least {minimum}"
        raise MeshmarkError(f"{name} must be {least}: {x}")
    return n


def _face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(
        np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1
    )


def _keep_faces(V: np.ndarray, F: np.ndarray, keep: np.ndarray):
    """Keep the faces in boolean mask ``keep`` and drop now-unreferenced vertices.

    Renumbering is what deleting the faces and then the unreferenced vertices in a mesh editor does:
    kept vertices and faces stay in their original relative order. Returns (V', F', vertex_map).
    """
    F_kept = F[keep]
    used = np.zeros(V.shape[0], dtype=bool)
    used[F_kept.ravel()] = True
    vertex_map = np.flatnonzero(used)
    new_index = np.full(V.shape[0], -1, dtype=np.int64)
    new_index[vertex_map] = np.arange(vertex_map.size, dtype=np.int64)
    return V[vertex_map].copy(), new_index[F_kept], vertex_map


def _unique_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (e, 2) with e[:,0] < e[:,1], and for each of the 3m half-edges
    (face-major order: (0,1), (1,2), (2,0) of each face) the index of its edge."""
    he = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    he = np.sort(he, axis=1)
    edges, inverse = np.unique(he, axis=0, return_inverse=True)
    return edges, inverse.reshape(-1)


def umbrella_operator(n: int, F: np.ndarray) -> sp.csr_matrix:
    """Row-normalised adjacency W (W @ V = mean of the 1-ring) and the has-neighbour mask."""
    edges, _ = _unique_edges(F)
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    A = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    deg = np.asarray(A.sum(axis=1)).ravel()
    inv = np.divide(1.0, deg, out=np.zeros_like(deg), where=deg > 0)
    return sp.diags(inv) @ A, deg > 0


def _random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    while True:  # a normal sample of norm ~0 has probability 0; the loop guards it anyway
        d = rng.normal(size=3)
        norm = np.linalg.norm(d)
        if norm > 1e-12:
            return d / norm
