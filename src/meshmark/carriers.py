"""Carriers: which parts of the surface carry the payload, and the norm origin and range of each.

A carrier is a set of vertices with weights, a norm origin ``o`` and a range ``[ρ_lo, ρ_hi]``: the
histogram of the vertex norms ``ρ = |v − o|`` over that range holds one payload bit per bin (Cho et al.
2007, the paper's eq. 7–13, see :mod:`meshmark.histogram`). The extractor must find the same vertices,
origin and range on a suspect mesh, blind, to a small fraction of a bin width. Two kinds:

``global`` (Cho et al. 2007)
    The whole mesh, origin at the area-weighted centroid, range from tail means of the norms.
    Robust to everything that keeps the whole shape (noise, smoothing, re-meshing) — and lost to any
    crop, which moves the centroid.

``local`` (this module's answer to cropping)
    The surface inside a Euclidean ball ``B(c, R)``, vertex weight = area × a taper that falls
    linearly to 0 over the ball's outer ``1 − taper_start`` of its radius. Everything about it is a
    function of the surface inside that ball and of one other small ball, nothing global — so a crop
    that leaves both balls whole leaves the carrier *exactly* as it was:

    * **centre** ``c`` — a fixed point of the area-weighted mean shift ``c ← Σ w(v) v / Σ w(v)`` in
      ``B(c, R)``. Measured (../shared/notes/crop-carriers.md): started from a salient point that a
      crop moved by 2 % of the diagonal, the shift returns to the uncut centre within 2e-6 of it.
    * **radius** ``R = γ·|c − c'|``, with ``c'`` the mean-shift fixed point of a *partner* ball
      ``B(c', β·R)``, both solved together (:func:`pair_fixed_point`). A length that survives scaling
      and cropping must come from the surface, and in a plane there is none: a local rule alone
      (areas, curvature) has no scale on flat parts. The distance between two fixed points does,
      and is exact whenever both balls are whole. :func:`find_pairs` enumerates every such pair on a
      mesh, blind; every reading it yields must be counted in the false-positive correction.
      Measured (``python benchmarks/bench_carriers.py``): with β = 1 (partner ball as large as the
      carrier) far more pairs are stable than with β = ½, and after random plane cuts the blind
      search re-finds, exactly, most carriers that the cut left whole.
    * **norm origin** ``o = c − h·R·n̂``, with ``n̂`` the weighted mean vertex normal of the ball: a
      point behind the surface. Norms from ``c`` itself would run *along* a near-flat patch, so a
      bin could only be moved by sliding vertices tangentially — invisible to an area-weighted
      statistic, and wiped out by any re-meshing. From ``o`` the norms grow across the patch and a
      displacement along the surface normal changes them at a rate ``u·n ≥ cos 45°`` (h = 1).
    * **range**: weighted tail means of the norms (continuous in the weights, unlike min/max).

Weights are lumped vertex areas (eq. 2), so that a bin statistic describes the surface rather than
its sampling (what survives simplification). An embedding that writes the payload into these
carriers must hold every centre, partner, axis and range where the extractor will find them; that
embedding is not part of the package yet (see the README's limits).

Per-mesh data (areas, normals, diagonal, a spatial grid) are computed once in :class:`Geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit, prange

from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays

# --- per-mesh geometry, computed once ------------------------------------------------------------


@dataclass(frozen=True)
class Geometry:
    """What every stage needs of one mesh: positions, faces, vertex areas and normals, a grid.

    Attributes
    ----------
    V : (n, 3) float64, F : (m, 3) int64
    area : (n,) lumped vertex area (eq. 2; 0 for unreferenced vertices)
    normal : (n, 3) unit area-weighted vertex normals (0 where undefined)
    diagonal : bounding-box diagonal of the referenced vertices
    grid : spatial hash of the vertices (see :func:`_build_grid`)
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
    n = V.shape[0]
    fn, fa = face_normals_areas(V, F)
    area = np.bincount(F.ravel(), weights=np.repeat(fa / 3.0, 3), minlength=n)
    vec = np.repeat(fn * fa[:, None], 3, axis=0)  # each face's vector area, once per corner
    corners = F.ravel()
    acc = np.column_stack([np.bincount(corners, weights=vec[:, k], minlength=n) for k in range(3)])
    length = np.linalg.norm(acc, axis=1)
    normal = np.where(length[:, None] > 0, acc / np.where(length > 0, length, 1.0)[:, None], 0.0)
    return (area, normal, acc / 3.0) if vector else (area, normal)


