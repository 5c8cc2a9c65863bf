"""The radius scan: local carriers found again without their partner ball.

A local carrier's radius comes from a pair of mean-shift fixed points, ``R = γ·|c − c'|``
(:mod:`meshmark.carriers`), so the pair search (:func:`meshmark.search.find_pairs`) finds a carrier
only where a crop left *both* balls whole. Measured on the crop benchmark's meshes (session 18,
docs/crop-carriers.md): 5–8 of 20 plane cuts of 50 % on bunny, elephant and fandisk leave some
marked carrier's own ball whole but cut its partner's — and no carrier of the other kind — so the
mark was lost although a whole carrier held it. Without the partner the radius must be found to
0.1–0.2 %: read 0.2 % off, a marked carrier's correlation falls to 0.3–1.0; 1 % off, to noise.

What survives in that ball is the mark itself. For every mean-shift fixed point ``c`` of the
suspect (the modes of the search's radius grid, on the analysis surface), the scan follows the
fixed point ``c(R)`` of ``B(c, R)`` over the radii around its grid radius (``± half a grid
step``), in steps of 0.2 %, and measures at each the carrier's *mark energy* — the share of its
readable bins whose statistic sits near an embedding target (``|margin| ≥ 0.5``, both signs of the
axis); around its two highest peaks it refines in steps of 0.025 % on the sharper share
(``|margin| ≥ 0.9``). A marked carrier's whole ball reads that share at 0.96–1.00 at its radius
(bunny, 30 % and 50 % cuts); unmarked fixed points peak at 0.39–0.83. Two short cuts that change
no reading measured: a start is refined only if its best coarse share reaches 0.6
(:data:`FINE_GATE`), and points whose mean shift still crawls where the others have come to rest
are not followed (:func:`_fixed_points`).

The energies do not depend on the key nor on the payload, so choosing a carrier's radius, its
sign, and which starts are read at all by energy (:data:`FINE_GATE`, :data:`MIN_ENERGY`) leaves
the null of the read bits against a random payload exact: only the carriers read are counted in the
false-positive correction, in a group of their own (:func:`meshmark.detection.budget_groups`).
Every refined start's best carrier is read: after a crop *and* noise a marked carrier's share at
≥ 0.9 falls to 0.45–0.95, often below unmarked fixed points' of the same crop (up to 0.86), while
its bits still read at p ≤ 10⁻⁸ (session 24, :data:`MIN_ENERGY`). The energies here
are computed in one numba pass per radius, the same sums as :func:`meshmark.carriers.local_carrier`
and :func:`meshmark.histogram.read_bits`; the carriers chosen are then built and read by those
functions themselves.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import get_num_threads, njit, prange

from meshmark.balls import (
    _mode_newton,
    _shift,
    _tapered_members,
    ball_capacities,
    mean_shift,
    mode_fixed_point,
)
from meshmark.search import LocalSearch, _dedupe_points, _voxel_starts, proxy_geometry
from meshmark.surface import Geometry

#: The coarse step of the scan (relative) and the fine step of its refinement: the share of bins
#: at |margin| ≥ 0.5 stays ≥ 0.7 within 0.2 % of a marked carrier's radius (bunny's five
#: carriers), the share at ≥ 0.9 falls to 0.4–0.9 within 0.1 %.
COARSE_STEP = 0.002
FINE_STEP = 0.00025
#: coarse peaks refined per fixed point
PEAKS = 2
#: mean-shift steps per radius while a fixed point is followed (the chosen one is then converged)
SHIFTS = 4
#: Newton steps onto each fine radius's fixed point from the followed point (a second candidate
#: there, taken only if they converged within NEWTON_REACH × R of it)
NEWTON = 4
NEWTON_REACH = 0.01
#: Carriers whose best share of bins at |margin| ≥ 0.9 is below this are not read (nor counted).
#: 0: every start the fine pass refines (:data:`FINE_GATE`) is read. Until session 24 it was 0.9
#: (marked whole carriers 0.96–1.00, unmarked fixed points of bunny's plain cuts at most 0.83), but
#: 0.1 % noise after the crop takes a marked carrier below it (the crop benchmark's seven meshes,
#: its first five 30 % and 50 % plane cuts and ball crops each, then noise, prototype
#: /tmp/p24/scan_noise.py: in 77 of the 105 crops some refined fixed point read the payload at
#: p ≤ 10⁻⁸, at energies 0.45–0.95 and the crop's highest energy in only 32; the unmarked crops'
#: fixed points reached 0.86). Read, each needs p ≤ ~5·10⁻⁸ / k among k readings (3–34 per crop
#: there) — for 64 balanced bits τ = 0.69 among 10, 0.72 among 30, against 0.66 alone.
MIN_ENERGY = 0.0
#: the fewest readable bins a scanned carrier needs (as for detection, 2^-20 ≈ 1e-6)
MIN_READ = 20
#: A start is refined only if its best coarse share (bins at |margin| ≥ 0.5) reaches this. Every
#: carrier the scan read on 24 marked 50 % plane cuts (bunny, elephant, fandisk, dragon: 39
#: carriers) peaked at ≥ 0.957 on the coarse radii; on the unmarked igea all 238 starts peaked at
#: ≤ 0.45, and refining them was a third of the scan (28.2 → 18.3 s). On small meshes the coarse
#: share of an unmarked ball is noisy (bunny: 79 of 88 starts above 0.6), so little is saved there.
#: Key-blind like the energies, so the null of what is read stays exact.
FINE_GATE = 0.6


@njit(cache=True)
def _tail_means(x, w, q_lo, q_hi, order):
    """Weighted means of the lowest ``q_lo`` and the highest ``q_hi`` fractions of the weight mass
    of ``x`` (:func:`meshmark.carriers.tail_mean`) in O(m): the values are bucketed, the buckets
    wholly inside a tail summed, and only the bucket a tail ends in sorted. ``order`` is scratch."""
    m = x.size
    nb = 128
    x_min = x[0]
    x_max = x[0]
    tot = 0.0
    for i in range(m):
        x_min = min(x_min, x[i])
        x_max = max(x_max, x[i])
        tot += w[i]
    span = x_max - x_min
    if not span > 0.0:
        return x_min, x_max
    bw = np.zeros(nb)
    bwx = np.zeros(nb)
    for i in range(m):
        b = min(int((x[i] - x_min) / span * nb), nb - 1)
        bw[b] += w[i]
        bwx[b] += w[i] * x[i]
    out = np.zeros(2)
    for side in range(2):
        need = (q_lo if side == 0 else q_hi) * tot
        cum = 0.0
        sx = 0.0
        sw = 0.0
        edge = -1
        for t in range(nb):
            b = t if side == 0 else nb - 1 - t
            if cum + bw[b] < need:
                cum += bw[b]
                sx += bwx[b]
                sw += bw[b]
            else:
                edge = b
                break
        if edge >= 0:
            k = 0
            for i in range(m):
                if min(int((x[i] - x_min) / span * nb), nb - 1) == edge:
                    order[k] = i
                    k += 1
            vals = np.empty(k)
            for t in range(k):
                vals[t] = x[order[t]]
            srt = np.argsort(vals)
            for t in range(k):
                i = order[srt[t]] if side == 0 else order[srt[k - 1 - t]]
                take = min(w[i], max(need - cum, 0.0))
                cum += w[i]
                if take > 0.0:
                    sx += take * x[i]
                    sw += take
                if cum >= need:
                    break
        out[side] = sx / sw if sw > 0.0 else 0.0
    return out[0], out[1]


@njit(cache=True)
def _energies(Va, A, VA, Vr, lo, cell, dims, start, order, c, R, inner, n_bits, min_count,
              strength, q_lo, q_hi, idx, tap, w, ra, srt, s0, s1, s2, out):
    """Mark energies of the carrier ``B(c, R)`` at both signs of its axis: ``out[s]`` the share of
    readable bins at |margin| ≥ 0.9, ``out[2 + s]`` at ≥ 0.5 (s = 0 the winding's sign, 1 the
    flipped). Returns the fewer of the two signs' readable bins (0 if the carrier is empty)."""
    m = _tapered_members(Va, lo, cell, dims, start, order, c, R, inner, idx, tap)
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for t in range(m):
        v = idx[t]
        w[t] = A[v] * tap[t]
        nx += tap[t] * VA[v, 0]
        ny += tap[t] * VA[v, 1]
        nz += tap[t] * VA[v, 2]
    out[:] = 0.0
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if m < 2 or length <= 0.0:
        return 0
    fewest = n_bits
    for si in range(2):
        sign = 1.0 if si == 0 else -1.0
        ox = c[0] - R * sign * nx / length
        oy = c[1] - R * sign * ny / length
        oz = c[2] - R * sign * nz / length
        for t in range(m):
            v = idx[t]
            ra[t] = np.sqrt((Va[v, 0] - ox) ** 2 + (Va[v, 1] - oy) ** 2 + (Va[v, 2] - oz) ** 2)
        r_lo, r_hi = _tail_means(ra[:m], w[:m], q_lo, q_hi, srt)
        if not r_hi > r_lo:
            fewest = 0
            continue
        width = (r_hi - r_lo) / n_bits
        s0[:] = 0.0
        s1[:] = 0.0
        s2[:] = 0.0
        for t in range(m):
            v = idx[t]
            rr = np.sqrt((Vr[v, 0] - ox) ** 2 + (Vr[v, 1] - oy) ** 2 + (Vr[v, 2] - oz) ** 2)
            x = (rr - r_lo) / width
            if x < 0.0 or x > n_bits:
                continue
            b = min(int(x), n_bits - 1)
            s0[b] += w[t] * (x - b)
            s1[b] += w[t]
            s2[b] += w[t] * w[t]
        n_read = 0
        high = 0
        mid = 0
        for b in range(n_bits):
            if s2[b] > 0.0 and s1[b] * s1[b] >= min_count * s2[b]:
                n_read += 1
                margin = abs(s0[b] / s1[b] - 0.5) / strength
                high += margin >= 0.9
                mid += margin >= 0.5
        if n_read > 0:
            out[si] = high / n_read
            out[2 + si] = mid / n_read
        fewest = min(fewest, n_read)
    return fewest


