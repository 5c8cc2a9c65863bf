"""Discrete Laplace-Beltrami operator and its smallest eigenpairs (paper eq. 1-3).

Sign convention
---------------
Eq. 3 of the paper defines the *stiffness* matrix with non-negative off-diagonal entries
``Q_ij = (cot beta_ij + cot beta'_ij) / 2`` and ``Q_ii = -sum_j Q_ij``; ``Q`` is therefore symmetric,
has zero row sums and is **negative** semi-definite.  Eq. 1, ``-Q h = lambda D h``, then has
eigenvalues ``0 = lambda_1 <= lambda_2 <= ...``, one zero per connected component.  ``D`` is the
lumped (barycentric) mass matrix of eq. 2, ``D_ii = (1/3) sum_{t ni i} |t|``.  On an open mesh the
boundary edges have a single opposite angle, which is exactly the natural (Neumann) boundary condition
of the finite element discretisation.

Solver (chosen by measurement, see ``benchmarks/bench_saliency.py``)
--------------------------------------------------------------------
ARPACK (``scipy.sparse.linalg.eigsh``) in shift-invert mode around a small negative shift
``sigma = -0.05 / area`` (so ``-Q - sigma D`` is positive definite even with several zero
eigenvalues), with the inverse applied by a CHOLMOD supernodal Cholesky factor from ``cholespy``.
Measured on this 2-core machine, same run: icosphere 10242 v, k=100: 1.40 s with cholespy vs 3.55 s
with SuperLU(MMD_AT_PLUS_A); icosphere 40962 v, k=50: 3.1 s vs 38.5 s (the lead measured the same
ordering at 200k vertices: 0.54 s CHOLMOD factor vs 1.9-4.9 s SuperLU).  CHOLMOD is the fastest
option installed.  ``tol=1e-6`` saved only ~15 % (bunny, k=50: 0.37 vs 0.46 s), so the default stays
at machine precision.  Large meshes are handled by a simplified proxy in
:func:`meshmark.saliency.salient_points`, not here.  SuperLU with ``MMD_AT_PLUS_A`` ordering is kept as
a fallback (``solver="superlu"``).  BLAS/OpenMP threads are limited to one inside the solve
(threadpoolctl): with a loaded 2-core machine a multi-threaded BLAS made the same solve ~8x slower.

Determinism: the ARPACK start vector is a fixed pseudo-random vector (seeded generator), eigenpairs
are sorted ascending, re-normalised to ``h^T D h = 1`` and each eigenvector's sign is fixed so that
its entry of largest magnitude (first such index) is positive.  Same input, same output.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

if TYPE_CHECKING:
    from scipy.sparse.linalg import LinearOperator

from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays
from meshmark.surface import vertex_areas_normals

# Near-degenerate triangles: the sine of an angle is floored at this fraction of the product of the
# two edge lengths (bounds |cot| by ~1e8 instead of inf/NaN); faces whose doubled area is below
# DEGENERATE_REL times the mean doubled area carry no stiffness at all (a zero-area sliver has no
# well-defined gradient, and dropping it is the limit of its FEM contribution weighted by area).
SIN_FLOOR = 1e-8
DEGENERATE_REL = 1e-12

_check_mesh = check_arrays  # the name meshmark.saliency imports


def _face_geometry(V, F):
    """Per-face doubled areas (m,) and corner cotangents (m, 3) (corner c opposite edge c+1, c+2)."""
    P = V[F]  # (m, 3, 3)
    # e[:, c] = edge vector leaving corner c towards c+1; corner c's angle is between
    # (P[c+1]-P[c]) and (P[c+2]-P[c]).
    a = np.roll(P, -1, axis=1) - P
    b = np.roll(P, -2, axis=1) - P
    dot = np.einsum("mcj,mcj->mc", a, b)
    cross = np.linalg.norm(np.cross(a, b), axis=2)  # (m, 3); equal for the three corners
    dbl_area = cross[:, 0]
    lens = np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2)
    cot = dot / np.maximum(cross, SIN_FLOOR * lens + np.finfo(float).tiny)
    mean_area = dbl_area.mean() if dbl_area.size else 0.0
    cot[dbl_area <= DEGENERATE_REL * mean_area] = 0.0
    return dbl_area, cot


def cotan_stiffness(V, F) -> sp.csr_matrix:
    """Cotangent stiffness matrix ``Q`` of eq. 3.

    ``Q_ij = (cot beta_ij + cot beta'_ij) / 2`` for each mesh edge ``(i, j)`` (a boundary edge has
    only one opposite angle) and ``Q_ii = -sum_{j != i} Q_ij``.  ``Q`` is symmetric with zero row sums
    and negative semi-definite (see the module docstring for the sign convention).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    scipy.sparse.csr_matrix, (n, n)
    """
    V, F = check_arrays(V, F)
    n = V.shape[0]
    _, cot = _face_geometry(V, F)
    # corner c is opposite the edge (F[:, c+1], F[:, c+2])
    i = np.roll(F, -1, axis=1).ravel()
    j = np.roll(F, -2, axis=1).ravel()
    w = 0.5 * cot.ravel()
    rows = np.concatenate([i, j])
    cols = np.concatenate([j, i])
    vals = np.concatenate([w, w])
    off = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    off.sum_duplicates()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    Q = (off + sp.diags(diag)).tocsr()
    Q.sort_indices()
    return Q


def lumped_mass(V, F) -> sp.dia_matrix:
    """Lumped (barycentric) mass matrix ``D`` of eq. 2: ``D_ii = (1/3) sum_{t ni i} |t|``.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    scipy.sparse.dia_matrix, (n, n) diagonal.  Vertices used by no face get mass 0.
    """
    V, F = check_arrays(V, F)
    # one numba pass over the faces (meshmark.surface), the corners' thirds added in np.bincount's
    # order over F.ravel(): the same bits as that array formula (a test compares them); the
    # embedder weighs the global carrier by them at every joint step (igea: 32 → 4 ms)
    return sp.diags(vertex_areas_normals(V, F)[0], format="dia")


def _cholespy_opinv(A: sp.csc_matrix) -> LinearOperator:
    from cholespy import CholeskySolverD, MatrixType
    from scipy.sparse.linalg import LinearOperator

    A = A.tocsc()
    A.sort_indices()
    n = A.shape[0]
    solver = CholeskySolverD(
        n,
        A.indptr.astype(np.int32),
        A.indices.astype(np.int32),
        A.data.astype(np.float64),
        MatrixType.CSC,
    )

    def matvec(b):
        b = np.ascontiguousarray(np.asarray(b, dtype=np.float64).reshape(n))
        x = np.empty_like(b)
        solver.solve(b, x)
        return x

    return LinearOperator((n, n), matvec=matvec, dtype=np.float64)


def _superlu_opinv(A: sp.csc_matrix) -> LinearOperator:
    from scipy.sparse.linalg import LinearOperator, splu

    lu = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
    n = A.shape[0]
    return LinearOperator((n, n), matvec=lambda b: lu.solve(np.asarray(b).reshape(n)),
                          dtype=np.float64)


def eigenpairs(V, F, k: int, *, solver: str = "cholespy", threads: int | None = 1,
               tol: float = 0.0, seed: int = 0,
               dirichlet=None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` smallest generalised eigenpairs of ``-Q h = lambda D h`` (eq. 1).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    k : int
        Number of eigenpairs, ``1 <= k < number of referenced vertices``.
    solver : {"cholespy", "superlu"}
        Factorisation used for the shift-invert operator (default CHOLMOD via cholespy, the fastest
        measured; SuperLU with MMD ordering as a fallback).
    threads : int or None
        BLAS/OpenMP thread limit during the solve (default 1, see module docstring); None = no limit.
    tol : float
        ARPACK relative tolerance (0 = machine precision, the default, for bit-stable output).
    seed : int
        Seed of the fixed ARPACK start vector.
    dirichlet : array of vertex indices or (n,) bool mask, optional
        Vertices held at ``h = 0`` (Dirichlet condition; e.g. the boundary of an open mesh).  The
        problem is solved on the remaining vertices (rows/columns of the fixed ones removed from
        ``-Q`` and ``D``); the fixed vertices get eigenvector entries 0.  Default: none (the natural
        Neumann condition everywhere).

    Returns
    -------
    eigenvalues : (k,) float64, ascending, >= 0 (one ~0 per connected component)
    eigenvectors : (n, k) float64, D-orthonormal (``H^T D H = I``); rows of vertices used by no face
        are zero.  Each column's entry of largest magnitude is positive.
    """
    V, F = check_arrays(V, F)
    n = V.shape[0]
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    if used.all():
        idx = None
        Vs, Fs = V, F
    else:  # drop unreferenced vertices (they would each add a spurious zero eigenvalue)
        idx = np.flatnonzero(used)
        remap = np.full(n, -1, dtype=np.int64)
        remap[idx] = np.arange(idx.size)
        Vs, Fs = V[idx], remap[F]
    free = None
    if dirichlet is not None:
        fixed = np.zeros(n, dtype=bool)
        fixed[np.asarray(dirichlet)] = True  # bool mask or index array
        fixed = fixed if idx is None else fixed[idx]
        if fixed.any():
            free = np.flatnonzero(~fixed)
    ns_all = Vs.shape[0]
    ns = ns_all if free is None else free.size
    k = int(k)
    if k < 1 or k >= ns:
        raise MeshmarkError(f"number of eigenpairs k={k} must be in [1, {ns - 1}] for this mesh")
    Q = cotan_stiffness(Vs, Fs)
    d = lumped_mass(Vs, Fs).diagonal()
    area = float(d.sum())
    if not area > 0.0:
        raise MeshmarkError("mesh has zero surface area")
    # vertices touching only zero-area faces would make D singular: floor their mass
    d = np.maximum(d, 1e-12 * area / ns_all)
    L = (-Q).tocsc()
    if free is not None:
        L = L[free][:, free].tocsc()
        d = d[free]
    D = sp.diags(d, format="csc")
    sigma = -0.05 / area
    A = (L - sigma * D).tocsc()
    from scipy.sparse.linalg import eigsh  # imported here: not every command solves eigenpairs

    rng = np.random.default_rng(seed)
    v0 = rng.random(ns) + 0.5
    with threadpool_limits(limits=threads):
        if solver == "cholespy":
            opinv = _cholespy_opinv(A)
        elif solver == "superlu":
            opinv = _superlu_opinv(A)
        else:
            raise MeshmarkError(f"unknown eigen solver {solver!r} (use 'cholespy' or 'superlu')")
        try:
            vals, vecs = eigsh(L, k=k, M=D, sigma=sigma, which="LM", OPinv=opinv, v0=v0,
                               tol=tol, ncv=min(ns, max(2 * k + 1, 20)))
        except Exception as exc:  # ARPACK non-convergence etc.
            raise MeshmarkError(f"eigen-solver failed: {exc}") from exc
    order = np.argsort(vals, kind="stable")
    vals = np.maximum(vals[order], 0.0)
    vecs = vecs[:, order]
    norms = np.sqrt(np.einsum("ik,i,ik->k", vecs, d, vecs))
    vecs = vecs / norms
    piv = np.argmax(np.abs(vecs), axis=0)
    signs = np.sign(vecs[piv, np.arange(k)])
    signs[signs == 0] = 1.0
    vecs = vecs * signs
    if not (np.all(np.isfinite(vals)) and np.all(np.isfinite(vecs))):
        raise MeshmarkError("eigen-solver produced non-finite values (degenerate mesh?)")
    if free is not None:
        full = np.zeros((ns_all, k))
        full[free] = vecs
        vecs = full
    if idx is not None:
        full = np.zeros((n, k))
        full[idx] = vecs
        vecs = full
    return vals, vecs