def geometry(V, F, *, cell: float | None = None) -> Geometry:
    """Compute the per-mesh data once (see :class:`Geometry`).

    ``cell`` is the spatial-hash cell size (default 4 % of the diagonal).
    """
    V, F = check_arrays(V, F)
    area, normal, vector_area = vertex_areas_normals(V, F, vector=True)
    used = area > 0
    if not used.any():
        raise MeshmarkError("mesh has zero surface area")
    P = V[used]
    diag = float(np.linalg.norm(P.max(0) - P.min(0)))
    cell = 0.04 * diag if cell is None else float(cell)
    return Geometry(V=V, F=F, area=area, normal=normal, diagonal=diag,
                    grid=_build_grid(V, area, cell), vector_area=vector_area)


def analysis_surface(V, F, smoothing: float = 1.0) -> np.ndarray:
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

    Solved by a sparse Cholesky factor (CHOLMOD via cholespy; ``I − λQ`` is symmetric positive
    definite, Q being negative semi-definite). Measured in one run on this machine, loaded:
    bunny_12942v 0.14 s (SuperLU 0.09 s), dragon 0.51 s (0.49 s), igea 2.4 s (4.2 s). Conjugate
    gradients were 5× slower on the bunny, whose slivers make the matrix ill-conditioned, and
    preconditioned by the factor of the unmarked mesh still took ~24 iterations per coordinate
    after an embedding step (the steps change sliver cotangents a lot): refactoring is cheaper.
    """
    V = np.asarray(V, dtype=np.float64)
    if smoothing <= 0:
        return V
    import scipy.sparse as sp

    from meshmark.spectral import cotan_stiffness

    A = (sp.identity(V.shape[0], format="csc") - smoothing * cotan_stiffness(V, F)).tocsc()
    A.sort_indices()
    try:
        from cholespy import CholeskySolverD, MatrixType
    except ImportError:  # pragma: no cover - cholespy is a dependency; SuperLU if it is broken
        from scipy.sparse.linalg import splu

        lu = splu(A)
        return np.column_stack([lu.solve(np.ascontiguousarray(V[:, k])) for k in range(3)])
    factor = CholeskySolverD(A.shape[0], A.indptr.astype(np.int32), A.indices.astype(np.int32),
                             A.data.astype(np.float64), MatrixType.CSC)
    out = np.zeros_like(V)
    factor.solve(np.ascontiguousarray(V), out)
    return out


# --- spatial hash and ball sums (numba) ----------------------------------------------------------


def _build_grid(V, area, cell):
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


@njit(cache=True, inline="always")
def _taper(s, inner):
    if s <= inner:
        return 1.0
    if s >= 1.0:
        return 0.0
    return (1.0 - s) / (1.0 - inner)


@njit(cache=True, inline="always")
def _cell_range(lo, cell, dims, c, R):
    """Index ranges (inclusive) of the grid cells that the cube around B(c, R) touches."""
    i0 = max(int(np.floor((c[0] - R - lo[0]) / cell)), 0)
    i1 = min(int(np.floor((c[0] + R - lo[0]) / cell)), dims[0] - 1)
    j0 = max(int(np.floor((c[1] - R - lo[1]) / cell)), 0)
    j1 = min(int(np.floor((c[1] + R - lo[1]) / cell)), dims[1] - 1)
    k0 = max(int(np.floor((c[2] - R - lo[2]) / cell)), 0)
    k1 = min(int(np.floor((c[2] + R - lo[2]) / cell)), dims[2] - 1)
    return i0, i1, j0, j1, k0, k1


@njit(cache=True)
def _ball_moments(V, area, lo, cell, dims, start, order, c, R, inner):
    """Σw, Σw·v of the tapered ball B(c, R) (w = area × taper(|v − c| / R))."""
    sw = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    i0, i1, j0, j1, k0, k1 = _cell_range(lo, cell, dims, c, R)
    R2 = R * R
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            base = (i * dims[1] + j) * dims[2]
            for q in range(base + k0, base + k1 + 1):
                for t in range(start[q], start[q + 1]):
                    v = order[t]
                    dx = V[v, 0] - c[0]
                    dy = V[v, 1] - c[1]
                    dz = V[v, 2] - c[2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= R2:
                        continue
                    w = area[v] * _taper(np.sqrt(d2) / R, inner)
                    sw += w
                    sx += w * V[v, 0]
                    sy += w * V[v, 1]
                    sz += w * V[v, 2]
    return sw, sx, sy, sz


@njit(cache=True)
def _shift(V, area, lo, cell, dims, start, order, c, R, inner, out):
    sw, sx, sy, sz = _ball_moments(V, area, lo, cell, dims, start, order, c, R, inner)
    if sw <= 0.0:
        return False
    out[0] = sx / sw
    out[1] = sy / sw
    out[2] = sz / sw
    return True


@njit(cache=True, parallel=True)
def _mean_shift_many(V, area, lo, cell, dims, start, order, starts, R, inner, iters, tol):
    """Mean-shift fixed points from many starts at one radius; NaN rows where a ball emptied."""
    m = starts.shape[0]
    out = np.empty((m, 3))
    for s in prange(m):
        nxt = np.empty(3)
        c = starts[s].copy()
        ok = True
        for _ in range(iters):
            if not _shift(V, area, lo, cell, dims, start, order, c, R, inner, nxt):
                ok = False
                break
            step = np.sqrt(((nxt - c) ** 2).sum())
            c[:] = nxt
            if step <= tol * R:
                break
        if ok:
            out[s] = c
        else:
            out[s, :] = np.nan
    return out


@njit(cache=True)
def _ball_jacobian(V, area, lo, cell, dims, start, order, c, R, inner, out_m, Jc, JR):
    """Mean ``m`` of the tapered ball B(c, R) and its derivatives ∂m/∂c (3×3) and ∂m/∂R (3,).

    Only the taper band depends on c and R: w = a·τ(s), s = |v − c|/R, τ' = −1/(1 − inner) there.
    Returns False when the ball is empty."""
    sw, sx, sy, sz = _ball_moments(V, area, lo, cell, dims, start, order, c, R, inner)
    if sw <= 0.0:
        return False
    out_m[0] = sx / sw
    out_m[1] = sy / sw
    out_m[2] = sz / sw
    Jc[:, :] = 0.0
    JR[:] = 0.0
    i0, i1, j0, j1, k0, k1 = _cell_range(lo, cell, dims, c, R)
    slope = -1.0 / (1.0 - inner)
    R2 = R * R
    inner2 = (inner * R) ** 2
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            base = (i * dims[1] + j) * dims[2]
            for q in range(base + k0, base + k1 + 1):
                for t in range(start[q], start[q + 1]):
                    v = order[t]
                    dx = V[v, 0] - c[0]
                    dy = V[v, 1] - c[1]
                    dz = V[v, 2] - c[2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= R2 or d2 <= inner2:
                        continue
                    d = np.sqrt(d2)
                    s = d / R
                    # dw/dc = a τ' (−(v − c)/(d R)); dw/dR = a τ' (−s/R)
                    g = area[v] * slope / sw
                    gc0 = -g * dx / (d * R)
                    gc1 = -g * dy / (d * R)
                    gc2 = -g * dz / (d * R)
                    gR = -g * s / R
                    e0 = V[v, 0] - out_m[0]
                    e1 = V[v, 1] - out_m[1]
                    e2 = V[v, 2] - out_m[2]
                    Jc[0, 0] += e0 * gc0
                    Jc[0, 1] += e0 * gc1
                    Jc[0, 2] += e0 * gc2
                    Jc[1, 0] += e1 * gc0
                    Jc[1, 1] += e1 * gc1
                    Jc[1, 2] += e1 * gc2
                    Jc[2, 0] += e2 * gc0
                    Jc[2, 1] += e2 * gc1
                    Jc[2, 2] += e2 * gc2
                    JR[0] += e0 * gR
                    JR[1] += e1 * gR
                    JR[2] += e2 * gR
    return True


@njit(cache=True)
def _pair_newton(V, area, lo, cell, dims, start, order, c0, p0, gamma, beta, inner, iters, tol,
                 plain):
    """One joint fixed point (c, c', R): a few plain shifts, then damped Newton steps."""
    c = c0.copy()
    p = p0.copy()
    mc = np.empty(3)
    mp = np.empty(3)
    Jc = np.empty((3, 3))
    JR = np.empty(3)
    Kc = np.empty((3, 3))
    KR = np.empty(3)
    A = np.zeros((6, 6))
    G = np.empty(6)
    for it in range(iters):
        diff = c - p
        dist = np.sqrt((diff ** 2).sum())
        if dist <= 0.0:
            return c, p, 0.0, False
        R = gamma * dist
        if it < plain:
            # plain shifts first: the shift converges to attracting fixed points only, whose basins
            # are wide; Newton would also find repelling ones, which any perturbation leaves.
            if not _shift(V, area, lo, cell, dims, start, order, c, R, inner, mc):
                return c, p, R, False
            if not _shift(V, area, lo, cell, dims, start, order, p, beta * R, inner, mp):
                return c, p, R, False
            step = max(np.sqrt(((mc - c) ** 2).sum()), np.sqrt(((mp - p) ** 2).sum()))
            c[:] = mc
            p[:] = mp
            if step <= tol * R:
                return c, p, gamma * np.sqrt(((c - p) ** 2).sum()), True
            continue
        if not _ball_jacobian(V, area, lo, cell, dims, start, order, c, R, inner, mc, Jc, JR):
            return c, p, R, False
        if not _ball_jacobian(V, area, lo, cell, dims, start, order, p, beta * R, inner, mp, Kc, KR):
            return c, p, R, False
        G[:3] = c - mc
        G[3:] = p - mp
        res = np.sqrt((G ** 2).sum())
        if res <= tol * R:
            return c, p, R, True
        u = diff / dist
        for a in range(3):
            for b in range(3):
                eye = 1.0 if a == b else 0.0
                A[a, b] = eye - Jc[a, b] - JR[a] * gamma * u[b]
                A[a, 3 + b] = JR[a] * gamma * u[b]
                A[3 + a, b] = -beta * KR[a] * gamma * u[b]
                A[3 + a, 3 + b] = eye - Kc[a, b] + beta * KR[a] * gamma * u[b]
        step = np.linalg.solve(A, -G)
        # damp: never move farther than the plain shift would, by more than a quarter radius
        ns = np.sqrt((step ** 2).sum())
        if not np.isfinite(ns) or ns > 0.25 * R:
            c[:] = mc
            p[:] = mp
            continue
        c += step[:3]
        p += step[3:]
    diff = c - p
    return c, p, gamma * np.sqrt((diff ** 2).sum()), False


@njit(cache=True, parallel=True)
def _pair_many(V, area, lo, cell, dims, start, order, ci, cj, gamma, beta, inner, iters, tol, plain):
    """:func:`_pair_newton` from many starting pairs."""
    m = ci.shape[0]
    C = np.empty((m, 3))
    P = np.empty((m, 3))
    Rs = np.empty(m)
    conv = np.zeros(m, dtype=np.bool_)
    for s in prange(m):
        c, p, R, ok = _pair_newton(V, area, lo, cell, dims, start, order, ci[s], cj[s], gamma, beta,
                                   inner, iters, tol, plain)
        C[s] = c
        P[s] = p
        Rs[s] = R
        conv[s] = ok
    return C, P, Rs, conv


def mean_shift(geom: Geometry, starts, radius: float, *, taper_start: float = 0.7,
               iters: int = 200, tol: float = 1e-9) -> np.ndarray:
    """Fixed points of the area-weighted mean shift in tapered balls of ``radius`` (NaN if lost)."""
    lo, cell, dims, start, order = geom.grid
    S = np.ascontiguousarray(np.atleast_2d(starts), dtype=np.float64)
    return _mean_shift_many(geom.V, geom.area, lo, cell, dims, start, order, S, float(radius),
                            float(taper_start), int(iters), float(tol))


def pair_fixed_point(geom: Geometry, centres, partners, *, gamma: float, beta: float,
                     taper_start: float = 0.7, iters: int = 80, tol: float = 1e-11, plain: int = 20):
    """Solve ``c = shift(c; R)``, ``c' = shift(c'; β·R)``, ``R = γ·|c − c'|`` from starting pairs.

    Returns ``(c, c', R, converged)`` for every pair (arrays of m rows).
    """
    lo, cell, dims, start, order = geom.grid
    A = np.ascontiguousarray(np.atleast_2d(centres), dtype=np.float64)
    B = np.ascontiguousarray(np.atleast_2d(partners), dtype=np.float64)
    return _pair_many(geom.V, geom.area, lo, cell, dims, start, order, A, B, float(gamma),
                      float(beta), float(taper_start), int(iters), float(tol), int(plain))


def ball(geom: Geometry, c, R: float) -> np.ndarray:
    """Indices of the vertices of positive area strictly inside ``B(c, R)``, sorted."""
    lo, cell, dims, start, order = geom.grid
    i0 = np.maximum(np.floor((c - R - lo) / cell).astype(np.int64), 0)
    i1 = np.minimum(np.floor((c + R - lo) / cell).astype(np.int64), dims - 1)
    if np.any(i1 < i0):
        return np.empty(0, np.int64)
    ii, jj = np.meshgrid(np.arange(i0[0], i1[0] + 1), np.arange(i0[1], i1[1] + 1), indexing="ij")
    base = ((ii * dims[1] + jj) * dims[2]).ravel()
    q0, q1 = base + i0[2], base + i1[2] + 1
    parts = [order[start[a]:start[b]] for a, b in zip(q0, q1, strict=True)]
    cand = np.concatenate(parts) if parts else np.empty(0, np.int64)
    d2 = ((geom.V[cand] - c) ** 2).sum(1)
    return np.sort(cand[d2 < R * R])


# --- carriers --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Carrier:
    """One surface patch that carries the whole payload.

    Attributes
    ----------
    kind : "global" or "local"
    vertices : (r,) vertex indices; weights : (r,) their weights in the bin statistics
    movable : (r,) bool — vertices the embedding may move (not in a local carrier's taper band)
    origin : (3,) the norm origin o; rho_range : (lo, hi)
    centre : (3,) the mean-shift centre c (the centroid for the global carrier)
    radius : R (inf for the global carrier); partner : (3,) c' (NaN for the global carrier)
    axis : (3,) the mean normal n̂ (0 for the global carrier)
    taper : (r,) the rim taper in [0, 1] of each vertex (None: all 1, the global carrier)
    """

    kind: str
    vertices: np.ndarray
    weights: np.ndarray
    movable: np.ndarray
    origin: np.ndarray
    rho_range: tuple[float, float]
    centre: np.ndarray
    radius: float = float("inf")
    partner: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    taper: np.ndarray | None = None

    @property
    def capacity(self) -> float:
        """Effective number of vertices, Kish's (Σw)²/Σw²."""
        w = self.weights
        s2 = float((w * w).sum())
        return float(w.sum() ** 2 / s2) if s2 > 0 else 0.0

    def norms(self, V) -> np.ndarray:
        return np.linalg.norm(V[self.vertices] - self.origin, axis=1)


def tail_weights(x, w, q: float, upper: bool) -> np.ndarray:
    """Per element, the part of its weight that falls in the lowest (or highest) fraction ``q`` of the
    weight mass of ``x`` (the element crossing the fraction counts in part)."""
    order = np.argsort(-x if upper else x, kind="stable")
    ws = w[order]
    cum = np.cumsum(ws)
    take = np.minimum(ws, np.maximum(q * ws.sum() - (cum - ws), 0.0))
    out = np.zeros_like(w, dtype=np.float64)
    out[order] = take
    return out


def tail_mean(x, w, q: float, upper: bool) -> float:
    """Weighted mean of the lowest (or highest, ``upper``) fraction ``q`` of the weight mass of ``x``.

    Unlike a quantile, a small change of any weight moves it by a proportionally small amount even
    where x has gaps (rings of equal norm on regular meshes), and unlike the max it does not jump
    when a vertex at the extreme changes weight.
    """
    take = tail_weights(x, w, q, upper)
    return float((x * take).sum() / take.sum())


def global_carrier(geom: Geometry, range_quantiles=(0.02, 0.9)) -> Carrier:
    """Cho's whole-mesh carrier: area-weighted centroid, tail-mean norm range."""
    idx = np.flatnonzero(geom.area > 0)
    w = geom.area[idx] / geom.area[idx].mean()
    P = geom.V[idx]
    c = (w[:, None] * P).sum(0) / w.sum()
    rho = np.linalg.norm(P - c, axis=1)
    lo, hi = range_quantiles
    r = (tail_mean(rho, w, lo, False), tail_mean(rho, w, 1.0 - hi, True))
    return Carrier(kind="global", vertices=idx, weights=w, movable=np.ones(idx.size, bool),
                   origin=c, rho_range=r, centre=c)


def local_carrier(geom: Geometry, c, p, R: float, *, taper_start: float = 0.7, depth: float = 1.0,
                  range_quantiles=(0.02, 0.9)) -> Carrier:
    """The carrier of the ball ``B(c, R)`` (see the module docstring); ``p`` is its partner centre."""
    c = np.asarray(c, dtype=np.float64)
    idx = ball(geom, c, R)
    s = np.linalg.norm(geom.V[idx] - c, axis=1) / R
    tap = np.where(s <= taper_start, 1.0, np.clip((1.0 - s) / (1.0 - taper_start), 0.0, 1.0))
    keep = tap > 0
    idx, s, tap = idx[keep], s[keep], tap[keep]
    a = geom.area[idx]
    w = a * tap
    mean = w.mean() if w.size else 1.0
    # the taper-weighted sum of vector areas: over the untapered core it is a boundary integral
    # (½∮ x × dx), blind to the ripples an embedding adds inside; a sum of unit vertex normals
    # turned by up to 1e-2 rad under those ripples (measured on the bunny), moving o by R/100.
    n_sum = (tap[:, None] * geom.vector_area[idx]).sum(0)
    length = float(np.linalg.norm(n_sum))
    axis = n_sum / length if length > 0 else np.zeros(3)
    origin = c - depth * R * axis
    if idx.size == 0:
        rr = (0.0, 0.0)
    else:
        rho = np.linalg.norm(geom.V[idx] - origin, axis=1)
        lo, hi = range_quantiles
        rr = (tail_mean(rho, w, lo, False), tail_mean(rho, w, 1.0 - hi, True))
    return Carrier(kind="local", vertices=idx, weights=w / mean if w.size else w,
                   movable=tap >= 1.0, origin=origin, rho_range=rr, centre=c, radius=float(R),
                   partner=np.asarray(p, dtype=np.float64), axis=axis, taper=tap)


# --- finding local carriers blind ------------------------------------------------------------------


@dataclass(frozen=True)
class LocalSearch:
    """How the extractor (and the embedder, which marks what the extractor will find) looks for local
    carriers. Radii are relative to the bounding-box diagonal of the mesh searched; the pair rule
    ``R = gamma·|c − c'|`` makes the radius found independent of that diagonal."""

    gamma: float = 1.0
    beta: float = 1.0
    taper_start: float = 0.7
    radius_min: float = 0.07
    radius_max: float = 0.36
    radius_step: float = 1.25
    start_spacing: float = 0.5
    # mean-shift points (a, b) at |a − b| within this × r/γ start a pair: wide enough that two
    # adjacent radii of the grid overlap (1.33 / 0.75 > radius_step), so that a carrier is
    # reached whatever the grid's phase. At (0.85, 1.18), 5 of 9 carriers chosen on spot and
    # fandisk were found by 43–86 % of 7 shifted searches; at this width 9 of 10 by all of them.
    shell: tuple[float, float] = (0.75, 1.33)
    plain_iters: int = 20
    newton_iters: int = 15
    # the search runs on a proxy lumped at this × each grid radius (find_pairs); 0 = on the mesh
    proxy_cell: float = 0.25
    # plain shifts before Newton when a proxy pair is finished on the mesh
    polish_plain: int = 2
    # plain shifts on every start before the distinct tracks are iterated to convergence
    warm_iters: int = 12


def _voxel_starts(geom: Geometry, h: float) -> np.ndarray:
    """One vertex per occupied cube of side h (the first in file order) — the mean-shift starts."""
    idx = np.flatnonzero(geom.area > 0)
    P = geom.V[idx]
    key = np.floor((P - P.min(0)) / h).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return P[np.sort(first)]


def _dedupe_points(C: np.ndarray, tol: float) -> np.ndarray:
    if C.shape[0] == 0:
        return C
    key = np.round(C / tol).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return C[np.sort(first)]


START_DEDUPE = 0.2


def proxy_geometry(geom: Geometry, h: float) -> Geometry:
    """The surface lumped into cubes of side ``h``: one point per occupied cube at the area-weighted
    centroid of its vertices, carrying their summed area.

    Every quantity the search solves for is an area-weighted sum over a tapered ball; over the
    cubes wholly inside the ball's core the proxy's sums are exact (Σ a·v = A·centroid), so a ball
    of radius R ≫ h differs only by what its rim cuts through cubes. A proxy at ``h = R/4`` has
    ~50 points per ball whatever the mesh's resolution — the search's cost no longer grows with
    the vertex count. Faces are dropped (the search needs points and areas only).
    """
    idx = np.flatnonzero(geom.area > 0)
    P = geom.V[idx]
    a = geom.area[idx]
    key = np.floor((P - P.min(0)) / h).astype(np.int64)
    dims = key.max(0) + 1
    flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, inv = np.unique(flat, return_inverse=True)
    A = np.bincount(inv, weights=a)
    C = np.column_stack([np.bincount(inv, weights=a * P[:, k]) for k in range(3)]) / A[:, None]
    return Geometry(V=C, F=np.empty((0, 3), np.int64), area=A, normal=np.zeros_like(C),
                    diagonal=geom.diagonal, grid=_build_grid(C, A, 2.0 * h))


def find_pairs(geom: Geometry, search: LocalSearch = LocalSearch()):
    """Every local-carrier geometry the extractor can read on this mesh: converged joint fixed points
    ``(c, c', R)`` of :func:`pair_fixed_point`, distinct.

    Coarse to fine. For each radius ``r`` of a geometric grid: mean-shift fixed points from voxel
    starts, and every two of them at a distance ≈ r/γ start a pair iteration — all on a proxy of
    the surface lumped at ``proxy_cell``·r (:func:`proxy_geometry`). Every distinct converged proxy
    pair is then finished by Newton steps on the mesh itself, so what is returned is an exact fixed
    point of the mesh (what the embedder holds and the extractor reads), only its *starts* come from
    the proxy. Measured (``benchmarks/bench_scale.py``; docs/crop-carriers.md): on bunny_12942v
    and dragon the proxy search finds 11 of 12 and 6 of 6 of the stable pairs of the embedder's
    band that the search on the mesh finds, in a third and a seventh of the time, and its cost per
    level no longer grows with the vertex count. ``proxy_cell = 0`` searches on the mesh itself.
    Returns ``(c (m,3), c' (m,3), R (m,))``.
    """
    D = geom.diagonal
    s = search
    n_r = int(np.floor(np.log(s.radius_max / s.radius_min) / np.log(s.radius_step))) + 1
    kb = int(round(np.log(s.beta) / np.log(s.radius_step))) if s.beta != 1.0 else 0
    iters = dict(gamma=s.gamma, beta=s.beta, taper_start=s.taper_start)
    modes: dict[int, np.ndarray] = {}

    def surface(k):
        r = D * s.radius_min * s.radius_step ** k
        return proxy_geometry(geom, s.proxy_cell * r) if s.proxy_cell > 0 else geom

    def fixed(k, g):
        if k not in modes:
            r = D * s.radius_min * s.radius_step ** k
            C = mean_shift(g, _voxel_starts(g, s.start_spacing * r), r,
                           taper_start=s.taper_start, tol=1e-4, iters=100)
            modes[k] = _dedupe_points(C[np.all(np.isfinite(C), axis=1)], 0.01 * r)
        return modes[k]

    found_c, found_p, found_R = [], [], []
    for k in range(n_r):
        r = D * s.radius_min * s.radius_step ** k
        g = surface(k)
        A = fixed(k, g)
        B = A if kb == 0 else fixed(k + kb, surface(k + kb) if s.proxy_cell > 0 else g)
        if len(A) == 0 or len(B) == 0:
            continue
        d = np.linalg.norm(A[:, None] - B[None], axis=2)
        ii, jj = np.nonzero((d > s.shell[0] * r / s.gamma) & (d < s.shell[1] * r / s.gamma))
        if ii.size == 0:
            continue
        # one start per cell of START_DEDUPE·r in both points: a stable carrier's basin is wider
        # (pair_stability restarts it from 0.3 R away), so nearby starts only repeat its track
        key = np.round(np.column_stack([A[ii], B[jj]]) / (START_DEDUPE * r)).astype(np.int64)
        _, first = np.unique(key, axis=0, return_index=True)
        first = np.sort(first)
        c, p = A[ii][first], B[jj][first]
        if s.warm_iters:
            # a few plain shifts bring many starts onto common tracks; go on with the distinct ones
            c, p, _, _ = pair_fixed_point(g, c, p, plain=s.warm_iters, iters=s.warm_iters,
                                          tol=1e-12, **iters)
            alive = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(p), axis=1)
            key = np.round(np.column_stack([c, p])[alive] / (1e-3 * D)).astype(np.int64)
            _, first = np.unique(key, axis=0, return_index=True)
            c, p = c[alive][np.sort(first)], p[alive][np.sort(first)]
        c, p, R, ok = pair_fixed_point(g, c, p, plain=s.plain_iters,
                                       iters=s.plain_iters + s.newton_iters, **iters)
        found_c.append(c[ok])
        found_p.append(p[ok])
        found_R.append(R[ok])
    if not found_c or sum(len(x) for x in found_c) == 0:
        return np.empty((0, 3)), np.empty((0, 3)), np.empty(0)
    c, p, R = np.concatenate(found_c), np.concatenate(found_p), np.concatenate(found_R)
    if s.proxy_cell > 0:
        key = np.round(np.column_stack([c, p]) / (1e-3 * D)).astype(np.int64)
        _, first = np.unique(key, axis=0, return_index=True)
        c, p = c[np.sort(first)], p[np.sort(first)]
        # finish on the mesh: from a proxy fixed point, Newton converges in a few steps to the
        # mesh's own (plain shifts first would only crawl there)
        c, p, R, ok = pair_fixed_point(geom, c, p, plain=s.polish_plain,
                                       iters=s.polish_plain + s.newton_iters, **iters)
        c, p, R = c[ok], p[ok], R[ok]
    key = np.round(np.column_stack([c, p]) / (1e-7 * D)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return c[first], p[first], R[first]


def pair_stability(geom: Geometry, c, p, R, search: LocalSearch = LocalSearch(), *, trials: int = 8,
                   jitter: float = 0.3, seed: int = 0) -> np.ndarray:
    """Fraction of jittered restarts (both points moved by ``jitter``·R in random directions) that
    converge back to the same fixed point: a carrier the extractor will find from other starts."""
    rng = np.random.default_rng(seed)
    m = len(c)
    if m == 0:
        return np.zeros(0)
    # the same draws, in the same order, as one restart set per pair; then one batched solve
    draws = [(rng.normal(size=(trials, 3)), rng.normal(size=(trials, 3))) for _ in range(m)]
    u = np.stack([d[0] for d in draws])
    w = np.stack([d[1] for d in draws])
    u /= np.linalg.norm(u, axis=2)[..., None]
    w /= np.linalg.norm(w, axis=2)[..., None]
    Rm = np.asarray(R)[:, None, None]
    starts_c = (np.asarray(c)[:, None] + jitter * Rm * u).reshape(-1, 3)
    starts_p = (np.asarray(p)[:, None] + jitter * search.beta * Rm * w).reshape(-1, 3)
    c2, _, R2, ok = pair_fixed_point(geom, starts_c, starts_p, gamma=search.gamma, beta=search.beta,
                                     taper_start=search.taper_start, plain=search.plain_iters,
                                     iters=search.plain_iters + search.newton_iters)
    tol = 1e-6 * geom.diagonal
    back = ok & (np.linalg.norm(c2 - np.repeat(c, trials, axis=0), axis=1) < tol) \
        & (np.abs(R2 - np.repeat(R, trials)) < tol)
    return back.reshape(m, trials).mean(axis=1)


#: Grid phases of :func:`search_stability`: the search's radii scaled by these factors. Half a step
#: of its geometric grid (``radius_step`` 1.25) is the phase farthest from the search's own; one
#: search there costs as much as the search itself (three phases tripled the embedder's search
#: time and, with the wide shell, filtered out the same carriers on spot, fandisk and bunny).
SEARCH_PHASES = (1.12,)


def search_stability(geom: Geometry, c, R, search: LocalSearch = LocalSearch(), *,
                     phases=SEARCH_PHASES) -> np.ndarray:
    """Fraction of shifted searches that find each pair ``(c, R)`` again.

    The search's radius grid and its voxel starts are tied to the suspect's own diagonal, which a
    crop changes; so which fixed points it reaches from its starts depends on the crop even when a
    carrier is left whole. Measured on dragon: a 10 % plane cut (diagonal × 0.982) left both marked
    carriers whole, and the search found neither — the same search with its radii scaled by 1.06
    or 1.12 found both. A carrier that :func:`find_pairs` finds whatever the phase of its grid is
    one the extractor finds after a crop. Returns (m,) in [0, 1].
    """
    c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64).ravel()
    hits = np.zeros(len(R))
    if len(R) == 0:
        return hits
    tol = 1e-5 * geom.diagonal
    for f in phases:
        shifted = replace(search, radius_min=search.radius_min * f,
                          radius_max=search.radius_max * f)
        c2, _, R2 = find_pairs(geom, shifted)
        if len(R2) == 0:
            continue
        d = np.linalg.norm(c[:, None] - c2[None], axis=2) + np.abs(R[:, None] - R2[None])
        hits += d.min(axis=1) < tol
    return hits / len(phases)