@njit(cache=True)
def _converge(Va, A, lo, cell, dims, start, order, c, R, inner, nxt, tol, iters):
    """Mean shift of ``c`` (in place) in B(c, R) until a step is at most ``tol``·R; False if the
    ball emptied."""
    for _ in range(iters):
        if not _shift(Va, A, lo, cell, dims, start, order, c, R, inner, nxt):
            return False
        step = np.sqrt(((nxt - c) ** 2).sum())
        c[:] = nxt
        if step <= tol * R:
            break
    return True


@njit(cache=True, parallel=True)
def _scan(Va, A, VA, Vr, lo, cell, dims, start, order, C0, r0, factors, inner, n_bits, min_count,
          strength, q_lo, q_hi, min_read, fine_step, n_fine, peaks, gate):
    """Per start ``C0[s]`` (a fixed point at radius ``r0[s]``): the fixed point followed over the
    radii ``r0[s]·factors`` (ascending, 1 among them), then refined around its ``peaks`` highest
    coarse energies if the highest reaches ``gate``. Returns per start the best fine energy (the
    share at ≥ 0.9, the sign's that is higher), its sign (0 the winding's, 1 flipped), radius and
    centre (radius 0: none read)."""
    ns = C0.shape[0]
    nf = factors.size
    best_e = np.zeros(ns)
    best_sign = np.zeros(ns, np.int64)
    best_R = np.zeros(ns)
    best_c = np.zeros((ns, 3))
    mid = 0
    for f in range(nf):
        if factors[f] <= 1.0:
            mid = f
    n = Va.shape[0]
    for s in prange(ns):
        idx = np.empty(n, np.int64)
        tap = np.empty(n)
        w = np.empty(n)
        ra = np.empty(n)
        srt = np.empty(n, np.int64)
        s0 = np.empty(n_bits)
        s1 = np.empty(n_bits)
        s2 = np.empty(n_bits)
        e = np.empty(4)
        nxt = np.empty(3)
        nc = np.empty(3)
        mm = np.empty(3)
        Jc = np.empty((3, 3))
        JR = np.empty(3)
        Am = np.empty((3, 3))
        coarse = np.full(nf, -1.0)
        cs = np.zeros((nf, 3))
        prev = np.empty(3)
        for direction in range(2):   # up from the start's radius, then down
            c = C0[s].copy()
            fs = range(mid, nf) if direction == 0 else range(mid - 1, -1, -1)
            first = True
            for f in fs:
                R = r0[s] * factors[f]
                if not first:
                    # the fixed point moves smoothly with R: start from the linear prediction
                    d = c - prev
                    prev[:] = c
                    c += d
                else:
                    prev[:] = c
                # a few shifts per step follow the fixed point (a crawling track on a near-
                # degenerate patch, e.g. a sphere's, would take hundreds to converge)
                if not _converge(Va, A, lo, cell, dims, start, order, c, R, inner, nxt, 1e-7,
                                 SHIFTS):
                    break
                if first and direction == 1:
                    prev[:] = C0[s]
                first = False
                cs[f] = c
                got = _energies(Va, A, VA, Vr, lo, cell, dims, start, order, c, R, inner, n_bits,
                                min_count, strength, q_lo, q_hi, idx, tap, w, ra, srt, s0, s1, s2,
                                e)
                if got >= min_read:
                    coarse[f] = max(e[2], e[3]) + 1e-3 * max(e[0], e[1])
        # a start whose coarse shares all stay below the gate is not refined
        for _ in range(peaks if coarse.max() >= gate else 0):
            f = np.argmax(coarse)
            if coarse[f] < 0.0:
                break
            for g in range(max(f - 1, 0), min(f + 2, nf)):
                coarse[g] = -1.0
            Rc = r0[s] * factors[f]
            c = cs[max(f - 1, 0)].copy()
            for j in range(-n_fine, n_fine + 1):
                R = Rc * (1.0 + fine_step) ** j
                if not _converge(Va, A, lo, cell, dims, start, order, c, R, inner, nxt, 1e-9,
                                 SHIFTS):
                    break
                # Two candidates per radius: the followed point (the track, as it was) and the
                # fixed point itself, by Newton from it. On an ill-conditioned mode (the shift
                # contracting by 0.95 a step) the track lags behind the fixed point and its
                # energy peaks off the radius (bunny, marked and whole: 0.83 at 4e-4 R off,
                # 1.00 at it); on a ball a crop cut a little the lagging track stays nearer the
                # marked centre than the cut ball's own fixed point does (elephant: 1.00 on the
                # track, 0.75 at the fixed point). Both energies are key-blind; the best is read.
                # Newton's point is taken only within NEWTON_REACH × R of the track.
                nc[:] = c
                newton = _mode_newton(Va, A, lo, cell, dims, start, order, nc, R, inner, NEWTON,
                                      1e-9, mm, Jc, JR, Am) \
                    and np.sqrt(((nc - c) ** 2).sum()) <= NEWTON_REACH * R
                for cand in range(2 if newton else 1):
                    p = c if cand == 0 else nc
                    got = _energies(Va, A, VA, Vr, lo, cell, dims, start, order, p, R, inner,
                                    n_bits, min_count, strength, q_lo, q_hi, idx, tap, w, ra, srt,
                                    s0, s1, s2, e)
                    if got < min_read:
                        continue
                    sign = 0 if e[0] >= e[1] else 1
                    score = e[sign] + 1e-3 * e[2 + sign]
                    if score > best_e[s]:
                        best_e[s] = score
                        best_sign[s] = sign
                        best_R[s] = R
                        best_c[s] = p.copy()
    return best_e, best_sign, best_R, best_c


