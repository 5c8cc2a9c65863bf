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
from numba import njit, prange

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
    is computed at the first call and every later call refactors the values only. On the
    conjugate-gradient route the full symmetric matrix is gathered from those values into a
    fixed CSR pattern, and each call starts from the previous call's solution moved by the
    change of V (the embedder's steps move V by a fraction of a bin width).

    Parameters
    ----------
    F : (m, 3) int faces; n : vertex count; smoothing : λ (0: S = V).
    route : "direct" (LDLᵀ), "cg" (:func:`_block_cg`; falls back to the factor if it does not
        converge) or "auto": CG above ``DIRECT_MAX_VERTICES`` vertices, the factor below.
    """

    def __init__(self, F, n: int, smoothing: float = 1.0, *, route: str = "auto"):
        if route not in ("auto", "direct", "cg"):
            raise ValueError(f"route must be 'auto', 'direct' or 'cg', not {route!r}")
        F = np.ascontiguousarray(F, dtype=np.int64)
        self.n = int(n)
        self.smoothing = float(smoothing)
        self.F = F
        self.route = ("cg" if self.n > DIRECT_MAX_VERTICES else "direct") if route == "auto" \
            else route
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
        self._full = None      # CG route: (indptr, indices, source slot in the upper data)
        self._last = None      # CG route: (V, S) of the previous call, its warm start

    def serves(self, F, n: int, smoothing: float) -> bool:
        """Whether this Smoother was built for these faces, vertex count and λ."""
        return self.smoothing == smoothing and self.n == n and np.array_equal(self.F, F)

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

    def _full_pattern(self):
        """The full symmetric matrix's CSR pattern, and for each of its slots the upper slot its
        value comes from (an upper CSC column is a lower CSR row, so each edge slot appears twice)."""
        if self._full is None:
            col = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(self._indptr))
            row = self._indices
            slot = np.arange(self._nnz, dtype=np.int64)
            off = row != col
            r = np.concatenate([row, col[off]])
            c = np.concatenate([col, row[off]])
            src = np.concatenate([slot, slot[off]])
            order = np.lexsort((c, r))
            indptr = np.searchsorted(r[order], np.arange(self.n + 1)).astype(np.int64)
            self._full = (indptr, c[order].astype(np.int64), src[order])
        return self._full

    def __call__(self, V) -> np.ndarray:
        V, _ = check_arrays(V, self.F)
        if self.smoothing <= 0:
            return V
        if V.shape[0] != self.n:
            raise ValueError(f"Smoother built for {self.n} vertices, got {V.shape[0]}")
        U = self.matrix(V)
        if self.route == "cg":
            indptr, indices, src = self._full_pattern()
            # solved about the centroid: I − λQ maps constants to themselves (Q's rows sum to 0),
            # so S − o = (I − λQ)⁻¹(V − o) for any o, and CG's relative residual is then one of
            # the shape, not of where it lies (a scan in site coordinates, 10⁴ × its size from
            # the origin, would otherwise be solved to 10⁴ × the tolerance of its shape)
            o = V.mean(axis=0)
            B = V - o
            X0 = B.copy() if self._last is None else self._last[1] - o + (V - self._last[0])
            S, ok = _block_cg(indptr, indices, U.data[src], B, X0, CG_RTOL, CG_MAX_ITERATIONS)
            if ok:
                S += o
                self._last = (V.copy(), S.copy())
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
#: coordinates, 2026-12-17): the refactored LDLᵀ takes 0.016 s on bunny_12942v, 0.043 s on dragon
#: (50k) and 1.23 s on igea (134k); the block CG to a relative residual of 1e-12 0.066 / 0.27 /
#: 0.37 s.
DIRECT_MAX_VERTICES = 80_000
#: CG's relative residual; the solution then agrees with the direct one to ~1e-12 of its size
CG_RTOL = 1e-12
CG_MAX_ITERATIONS = 3000


#: The CG's rows are cut into this many fixed blocks: every dot product is summed within a block in
#: row order and then over the blocks in block order, so the result does not depend on how many
#: threads share the blocks.
CG_BLOCKS = 64


@njit(cache=True)
def _block_of(b, nb, n):
    return (b * n) // nb, ((b + 1) * n) // nb


@njit(cache=True)
def _row_product(indptr, indices, data, X, i, out):
    """``out[i] = (A X)[i]``: row i of the product, the three columns at once."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for k in range(indptr[i], indptr[i + 1]):
        j = indices[k]
        a = data[k]
        s0 += a * X[j, 0]
        s1 += a * X[j, 1]
        s2 += a * X[j, 2]
    out[i, 0] = s0
    out[i, 1] = s1
    out[i, 2] = s2


@njit(cache=True, parallel=True)
def _cg_start(indptr, indices, data, B, X, R, Z, P, Q, inv_d, part):
    """R = B − AX, Z = D⁻¹R, P = Z; per block the partial sums of |b|², r·z and |r|²."""
    n = B.shape[0]
    nb = part.shape[0]
    for b in prange(nb):
        lo, hi = _block_of(b, nb, n)
        for q in range(9):
            part[b, q] = 0.0
        for i in range(lo, hi):
            _row_product(indptr, indices, data, X, i, Q)
            d = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                if indices[k] == i:
                    d = data[k]
            inv_d[i] = 1.0 / d
            for c in range(3):
                r = B[i, c] - Q[i, c]
                z = inv_d[i] * r
                R[i, c] = r
                Z[i, c] = z
                P[i, c] = z
                part[b, c] += B[i, c] * B[i, c]
                part[b, 3 + c] += r * z
                part[b, 6 + c] += r * r


@njit(cache=True, parallel=True)
def _cg_apply(indptr, indices, data, P, Q, part):
    """Q = AP and per block the partial sums of p·q."""
    n = P.shape[0]
    nb = part.shape[0]
    for b in prange(nb):
        lo, hi = _block_of(b, nb, n)
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        for i in range(lo, hi):
            _row_product(indptr, indices, data, P, i, Q)
            t0 += P[i, 0] * Q[i, 0]
            t1 += P[i, 1] * Q[i, 1]
            t2 += P[i, 2] * Q[i, 2]
        part[b, 0] = t0
        part[b, 1] = t1
        part[b, 2] = t2


@njit(cache=True, parallel=True)
def _cg_step(X, R, Z, P, Q, inv_d, alpha, active, part):
    """X += αP, R −= αQ, Z = D⁻¹R for the active columns; per block the partial sums of r·z and
    |r|²."""
    n = X.shape[0]
    nb = part.shape[0]
    for b in prange(nb):
        lo, hi = _block_of(b, nb, n)
        for q in range(6):
            part[b, q] = 0.0
        for i in range(lo, hi):
            for c in range(3):
                if active[c]:
                    X[i, c] += alpha[c] * P[i, c]
                    r = R[i, c] - alpha[c] * Q[i, c]
                    z = inv_d[i] * r
                    R[i, c] = r
                    Z[i, c] = z
                    part[b, c] += r * z
                    part[b, 3 + c] += r * r


@njit(cache=True, parallel=True)
def _cg_direction(Z, P, beta, active, nb):
    """P = Z + βP for the active columns."""
    n = Z.shape[0]
    for b in prange(nb):
        lo, hi = _block_of(b, nb, n)
        for i in range(lo, hi):
            for c in range(3):
                if active[c]:
                    P[i, c] = Z[i, c] + beta[c] * P[i, c]


@njit(cache=True)
def _block_cg(indptr, indices, data, B, X0, rtol, maxiter):
    """``A⁻¹ B`` for the three columns of B at once by Jacobi-preconditioned conjugate gradients
    (A symmetric positive definite, full CSR), from X0: one pass over the matrix per iteration for
    all three, each column with its own step lengths and stopping when its residual is below
    ``rtol·|b|`` (scipy's rule), after which it is left alone. Every pass runs over
    :data:`CG_BLOCKS` fixed blocks of rows in parallel; each dot product is summed per block and
    then over the blocks in order, so the result does not depend on the thread count. Returns
    ``(X, converged)``."""
    n = B.shape[0]
    nb = max(1, min(CG_BLOCKS, n))
    X = X0.copy()
    R = np.empty((n, 3))
    Z = np.empty((n, 3))
    P = np.empty((n, 3))
    Q = np.empty((n, 3))
    inv_d = np.empty(n)
    part = np.empty((nb, 9))
    _cg_start(indptr, indices, data, B, X, R, Z, P, Q, inv_d, part)
    bnorm = np.zeros(3)
    rz = np.zeros(3)
    rnorm = np.zeros(3)
    for b in range(nb):
        for c in range(3):
            bnorm[c] += part[b, c]
            rz[c] += part[b, 3 + c]
            rnorm[c] += part[b, 6 + c]
    active = np.empty(3, dtype=np.bool_)
    for c in range(3):
        active[c] = np.sqrt(rnorm[c]) > rtol * np.sqrt(bnorm[c])
    alpha = np.zeros(3)
    beta = np.zeros(3)
    for _ in range(maxiter):
        if not (active[0] or active[1] or active[2]):
            return X, True
        _cg_apply(indptr, indices, data, P, Q, part)
        for c in range(3):
            pq = 0.0
            for b in range(nb):
                pq += part[b, c]
            alpha[c] = rz[c] / pq if active[c] else 0.0
        _cg_step(X, R, Z, P, Q, inv_d, alpha, active, part)
        for c in range(3):
            if not active[c]:
                continue
            rz_new = 0.0
            rn = 0.0
            for b in range(nb):
                rz_new += part[b, c]
                rn += part[b, 3 + c]
            if np.sqrt(rn) <= rtol * np.sqrt(bnorm[c]):
                active[c] = False
                continue
            beta[c] = rz_new / rz[c]
            rz[c] = rz_new
        _cg_direction(Z, P, beta, active, nb)
    return X, not (active[0] or active[1] or active[2])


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
    if smoother is None or not smoother.serves(F, V.shape[0], smoothing):
        smoother = Smoother(F, V.shape[0], smoothing)  # not built for these faces
    return smoother(V)
