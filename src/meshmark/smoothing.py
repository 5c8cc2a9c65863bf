"""The analysis surface: one implicit smoothing step ``(I − λQ) S = V`` (Q the cotan stiffness, eq. 3).

The local carriers are found and measured on S, never on the raw positions (why, and why this step:
:func:`analysis_surface`). The embedder needs S of every intermediate mesh — one per joint step,
20–30 per embedding — and the matrix ``I − λQ(V)`` changes with V only in its values: its sparsity
pattern is the mesh's edge graph. :class:`Smoother` therefore computes the pattern, the
fill-reducing ordering and the symbolic factorisation once per face set, and each call only
refactors the values (QDLDL's LDLᵀ, the factorisation inside OSQP). On large meshes the factor's
fill outgrows the mesh and Jacobi-preconditioned conjugate gradients are faster (the matrix is
I plus a Laplacian at the sampling scale: 67–150 iterations to 1e-12 on bunny, dragon and igea).

Measured on this machine (``python benchmarks/bench_smoothing.py``, docs/bench/smoothing.txt):
one solve by each route on the shared meshes, against CHOLMOD (cholespy) factoring from scratch.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from meshmark.mesh import check_arrays
from meshmark.spectral import DEGENERATE_REL, SIN_FLOOR


@njit(cache=True)
def _values(V, F, edge_pos, diag_pos, lam, nnz, sin_floor, degenerate_rel):
    """The upper triangle's values of ``I − λQ(V)`` on the fixed pattern, in one pass over the
    corners, with the cotangents (sine floor, degenerate faces) of
    :func:`meshmark.spectral.cotan_stiffness` — a numba copy of its formula, because assembling it
    by scipy took 30 of the 40 ms a step's solve cost on the bunny (tests compare the two)."""
    m = F.shape[0]
    dbl = np.empty(m)
    for f in range(m):
        a0 = V[F[f, 1], 0] - V[F[f, 0], 0]
        a1 = V[F[f, 1], 1] - V[F[f, 0], 1]
        a2 = V[F[f, 1], 2] - V[F[f, 0], 2]
        b0 = V[F[f, 2], 0] - V[F[f, 0], 0]
        b1 = V[F[f, 2], 1] - V[F[f, 0], 1]
        b2 = V[F[f, 2], 2] - V[F[f, 0], 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        dbl[f] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    mean = dbl.mean() if m > 0 else 0.0
    data = np.zeros(nnz)
    for i in range(diag_pos.size):
        data[diag_pos[i]] = 1.0
    tiny = np.finfo(np.float64).tiny
    for f in range(m):
        if dbl[f] <= degenerate_rel * mean:
            continue  # a degenerate face carries no stiffness (its slots stay as they are)
        for c in range(3):
            p = F[f, c]
            q = F[f, (c + 1) % 3]
            r = F[f, (c + 2) % 3]
            a0 = V[q, 0] - V[p, 0]
            a1 = V[q, 1] - V[p, 1]
            a2 = V[q, 2] - V[p, 2]
            b0 = V[r, 0] - V[p, 0]
            b1 = V[r, 1] - V[p, 1]
            b2 = V[r, 2] - V[p, 2]
            dot = a0 * b0 + a1 * b1 + a2 * b2
            x0 = a1 * b2 - a2 * b1
            x1 = a2 * b0 - a0 * b2
            x2 = a0 * b1 - a1 * b0
            cross = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            lens = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) * np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
            w = 0.5 * dot / max(cross, sin_floor * lens + tiny)
            # Q_qr = w off the diagonal, Q_qq = Q_rr −= w: I − λQ gets −λw and +λw twice
            data[edge_pos[3 * f + c]] -= lam * w
            data[diag_pos[q]] += lam * w
            data[diag_pos[r]] += lam * w
    return data