def _balanced(cost, threads: int) -> np.ndarray:
    """An order of the tasks (``cost`` each) whose ``threads`` equal contiguous blocks — how numba
    splits a prange — cost about the same: largest first, each to the cheapest block not full."""
    cost = np.asarray(cost, dtype=np.float64)
    t = max(int(threads), 1)
    sizes = [len(b) for b in np.array_split(np.arange(cost.size), t)]
    blocks: list[list[int]] = [[] for _ in range(t)]
    load = np.zeros(t)
    for i in np.argsort(-cost, kind="stable"):
        open_ = [b for b in range(t) if len(blocks[b]) < sizes[b]]
        b = min(open_, key=lambda b: load[b])
        blocks[b].append(int(i))
        load[b] += cost[i]
    return np.asarray([i for b in blocks for i in b], dtype=np.int64)


#: A start's way onto its fixed point on the mesh, from its mode on the proxy: START_SHIFTS plain
#: shifts, then at most START_NEWTON Newton steps (taken if they converge within START_REACH × r).
#: A start Newton does not bring to a fixed point and that one plain shift still moves by more than
#: CRAWL × r is crawling along a near-degenerate patch and is not followed. Measured on the
#: unmarked igea: 300 plain shifts left 194 of 238 starts crawling and took 12.7 s of a 50.4 s
#: detection (under load); on 42 crops of seven marked meshes the scan read the same carriers
#: from the new starts (docs/speed.md "Session 23").
START_SHIFTS = 30
START_NEWTON = 8
START_REACH = 0.05
CRAWL = 1e-6