def choose_carriers(geom: Geometry, c, p, R, search: LocalSearch = LocalSearch(), *,
                    radius_band: tuple[float, float] = (0.10, 0.22), min_stability: float = 0.875,
                    separation: float = 0.5, order: str = "largest", min_capacity: float = 0.0,
                    min_search_stability: float = 0.0):
    """The embedder's choice among the pairs :func:`find_pairs` returns: radius within
    ``radius_band`` × diagonal, effective vertex count at least ``min_capacity``, stable under
    restarts (:func:`pair_stability`) and, if asked, found again by searches on shifted grids
    (:func:`search_stability` ≥ ``min_search_stability``); of these, the most that keep their
    centres at least ``separation`` × the smaller radius apart, ``order`` ("largest" or
    "smallest" radius first) deciding among equally many. Returns indices into ``c``."""
    D = geom.diagonal
    ok = np.flatnonzero((R > radius_band[0] * D) & (R < radius_band[1] * D))
    if min_capacity > 0:
        ok = np.asarray([i for i in ok if local_carrier(
            geom, c[i], p[i], float(R[i]), taper_start=search.taper_start).capacity
            >= min_capacity], dtype=np.int64)
    if ok.size == 0:
        return ok
    st = pair_stability(geom, c[ok], p[ok], R[ok], search)
    ok = ok[st >= min_stability]
    if min_search_stability > 0 and ok.size:
        ok = ok[search_stability(geom, c[ok], R[ok], search) >= min_search_stability]
    key = -R[ok] if order == "largest" else R[ok]
    cand = ok[np.argsort(key, kind="stable")]
    dist = np.linalg.norm(c[cand][:, None] - c[cand][None], axis=2)
    conflict = dist <= separation * np.minimum(R[cand][:, None], R[cand][None])
    np.fill_diagonal(conflict, False)
    return cand[_most_separated(conflict)]


def _most_separated(conflict: np.ndarray, budget: int = 20000) -> np.ndarray:
    """The largest set of candidates no two of which conflict (a maximum independent set), the
    first in candidate order among equals; greedy in that order if the exact search would take
    more than ``budget`` branches. More carriers is what a crop needs most: one that leaves any
    of them whole is detected; greedy took 4–6 of the same 9 candidates on bimba depending on
    which came first."""
    n = conflict.shape[0]
    greedy: list[int] = []
    for i in range(n):
        if not any(conflict[i, j] for j in greedy):
            greedy.append(i)
    best = list(greedy)
    nodes = 0

    def grow(chosen: list[int], rest: list[int]) -> None:
        nonlocal best, nodes
        nodes += 1
        if nodes > budget or len(chosen) + len(rest) <= len(best):
            return
        if not rest:
            best = list(chosen)
            return
        i, tail = rest[0], rest[1:]
        grow(chosen + [i], [j for j in tail if not conflict[i, j]])  # with i first: order kept
        grow(chosen, tail)

    grow([], list(range(n)))
    return np.asarray(sorted(best), dtype=np.int64)