class Smoother:
    """``V -> S`` solving ``(I − λQ(V)) S = V`` for one face set and many vertex positions.

    The upper triangle of ``I − λQ`` has one entry per mesh edge and per vertex whatever V is
    (a cotangent that vanishes is stored as an explicit zero), so the LDLᵀ factor's structure
    is computed at the first call and every later call refactors the values only.

    Parameters
    ----------
    F : (m, 3) int faces; n : vertex count; smoothing : λ (0: S = V).
    """

    def __init__(self, F, n: int, smoothing: float = 1.0):
        F = np.ascontiguousarray(F, dtype=np.int64)
        self.n = int(n)
        self.smoothing = float(smoothing)
        self.F = F
        # corner c of a face is opposite the edge (F[:, c+1], F[:, c+2])
        a = np.roll(F, -1, axis=1).ravel()
        b = np.roll(F, -2, axis=1).ravel()
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        diag = np.arange(self.n, dtype=np.int64)
        # upper-triangular CSC: column hi holds rows lo < hi (edges) and the diagonal
        rows = np.concatenate([lo, diag])
        cols = np.concatenate([hi, diag])
        key = cols * self.n + rows                 # column-major order, rows sorted in a column
        uniq, inverse = np.unique(key, return_inverse=True)
        self._edge_pos = inverse[: lo.size]        # data slot of each corner's opposite edge
        self._diag_pos = inverse[lo.size:]         # data slot of each vertex's diagonal
        self._nnz = uniq.size
        self._indices = (uniq % self.n).astype(np.int64)
        self._indptr = np.searchsorted(uniq // self.n, np.arange(self.n + 1)).astype(np.int64)
        self._solver = None
        self._A = None

    def matrix(self, V) -> sp.csc_matrix:
        """The upper triangle of ``I − λQ(V)`` on the fixed pattern (explicit zeros kept); the same
        matrix object every call, its values overwritten (building a new one cost more than the
        values)."""
        data = _values(np.ascontiguousarray(V, dtype=np.float64), self.F, self._edge_pos,
                       self._diag_pos, self.smoothing, self._nnz, SIN_FLOOR, DEGENERATE_REL)
        if self._A is None:
            self._A = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        else:
            self._A.data[:] = data
        return self._A

    def __call__(self, V) -> np.ndarray:
        V, _ = check_arrays(V, self.F)
        if self.smoothing <= 0:
            return V
        if V.shape[0] != self.n:
            raise ValueError(f"Smoother built for {self.n} vertices, got {V.shape[0]}")
        U = self.matrix(V)
        if self.n > DIRECT_MAX_VERTICES:
            S = _conjugate_gradients(U, V)
            if S is not None:
                return S
        import qdldl

        if self._solver is None:
            self._solver = qdldl.Solver(U, upper=True)
        else:
            self._solver.update(U, upper=True)
        return np.column_stack([self._solver.solve(np.ascontiguousarray(V[:, k]))
                                for k in range(3)])


#: Above this many vertices the smoothing step is solved by conjugate gradients instead of the
#: LDLᵀ factor, whose fill grows faster than the mesh. Measured (docs/bench/smoothing.txt, all three
#: coordinates): the refactored LDLᵀ takes 0.025 s on bunny_12942v, 0.071 s on dragon (50k) and
#: 2.1 s on igea (134k); Jacobi-preconditioned CG to a relative residual of 1e-12 0.13 / 0.31 /
#: 0.51 s.
DIRECT_MAX_VERTICES = 80_000
#: CG's relative residual; the solution then agrees with the direct one to ~1e-12 of its size
CG_RTOL = 1e-12
CG_MAX_ITERATIONS = 3000


def _conjugate_gradients(U, V) -> np.ndarray | None:
    """``A⁻¹ V`` by Jacobi-preconditioned CG per coordinate, A = U + Uᵀ − diag(U) (U its upper
    triangle), started from V itself (S is V smoothed); ``None`` if a coordinate does not converge
    (a mesh of extreme slivers), for the caller to factor instead."""
    from scipy.sparse.linalg import cg

    d = U.diagonal()
    A = (U + U.T).tocsr()
    A.setdiag(d)
    M = sp.diags(1.0 / d)
    cols = []
    for k in range(3):
        x, info = cg(A, V[:, k], x0=V[:, k].copy(), rtol=CG_RTOL, maxiter=CG_MAX_ITERATIONS, M=M)
        if info != 0:
            return None
        cols.append(x)
    return np.column_stack(cols)


def analysis_surface(V, F, smoothing: float = 1.0, *, smoother: Smoother | None = None
                     ) -> np.ndarray:
    """The surface the local carriers are measured on: one implicit smoothing step ``(I − λQ) S = V``.

    Q is the cotan stiffness (eq. 3): its weights are angles only, so the step is invariant to
    rotation, scale and translation, and it involves no global quantity (no total area, no λ₂) — a
    crop changes S only near the cut, decaying ring by ring. Unit mass makes the step length about
    λ vertex areas, i.e. it smooths at the sampling scale: it removes the vertex-level ripples an
    embedding adds (Cho's bins are narrower than an edge) and leaves shapes at the carriers' scale
    (tens of edges) alone. Measured with prototype scripts (docs/crop-carriers.md): on the raw
    positions, the ripples changed the lumped areas and the mean normals enough to move a carrier's
    origin by 0.1–0.9 of a bin width per embedding step, and most carriers never converged.
    ``λ = 0`` returns V.

    ``I − λQ`` is symmetric positive definite (Q is negative semi-definite), solved by a sparse
    LDLᵀ factor up to ``DIRECT_MAX_VERTICES`` and by conjugate gradients above (:class:`Smoother`;
    pass one to reuse its symbolic factorisation across calls on the same faces).
    """
    V, F = check_arrays(V, F)
    if smoothing <= 0:
        return V
    if smoother is None or smoother.smoothing != smoothing or smoother.n != V.shape[0] \
            or not np.array_equal(smoother.F, F):
        smoother = Smoother(F, V.shape[0], smoothing)  # not built for these faces
    return smoother(V)