def _fixed_points(geom: Geometry, C: np.ndarray, r: float, taper_start: float) -> np.ndarray:
    """The scan's starts at radius ``r`` from points ``C`` a few shifts from their modes: each
    one's fixed point by Newton steps (quadratic where the shift contracts slowly: on a 50 % cut
    of the marked bimba, a start 300 plain shifts left crawling held a marked carrier), or the
    point itself if it is still (one shift moves it by at most ``CRAWL``·r); crawling points,
    whose track no fixed point anchors, are dropped (:data:`START_SHIFTS`)."""
    C = mean_shift(geom, C, r, taper_start=taper_start, tol=1e-9, iters=START_SHIFTS)
    C = C[np.all(np.isfinite(C), axis=1)]
    if len(C) == 0:
        return C
    N = mode_fixed_point(geom, C, r, taper_start=taper_start, iters=START_NEWTON)
    ok = np.all(np.isfinite(N), axis=1)
    ok[ok] = np.linalg.norm(N[ok] - C[ok], axis=1) < START_REACH * r
    # the one-shift test only where Newton did not settle
    still = ok.copy()
    if not ok.all():
        rest = C[~ok]
        step = np.linalg.norm(mean_shift(geom, rest, r, taper_start=taper_start, tol=0.0,
                                         iters=1) - rest, axis=1)
        still[~ok] = step <= CRAWL * r
    return np.where(ok[:, None], N, C)[still]


