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
      and is exact whenever both balls are whole. :func:`meshmark.search.find_pairs` enumerates
      every such pair on a mesh, blind; every reading it yields must be counted in the
      false-positive correction.
      Measured (``python benchmarks/bench_carriers.py``): with β = 1 (partner ball as large as the
      carrier) far more pairs are stable than with β = ½, and after random plane cuts the blind
      search re-finds, exactly, most carriers that the cut left whole.
    * **norm origin** ``o = c − h·R·n̂``, with ``n̂`` the weighted mean vertex normal of the ball: a
      point behind the surface. Norms from ``c`` itself would run *along* a near-flat patch, so a
      bin could only be moved by sliding vertices tangentially — invisible to an area-weighted
      statistic, and wiped out by any re-meshing. From ``o`` the norms grow across the patch and a
      displacement along the surface normal changes them at a rate ``u·n ≥ cos 45°`` (h = 1).
      The sign of ``n̂`` comes from the faces' winding, which a mirror or a flip of the faces'
      orientation (a pipeline's export, "recalculate normals") reverses; so the extractor reads
      every carrier at both signs, both counted in the false-positive correction
      (:func:`meshmark.detection.read_local`), and the embedder marks the winding's.
    * **range**: weighted tail means of the norms (continuous in the weights, unlike min/max).
    * **reach** (``Params.local_reach``, default 1): with reach > 1 the bins are read over
      ``B(c, reach·R)`` while the axis, origin and range still come from the pair's own ball
      ``B(c, R)`` — the core — alone: a crop must leave the two pair balls whole for the carrier to
      be found exactly, and may then take part of the reading ball, which only removes vertices
      from the bins.

Weights are lumped vertex areas (eq. 2), so that a bin statistic describes the surface rather than
its sampling (what survives simplification). An embedding that writes the payload into these
carriers must hold every centre, partner, axis and range where the extractor will find them
(:mod:`meshmark.embedding`). Carriers are measured on the analysis surface
(:mod:`meshmark.smoothing`), their bins read on the real positions.

Per-mesh data (areas, normals, diagonal, a spatial grid) are computed once in
:class:`meshmark.surface.Geometry`.
Finding local carriers blind (the extractor's search, and the embedder's choice) is
:mod:`meshmark.search`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    """:attr:`Carrier.capacity` of the tapered balls ``B(centres[s], radii[s])`` — the capacity of
    the local carriers read over them — without building the carriers, and the number of vertices
    in each (``ball(geom, c, R).size``); one parallel pass. Returns ``(capacity (m,), count (m,))``."""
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
    weight mass of ``x`` (the element crossing the fraction counts in part; among equal values the
    first in index order first).

    Only the tail is sorted: the smallest ``k`` keys are selected in O(n) (a partition; every key
    equal to the k-th joins them) and sorted stably, ``k`` grown until their weight reaches the
    tail's — the order a stable sort of all of ``x`` gives, on its prefix. The embedder measures
    Cho's whole-mesh range this way at every joint step (igea, 134k vertices: two full sorts took
    2 s of an embedding)."""
    key = -x if upper else x
    n = key.size
    target = q * w.sum()
    k = min(n, int(1.25 * q * n) + 256)
    while True:
        if k >= n:
            order = np.argsort(key, kind="stable")
        else:
            sel = np.flatnonzero(key <= np.partition(key, k - 1)[k - 1])
            order = sel[np.argsort(key[sel], kind="stable")]
        ws = w[order]
        cum = np.cumsum(ws)
        if k >= n or cum[-1] >= target:
            break   # every element after the prefix lies wholly beyond the tail
        k *= 2
    take = np.minimum(ws, np.maximum(target - (cum - ws), 0.0))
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
                  range_quantiles=(0.02, 0.9), reach: float = 1.0, flip: bool = False) -> Carrier:
    """The carrier of the pair fixed point ``(c, p, R)`` (see the module docstring); ``p`` is its
    partner centre.

    ``reach`` 1: the carrier is the ball ``B(c, R)``, its axis and norm range measured on all of it.
    ``reach`` m > 1 (a *core-anchored* carrier): the bins are read over the larger ball
    ``B(c, m·R)``, but everything the extractor must find again — the axis, the origin (at depth
    ``m·R`` behind ``c``) and the range — comes from the core ``B(c, R)`` (the pair's own ball)
    alone, so a crop that leaves the pair whole and takes part of the outer ball leaves the
    geometry exact and only removes vertices from the bins. The range: :func:`_core_range`, the
    core's norms extrapolated to the middle of the reading ball's taper band. Measured before
    building it (docs/crop-carriers.md "Core-anchored carriers"): read with the uncut origin and
    range, carriers a crop cut to 11–45 % of their weight still read 21/21 – 49/49 bins right.
    ``flip``: the axis reversed — the carrier as it reads when the faces' orientation is flipped
    or the mesh mirrored (the origin on the other side of the surface).
    """
    return _local_carriers(geom, c, p, R, taper_start, depth, range_quantiles, reach,
                           (-1.0 if flip else 1.0,))[0]


def local_carrier_signs(geom: Geometry, c, p, R: float, *, taper_start: float = 0.7,
                        depth: float = 1.0, range_quantiles=(0.02, 0.9), reach: float = 1.0
                        ) -> tuple[Carrier, Carrier]:
    """:func:`local_carrier` at both signs of its axis, ``(the winding's, flipped)`` — what the
    extractor reads (:func:`meshmark.detection.local_carriers`); the balls and the axis are found
    once for both (the ball query is over a third of a carrier's cost, measured on igea)."""
    return _local_carriers(geom, c, p, R, taper_start, depth, range_quantiles, reach, (1.0, -1.0))


def _local_carriers(geom: Geometry, c, p, R: float, taper_start: float, depth: float,
                    range_quantiles, reach: float, signs) -> tuple[Carrier, ...]:
    """The carriers of :func:`local_carrier`, one per sign of the axis in ``signs``."""
    c = np.asarray(c, dtype=np.float64)
    core_idx, core_tap = _tapered_ball(geom, c, R, taper_start)
    idx, tap = ((core_idx, core_tap) if reach == 1.0
                else _tapered_ball(geom, c, reach * R, taper_start))
    a = geom.area[idx]
    w = a * tap
    mean = w.mean() if w.size else 1.0
    weights = w / mean if w.size else w
    movable = tap >= 1.0
    partner = np.asarray(p, dtype=np.float64)
    # the taper-weighted sum of vector areas: over the untapered core it is a boundary integral
    # (½∮ x × dx), blind to the ripples an embedding adds inside; a sum of unit vertex normals
    # turned by up to 1e-2 rad under those ripples (measured on the bunny), moving o by R/100.
    n_sum = (core_tap[:, None] * geom.vector_area[core_idx]).sum(0)
    length = float(np.linalg.norm(n_sum))
    lo, hi = range_quantiles
    out = []
    for sign in signs:
        axis = sign * n_sum / length if length > 0 else np.zeros(3)
        origin = c - depth * reach * R * axis
        if idx.size == 0:
            rr = (0.0, 0.0)
        elif reach == 1.0:
            rho = np.linalg.norm(geom.V[idx] - origin, axis=1)
            rr = (tail_mean(rho, w, lo, False), tail_mean(rho, w, 1.0 - hi, True))
        else:
            rr = _core_range(geom, core_idx, core_tap, c, origin, lo,
                             0.5 * (1.0 + taper_start) * reach * R)
        out.append(Carrier(kind="local", vertices=idx, weights=weights, movable=movable,
                           origin=origin, rho_range=rr, centre=c, radius=float(R),
                           partner=partner, axis=axis, taper=tap))
    return tuple(out)


def _core_range(geom: Geometry, idx, tap, c, origin, lo: float, h: float) -> tuple[float, float]:
    """A core-anchored carrier's norm range, from its core alone: ``ρ_lo`` the core's lowest tail
    mean, ``ρ_hi`` where the core's norms, fitted as ``ρ² = ρ_lo² + k·s²`` (s the distance from
    the centre; k = 1 on a flat patch, below 1 where the surface bends towards the origin, above
    where it bends away), reach at ``s = h``. Measured on the bunny's carriers (reach 2): the fit
    leaves 2–35 of 64 bins too sparse to read where the reading ball's own tail means leave 1–28;
    the flat rule (k = 1) 35–37 on three of four."""
    P = geom.V[idx]
    w = geom.area[idx] * tap
    if idx.size == 0 or w.sum() <= 0:
        return 0.0, 0.0
    rho = np.linalg.norm(P - origin, axis=1)
    r_lo = tail_mean(rho, w, lo, False)
    s2 = ((P - c) ** 2).sum(1)
    den = float((w * s2 * s2).sum())
    k = float((w * (rho * rho - r_lo * r_lo) * s2).sum()) / den if den > 0 else 1.0
    # a floor: a cap bending towards the origin would otherwise give an empty or inverted range
    k = max(k, 0.05)
    return float(r_lo), float(np.sqrt(r_lo * r_lo + k * h * h))


def _tapered_ball(geom: Geometry, c, R: float, taper_start: float):
    """The vertices of ``B(c, R)`` with a positive rim taper, and the taper (1 inside
    ``taper_start·R``, falling linearly to 0 at R)."""
    idx = ball(geom, c, R)
    s = np.linalg.norm(geom.V[idx] - c, axis=1) / R
    tap = np.where(s <= taper_start, 1.0, np.clip((1.0 - s) / (1.0 - taper_start), 0.0, 1.0))
    keep = tap > 0
    return idx[keep], tap[keep]
