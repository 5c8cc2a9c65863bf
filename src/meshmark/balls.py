"""Tapered balls on the surface: the area-weighted sums every local carrier is made of.

A local carrier (:mod:`meshmark.carriers`) is defined by fixed points of sums over Euclidean balls
``B(c, R)`` of the surface's vertices, each weighted by its lumped area × a taper that falls
linearly to 0 over the ball's outer ``1 − taper_start`` of its radius:

* :func:`mean_shift` — fixed points of ``c ← Σ w v / Σ w`` (plain shifts, many starts in parallel);
* :func:`mode_fixed_point` — the same fixed points by Newton steps on the ball mean's Jacobian;
* :func:`pair_fixed_point` — the joint fixed point of a carrier ball and its partner ball with
  ``R = γ·|c − c'|`` (the pair that gives a local carrier its blind, crop-proof radius);
* :func:`ball_capacities` — Kish's effective vertex count of many tapered balls in one pass;
* :func:`ball` — the vertex indices inside one ball.

The kernels are numba's and walk only the grid cells a ball reaches
(:attr:`meshmark.surface.Geometry.grid`, vertices packed in cell order), so their cost is the
vertices inside the ball, not the mesh. Every function is pure over the per-mesh
:class:`meshmark.surface.Geometry`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from meshmark.surface import Geometry

# --- ball sums (numba) ------------------------------------------------------------------------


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


@njit(cache=True, inline="always")
def _row_span(lo, cell, dims, start, c, R, i, j, k0, k1):
    """``[t0, t1)``: the stored vertices of grid row ``(i, j)``, cells ``k0 … k1`` (ordered by
    k, so one contiguous run) that B(c, R) can reach. On a grid fine for the ball (R over two
    cells: the mesh's grid, 0.04 × diagonal) the k-range is narrowed to the ball's chord above the
    row's nearest point, and a row whose column misses the ball is empty; on a coarse one (the
    search's proxies, R = 2 cells) that costs more than the distances it saves.

    Every ball kernel walks the grid this way: the cube of cells around a ball visits ~1.9× the
    vertices of the ball (cube / sphere), each costing a distance. The vertices skipped are
    outside the ball, the others are visited in the same order, so every sum is the same to the
    bit. A margin of 1e-6 cell keeps vertices that rounding put on a cell's face."""
    base = (i * dims[1] + j) * dims[2]
    if R <= 2.0 * cell:
        return start[base + k0], start[base + k1 + 1]
    eps = 1e-6 * cell
    x0 = lo[0] + i * cell
    y0 = lo[1] + j * cell
    dx = max(max(x0 - c[0], c[0] - (x0 + cell)) - eps, 0.0)
    dy = max(max(y0 - c[1], c[1] - (y0 + cell)) - eps, 0.0)
    h2 = R * R - dx * dx - dy * dy
    if h2 <= 0.0:
        return 0, 0
    h = np.sqrt(h2) + eps
    k0 = max(int(np.floor((c[2] - h - lo[2]) / cell)), k0)
    k1 = min(int(np.floor((c[2] + h - lo[2]) / cell)), k1)
    if k1 < k0:
        return 0, 0
    return start[base + k0], start[base + k1 + 1]


@njit(cache=True)
def _tapered_members(V, lo, cell, dims, start, order, c, R, inner, idx, tap):
    """The vertices of B(c, R) with a positive rim taper, in grid order, written into the scratch
    arrays ``idx`` and ``tap`` (their taper); returns how many."""
    i0, i1, j0, j1, k0, k1 = _cell_range(lo, cell, dims, c, R)
    R2 = R * R
    m = 0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            t0, t1 = _row_span(lo, cell, dims, start, c, R, i, j, k0, k1)
            for t in range(t0, t1):
                v = order[t]
                dx = V[v, 0] - c[0]
                dy = V[v, 1] - c[1]
                dz = V[v, 2] - c[2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 >= R2:
                    continue
                tp = _taper(np.sqrt(d2) / R, inner)
                if tp > 0.0:
                    idx[m] = v
                    tap[m] = tp
                    m += 1
    return m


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
            t0, t1 = _row_span(lo, cell, dims, start, c, R, i, j, k0, k1)
            for t in range(t0, t1):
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

    Only the taper band depends on c and R: w = a·τ(s), s = |v − c|/R, τ' = −1/(1 − inner) there,
    so ``∂m/∂c = Σ_band (v − m) ⊗ ∂w/∂c / Σw`` (and likewise for R). One pass over the ball: the
    band's sums are taken of ``v − c`` (|v − c| < R, no cancellation however far the mesh lies
    from the origin) and ``m − c`` is subtracted after. Returns False when the ball is empty."""
    sw = 0.0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    A = np.zeros((3, 3))     # Σ_band (v − c) ⊗ h_c,  h_c = −a τ' (v − c)/(d R)
    hc = np.zeros(3)         # Σ_band h_c
    B = np.zeros(3)          # Σ_band (v − c) h_R,    h_R = −a τ' s/R
    hR = 0.0                 # Σ_band h_R
    i0, i1, j0, j1, k0, k1 = _cell_range(lo, cell, dims, c, R)
    slope = -1.0 / (1.0 - inner)
    R2 = R * R
    inner2 = (inner * R) ** 2
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            t0, t1 = _row_span(lo, cell, dims, start, c, R, i, j, k0, k1)
            for t in range(t0, t1):
                v = order[t]
                dx = V[v, 0] - c[0]
                dy = V[v, 1] - c[1]
                dz = V[v, 2] - c[2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 >= R2:
                    continue
                a = area[v]
                if d2 <= inner2:
                    sw += a
                    s0 += a * dx
                    s1 += a * dy
                    s2 += a * dz
                    continue
                d = np.sqrt(d2)
                sr = d / R
                w = a * (1.0 - sr) / (1.0 - inner)
                sw += w
                s0 += w * dx
                s1 += w * dy
                s2 += w * dz
                g = a * slope
                f = -g / (d * R)
                h0 = f * dx
                h1 = f * dy
                h2 = f * dz
                gR = -g * sr / R
                A[0, 0] += dx * h0
                A[0, 1] += dx * h1
                A[0, 2] += dx * h2
                A[1, 0] += dy * h0
                A[1, 1] += dy * h1
                A[1, 2] += dy * h2
                A[2, 0] += dz * h0
                A[2, 1] += dz * h1
                A[2, 2] += dz * h2
                hc[0] += h0
                hc[1] += h1
                hc[2] += h2
                B[0] += dx * gR
                B[1] += dy * gR
                B[2] += dz * gR
                hR += gR
    if sw <= 0.0:
        return False
    e = np.empty(3)          # m − c
    e[0] = s0 / sw
    e[1] = s1 / sw
    e[2] = s2 / sw
    for a_ in range(3):
        out_m[a_] = c[a_] + e[a_]
        JR[a_] = (B[a_] - e[a_] * hR) / sw
        for b_ in range(3):
            Jc[a_, b_] = (A[a_, b_] - e[a_] * hc[b_]) / sw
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


@njit(cache=True)
def _mode_newton(V, area, lo, cell, dims, start, order, c, R, inner, iters, tol, m, Jc, JR, A):
    """Damped Newton steps ``(I − ∂m/∂c) δ = m − c`` towards the fixed point ``c = m(c; R)`` of
    one tapered ball, in place (a plain shift where the step is not finite or over R/4); True when
    ``|m − c| ≤ tol·R`` was reached within ``iters``. ``m, Jc, JR, A``: scratch (3,), (3,3), (3,),
    (3,3)."""
    for _ in range(iters):
        if not _ball_jacobian(V, area, lo, cell, dims, start, order, c, R, inner, m, Jc, JR):
            return False
        G = m - c
        if np.sqrt((G ** 2).sum()) <= tol * R:
            return True
        for a in range(3):
            for b in range(3):
                A[a, b] = (1.0 if a == b else 0.0) - Jc[a, b]
        step = np.linalg.solve(A, G)
        ns = np.sqrt((step ** 2).sum())
        if not np.isfinite(ns) or ns > 0.25 * R:
            c[:] = m
        else:
            c += step
    return False


@njit(cache=True, parallel=True)
def _mode_newton_many(V, area, lo, cell, dims, start, order, starts, R, inner, iters, tol):
    """Fixed points ``c = m(c; R)`` of one tapered ball each, from nearby starts, by
    :func:`_mode_newton`; NaN rows where the ball emptied or ``iters`` did not reach
    ``|m − c| ≤ tol·R``."""
    n = starts.shape[0]
    out = np.empty((n, 3))
    for s in prange(n):
        c = starts[s].copy()
        if _mode_newton(V, area, lo, cell, dims, start, order, c, R, inner, iters, tol,
                        np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3))):
            out[s] = c
        else:
            out[s, :] = np.nan
    return out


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


@njit(cache=True, parallel=True)
def _ball_capacities(V, area, lo, cell, dims, start, order, C, R, inner):
    """Kish's effective count (Σw)²/Σw² of the tapered balls B(C[s], R[s]), and their vertex counts."""
    m = C.shape[0]
    out = np.zeros(m)
    count = np.zeros(m, dtype=np.int64)
    for s in prange(m):
        c = C[s]
        r = R[s]
        i0, i1, j0, j1, k0, k1 = _cell_range(lo, cell, dims, c, r)
        r2 = r * r
        sw = 0.0
        sw2 = 0.0
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                t0, t1 = _row_span(lo, cell, dims, start, c, r, i, j, k0, k1)
                for t in range(t0, t1):
                    v = order[t]
                    dx = V[v, 0] - c[0]
                    dy = V[v, 1] - c[1]
                    dz = V[v, 2] - c[2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= r2:
                        continue
                    w = area[v] * _taper(np.sqrt(d2) / r, inner)
                    sw += w
                    sw2 += w * w
                    count[s] += 1
        out[s] = sw * sw / sw2 if sw2 > 0.0 else 0.0
    return out, count


def ball_capacities(geom: Geometry, centres, radii, *, taper_start: float = 0.7):
    """Kish's effective vertex count (:attr:`meshmark.carriers.Carrier.capacity`) of the tapered
    balls ``B(centres[s], radii[s])`` — the capacity of the local carriers read over them —
    without building the carriers, and the number of vertices in each (``ball(geom, c, R).size``);
    one parallel pass. Returns ``(capacity (m,), count (m,))``."""
    lo, cell, dims, start, _ = geom.grid
    Vs, As, order = geom.packed
    C = np.ascontiguousarray(np.atleast_2d(centres), dtype=np.float64).reshape(-1, 3)
    R = np.ascontiguousarray(np.broadcast_to(np.asarray(radii, dtype=np.float64), (C.shape[0],)))
    return _ball_capacities(Vs, As, lo, cell, dims, start, order, C, R, float(taper_start))


def mean_shift(geom: Geometry, starts, radius: float, *, taper_start: float = 0.7,
               iters: int = 200, tol: float = 1e-9) -> np.ndarray:
    """Fixed points of the area-weighted mean shift in tapered balls of ``radius`` (NaN if lost)."""
    lo, cell, dims, start, _ = geom.grid
    Vs, As, order = geom.packed
    S = np.ascontiguousarray(np.atleast_2d(starts), dtype=np.float64)
    return _mean_shift_many(Vs, As, lo, cell, dims, start, order, S, float(radius),
                            float(taper_start), int(iters), float(tol))


def mode_fixed_point(geom: Geometry, starts, radius: float, *, taper_start: float = 0.7,
                     iters: int = 40, tol: float = 1e-12) -> np.ndarray:
    """The mean-shift fixed points of tapered balls of ``radius`` near ``starts`` (the fixed
    point :func:`mean_shift` converges to, by Newton steps: from a point a small step away, as
    where the embedding moved the surface a little, plain shifts converge only linearly). NaN
    rows where it did not converge."""
    lo, cell, dims, start, _ = geom.grid
    Vs, As, order = geom.packed
    S = np.ascontiguousarray(np.atleast_2d(starts), dtype=np.float64)
    return _mode_newton_many(Vs, As, lo, cell, dims, start, order, S, float(radius),
                             float(taper_start), int(iters), float(tol))


def pair_fixed_point(geom: Geometry, centres, partners, *, gamma: float, beta: float,
                     taper_start: float = 0.7, iters: int = 80, tol: float = 1e-11, plain: int = 20):
    """Solve ``c = shift(c; R)``, ``c' = shift(c'; β·R)``, ``R = γ·|c − c'|`` from starting pairs.

    Returns ``(c, c', R, converged)`` for every pair (arrays of m rows).
    """
    lo, cell, dims, start, _ = geom.grid
    Vs, As, order = geom.packed
    A = np.ascontiguousarray(np.atleast_2d(centres), dtype=np.float64)
    B = np.ascontiguousarray(np.atleast_2d(partners), dtype=np.float64)
    return _pair_many(Vs, As, lo, cell, dims, start, order, A, B, float(gamma),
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