def scan_search(search: LocalSearch, band: tuple[float, float]) -> LocalSearch:
    """The radii the scan covers: from the embedder's band's bottom (× the suspect's diagonal: a
    crop only shrinks the diagonal, so a carrier's radius relative to it only grows) to the pair
    search's top (1.7 × the band's top, a 50 % cut)."""
    return replace(search, radius_min=float(band[0]))


def _near(P, near, r: float) -> np.ndarray:
    """Which points of ``P`` lie within ``r`` of a centre of ``near`` (all when ``near`` is None)."""
    if near is None:
        return np.ones(len(P), bool)
    C = np.asarray(near, dtype=np.float64).reshape(-1, 3)
    if len(P) == 0 or len(C) == 0:
        return np.zeros(len(P), bool)
    return (np.linalg.norm(P[:, None] - C[None], axis=2) < r).any(axis=1)


def scan_starts(geom: Geometry, search: LocalSearch, *, min_capacity: float = 0.0, near=None,
                shifts: int | None = None):
    """The fixed points the scan follows: at every radius ``r`` of the search's grid, the mean-shift
    modes from the search's voxel starts (found on the proxy lumped at ``proxy_cell``·r, as
    :func:`meshmark.search.find_pairs` does, then converged on the mesh; :func:`_fixed_points`
    drops those that crawl instead), distinct, whose ball
    at the top of the radii scanned around ``r`` can hold ``min_capacity`` effective vertices.
    ``near``: centres (k, 3) — only the modes within half a grid radius of one of them, from the
    voxel starts within a radius (what the embedder's check of its own carriers needs: each mode
    is followed on its own, so these are the modes the whole scan would follow there).
    ``shifts``: converge on the mesh by that many plain shifts instead, keeping crawling points
    (the rule the embedder's choice of unpaired carriers was measured with).
    Returns ``(starts (s, 3), radii (s,))``."""
    D = geom.diagonal
    s = search
    half = np.sqrt(s.radius_step)
    # every radius of [radius_min, radius_max] within half a step of a level
    n_r = int(np.floor(np.log(s.radius_max / s.radius_min) / np.log(s.radius_step) + 0.5)) + 1
    held = geom.area > 0
    density = held.sum() / max(float(geom.area[held].sum()), 1e-300)
    C_all, r_all = [], []
    for k in range(n_r):
        r = D * s.radius_min * s.radius_step ** k
        # A ball holds more than a flat disc where the surface folds back into it: on casting a
        # disc of 0.14 × the diagonal holds 255 vertices at the mean density, the ball around a
        # marked carrier there 387 effective ones (and a flat-disc rule skipped its level, so the
        # scan never found casting's carriers). Skipped: radii too small for four sheets.
        if density * np.pi * (half * r) ** 2 < 0.25 * min_capacity:
            continue
        g = proxy_geometry(geom, s.proxy_cell * r) if s.proxy_cell > 0 else geom
        S = _voxel_starts(g, s.start_spacing * r)
        S = S[_near(S, near, r)]
        C = mean_shift(g, S, r, taper_start=s.taper_start, tol=1e-4, iters=100)
        C = _dedupe_points(C[np.all(np.isfinite(C), axis=1)], 0.01 * r)
        if shifts is None:
            C = _fixed_points(geom, C, r, s.taper_start)
        else:
            C = mean_shift(geom, C, r, taper_start=s.taper_start, tol=1e-9, iters=shifts)
            C = C[np.all(np.isfinite(C), axis=1)]
        # starts this close follow one track
        C = _dedupe_points(C, 0.01 * r)
        C = C[_near(C, near, 0.5 * r)]
        if min_capacity > 0 and len(C):
            cap, _ = ball_capacities(geom, C, half * r, taper_start=s.taper_start)
            C = C[cap >= min_capacity]
        C_all.append(C)
        r_all.append(np.full(len(C), r))
    if not C_all:
        return np.empty((0, 3)), np.empty(0)
    return np.concatenate(C_all), np.concatenate(r_all)


def scan_radii(geom: Geometry, V, search: LocalSearch, *, n_bits: int, min_count: float,
               strength: float, range_quantiles=(0.02, 0.9), min_capacity: float = 0.0,
               min_energy: float = MIN_ENERGY, near=None, fine_gate: float = FINE_GATE):
    """The carriers the radius scan reads on ``geom`` (the analysis surface; bins on the real
    positions ``V``): distinct ``(c, R, flipped)`` whose best mark energy reaches ``min_energy``.
    ``near``: scan only the modes near these centres (:func:`scan_starts`). ``fine_gate``: the
    coarse share a start's peak needs to be refined (:data:`FINE_GATE`; 0 refines every peak).
    Returns ``(centres (k, 3), radii (k,), flipped (k,) bool, energies (k,))``."""
    C0, r0 = scan_starts(geom, search, min_capacity=min_capacity, near=near)
    if len(C0) == 0:
        return np.empty((0, 3)), np.empty(0), np.empty(0, bool), np.empty(0)
    lo, cell, dims, start, order = geom.grid
    Vs, As, packed = geom.packed
    VA = np.ascontiguousarray(geom.vector_area[order])
    Vr = np.ascontiguousarray(np.asarray(V, dtype=np.float64)[order])
    n_side = int(np.ceil(0.5 * np.log(search.radius_step) / np.log1p(COARSE_STEP)))
    factors = (1.0 + COARSE_STEP) ** np.arange(-n_side, n_side + 1)
    n_fine = int(round(COARSE_STEP / FINE_STEP))
    q_lo, q_hi = range_quantiles
    # numba splits a prange into equal contiguous blocks, one per thread, and the starts come level
    # by level, the largest balls last (igea: one thread's half took 21 s, the other's 8 s); each
    # start is scanned on its own, so dealing them out largest first and putting the results back
    # in order changes nothing but the wall time
    perm = _balanced(r0, get_num_threads())
    e, sign, R, c = _scan(Vs, As, VA, Vr, lo, cell, dims, start, packed,
                          np.ascontiguousarray(C0[perm]), np.ascontiguousarray(r0[perm]), factors,
                          float(search.taper_start), int(n_bits), float(min_count),
                          float(strength), float(q_lo), float(1.0 - q_hi), MIN_READ, FINE_STEP,
                          n_fine, PEAKS, float(fine_gate))
    back = np.empty_like(perm)
    back[perm] = np.arange(perm.size)
    e, sign, R, c = e[back], sign[back], R[back], c[back]
    # (the scores carry 1e-3 × the coarse share as a tie-break between equal fine shares)
    keep = np.flatnonzero((R > 0) & (e >= min_energy))
    # the followed fixed point converged at the chosen radius (what the carrier is built from)
    for i in keep:
        c[i] = mean_shift(geom, c[i][None], float(R[i]), taper_start=search.taper_start,
                          tol=1e-12, iters=1000)[0]
    keep = keep[np.all(np.isfinite(c[keep]), axis=1)]
    # many starts climb to the same carrier: keep one of each
    key = np.round(np.column_stack([c[keep], R[keep], sign[keep]]) / (1e-6 * geom.diagonal))
    _, first = np.unique(key.astype(np.int64), axis=0, return_index=True)
    keep = keep[np.sort(first)]
    return c[keep], R[keep], sign[keep] == 1, np.minimum(e[keep], 1.0)
