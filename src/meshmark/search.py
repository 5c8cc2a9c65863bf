"""The blind search for local carriers, and the embedder's choice among them.

The extractor does not know where the embedder put its carriers nor at what scale: it enumerates
every converged pair fixed point ``(c, c', R)`` (:func:`meshmark.carriers.pair_fixed_point`) over a
geometric grid of radii relative to the suspect's own diagonal (:func:`find_pairs`), coarse to fine —
on a proxy of the surface lumped per radius (:func:`proxy_geometry`), each proxy pair finished by
Newton on the mesh. The embedder marks only carriers this same search finds, stably: under jittered
restarts (:func:`pair_stability`) and on a grid of another phase (:func:`search_stability`), as many
as keep their separation (:func:`choose_carriers`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from meshmark.balls import ball_capacities, mean_shift, pair_fixed_point
from meshmark.carriers import local_carrier
from meshmark.histogram import bin_of, effective_counts
from meshmark.surface import Geometry, build_grid


@dataclass(frozen=True)
class LocalSearch:
    """How the extractor (and the embedder, which marks what the extractor will find) looks for local
    carriers. Radii are relative to the bounding-box diagonal of the mesh searched; the pair rule
    ``R = gamma·|c − c'|`` makes the radius found independent of that diagonal."""

    gamma: float = 1.0
    beta: float = 1.0
    taper_start: float = 0.7
    # the carriers' reading balls, × the pair radius (meshmark.carriers.local_carrier): every pair
    # is read at each reach whose pair radii (pair_radii) hold its radius
    reaches: tuple[float, ...] = (1.0,)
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

    def pair_radii(self, reach: float) -> tuple[float, float]:
        """The pair radii (× diagonal) read at ``reach``: the searched ``[radius_min, radius_max]``
        spans every reach's, whose reading radii (pair radius × reach) are the same for all."""
        top, bottom = max(self.reaches), min(self.reaches)
        return self.radius_min * top / reach, self.radius_max * bottom / reach

    def readings(self, R, diagonal: float):
        """``[(reach, indices into R)]``: the pairs read at each reach, those whose radii it holds
        (a fixed point may converge a little outside the searched grid: the smallest reach takes
        every pair above, the largest every one below; one reach takes all)."""
        R = np.asarray(R, dtype=np.float64)
        out = []
        for reach in self.reaches:
            lo, hi = self.pair_radii(reach)
            lo = 0.0 if reach == max(self.reaches) else lo * diagonal
            hi = np.inf if reach == min(self.reaches) else hi * diagonal
            out.append((reach, np.flatnonzero((R >= lo) & (R <= hi))))
        return out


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


def _mirrored_pairs(geom: Geometry, c, p, *, gamma: float, beta: float, **kw):
    """:func:`meshmark.carriers.pair_fixed_point` of the rows ``(c[i], p[i])``, each pair solved
    once with its mirror ``(p[i], c[i])`` where that is a row too.

    With ``β = 1`` the pair iteration is symmetric: from ``(c', c)`` it follows the mirror image of
    the track from ``(c, c')``, step for step — and the search starts every pair of modes both
    ways (the carrier centred at c and the one centred at c'). So a row whose mirror came earlier
    gets that row's result swapped: half the pair iterations, the rows and their order as they
    were (the embedder's restarts draw in that order, :func:`pair_stability`). The mirror's track
    differs from its own by rounding only (the 6×6 Newton systems are permutations of each other)."""
    c = np.ascontiguousarray(c, dtype=np.float64).reshape(-1, 3)
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
    if beta != 1.0 or len(c) < 2:
        return pair_fixed_point(geom, c, p, gamma=gamma, beta=beta, **kw)
    rows = np.column_stack([c, p])
    first: dict[bytes, int] = {}
    for i in range(len(rows) - 1, -1, -1):
        first[rows[i].tobytes()] = i
    mirror = np.array([first.get(np.concatenate([p[i], c[i]]).tobytes(), -1)
                       for i in range(len(rows))])
    derived = (mirror >= 0) & (mirror < np.arange(len(rows)))
    solve = np.flatnonzero(~derived)
    C, P, R, ok = (np.empty((len(rows), 3)), np.empty((len(rows), 3)), np.empty(len(rows)),
                   np.zeros(len(rows), bool))
    C[solve], P[solve], R[solve], ok[solve] = pair_fixed_point(
        geom, c[solve], p[solve], gamma=gamma, beta=beta, **kw)
    d, m = np.flatnonzero(derived), mirror[derived]
    C[d], P[d], R[d], ok[d] = P[m], C[m], R[m], ok[m]
    return C, P, R, ok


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
                    diagonal=geom.diagonal, grid=build_grid(C, A, 2.0 * h))


def find_pairs(geom: Geometry, search: LocalSearch = LocalSearch(), *, min_vertices: float = 0.0,
               progress=None):
    """Every local-carrier geometry the extractor can read on this mesh: converged joint fixed points
    ``(c, c', R)`` of :func:`pair_fixed_point`, distinct.

    Coarse to fine. For each radius ``r`` of a geometric grid: mean-shift fixed points from voxel
    starts, and every two of them at a distance ≈ r/γ start a pair iteration — all on a proxy of
    the surface lumped at ``proxy_cell``·r (:func:`proxy_geometry`). Every distinct converged proxy
    pair is then finished by Newton steps on the mesh itself, so what is returned is an exact fixed
    point of the mesh (what the embedder holds and the extractor reads), only its *starts* come from
    the proxy. Measured against the search on the mesh itself (``python benchmarks/bench_search.py
    MESH ...``; a test repeats it on a bumpy sphere): on the seven shared meshes the proxy search
    returns 71 of the 72 stable pairs of the embedder's band that the full search finds, in 0.08–0.54
    of its time (bunny 1.2 s against 2.8 s, dragon 0.5 s against 6.5 s), and its cost per level no
    longer grows with the vertex count. ``proxy_cell = 0`` searches on the mesh itself.
    ``progress(stage)``, if given, hears each radius of the grid and the finishing step, counted.
    ``min_vertices``: radii of the grid whose largest reading ball (× the largest reach) would hold,
    at the mesh's mean vertex density, under a quarter of this many vertices are skipped — its
    carriers could not be read, and tiny radii have the most fixed points (a 2.6k-vertex sphere at
    reach 2: 42818 pairs and 8 minutes, against 2170 at reach 1). Only radii below those of the
    smallest reach are skipped: skipping any of those changes which candidates the embedder's
    restarts draw for (:func:`pair_stability`), and moved casting's default choice from 4 carriers
    to 3, its 10 % crops detected from 19 to 12 of 20 (measured).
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

    # vertices per unit area, for the radii too small to hold a carrier
    held = geom.area > 0
    density = held.sum() / max(float(geom.area[held].sum()), 1e-300)
    top = max(s.reaches)
    floor = s.pair_radii(min(s.reaches))[0] * D
    found_c, found_p, found_R = [], [], []
    for k in range(n_r):
        if progress:
            progress(f"radius {k + 1}/{n_r}")
        r = D * s.radius_min * s.radius_step ** k
        if r < floor and density * np.pi * (top * r) ** 2 < 0.25 * min_vertices:
            continue
        g = surface(k)
        A = fixed(k, g)
        B = A if kb == 0 else fixed(k + kb, surface(k + kb))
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
            c, p, _, _ = _mirrored_pairs(g, c, p, plain=s.warm_iters, iters=s.warm_iters,
                                         tol=1e-12, **iters)
            alive = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(p), axis=1)
            key = np.round(np.column_stack([c, p])[alive] / (1e-3 * D)).astype(np.int64)
            _, first = np.unique(key, axis=0, return_index=True)
            c, p = c[alive][np.sort(first)], p[alive][np.sort(first)]
        c, p, R, ok = _mirrored_pairs(g, c, p, plain=s.plain_iters,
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
        if progress:
            progress(f"finishing {len(c)} pairs on the mesh")
        # finish on the mesh: from a proxy fixed point, Newton converges in a few steps to the
        # mesh's own (plain shifts first would only crawl there)
        c, p, R, ok = _mirrored_pairs(geom, c, p, plain=s.polish_plain,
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
                     phases=SEARCH_PHASES, min_vertices: float = 0.0,
                     progress=None, found: dict | None = None) -> np.ndarray:
    """Fraction of shifted searches that find each pair ``(c, R)`` again.

    The search's radius grid and its voxel starts are tied to the suspect's own diagonal, which a
    crop changes; so which fixed points it reaches from its starts depends on the crop even when a
    carrier is left whole. Measured on dragon: a 10 % plane cut (diagonal × 0.982) left both marked
    carriers whole, and the search found neither — the same search with its radii scaled by 1.06
    or 1.12 found both. A carrier that :func:`find_pairs` finds whatever the phase of its grid is
    one the extractor finds after a crop. ``progress`` and ``min_vertices`` as in
    :func:`find_pairs`. ``found``: a dict that keeps each shifted search's pairs for the next call
    on the same ``geom`` and ``search`` (the embedder checks each reach's candidates against the
    same shifted searches). Returns (m,) in [0, 1].
    """
    c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64).ravel()
    hits = np.zeros(len(R))
    if len(R) == 0:
        return hits
    tol = 1e-5 * geom.diagonal
    found = {} if found is None else found
    for f in phases:
        shifted = replace(search, radius_min=search.radius_min * f,
                          radius_max=search.radius_max * f)
        if (shifted, min_vertices) not in found:
            found[shifted, min_vertices] = find_pairs(geom, shifted, min_vertices=min_vertices,
                                                      progress=progress)
        c2, _, R2 = found[shifted, min_vertices]
        if len(R2) == 0:
            continue
        d = np.linalg.norm(c[:, None] - c2[None], axis=2) + np.abs(R[:, None] - R2[None])
        hits += d.min(axis=1) < tol
    return hits / len(phases)


def choose_carriers(geom: Geometry, c, p, R, search: LocalSearch = LocalSearch(), *,
                    radius_band: tuple[float, float] = (0.10, 0.22), min_stability: float = 0.875,
                    separation: float = 0.5, order: str = "largest", min_capacity: float = 0.0,
                    min_search_stability: float = 0.0, reach: float | None = None,
                    avoid=None, min_bins: int = 0, n_bins: int = 64, min_bin_count: float = 5.0,
                    progress=None, searched: dict | None = None):
    """The embedder's choice among the pairs :func:`find_pairs` returns: radius within
    ``radius_band`` × diagonal, effective vertex count at least ``min_capacity``, stable under
    restarts (:func:`pair_stability`) and, if asked, found again by searches on shifted grids
    (:func:`search_stability` ≥ ``min_search_stability``); of these, the most that keep their
    centres at least ``separation`` × the smaller radius apart, ``order`` ("largest" or
    "smallest" radius first) deciding among equally many. ``progress(stage)`` hears the checks,
    counted. ``reach``: the carriers' reading reach (default the search's first); ``avoid``:
    ``(centres (k,3), radii (k,))`` of carriers already chosen (radii in this call's units, pair
    radius × ``reach`` / this reach), kept ``separation`` × the smaller radius away from.
    ``min_bins``: of ``n_bins`` bins, at least this many must hold ``min_bin_count`` effective
    vertices (the rest are erased: a carrier is detected on the bits it can read, see
    :func:`readable_floor`). ``searched``: :func:`search_stability`'s ``found``, kept by a caller
    that chooses again on the same mesh. Returns indices into ``c``."""
    D = geom.diagonal
    reach = search.reaches[0] if reach is None else float(reach)
    ok = np.flatnonzero((R > radius_band[0] * D) & (R < radius_band[1] * D))
    if avoid is not None and len(avoid[1]) and ok.size:
        ac, ar = np.asarray(avoid[0]).reshape(-1, 3), np.asarray(avoid[1], dtype=np.float64)
        d = np.linalg.norm(c[ok][:, None] - ac[None], axis=2)
        ok = ok[~(d <= separation * np.minimum(R[ok][:, None], ar[None])).any(axis=1)]
    built: dict = {}   # each candidate's carrier, built once for both checks

    def holds(i, bins: bool):
        if i not in built:
            built[i] = local_carrier(geom, c[i], p[i], float(R[i]), taper_start=search.taper_start,
                                     reach=reach)
        car = built[i]
        if not bins:
            return car.capacity >= min_capacity
        index, _ = bin_of(car.norms(geom.V), *car.rho_range, n_bins)
        return int((effective_counts(index, car.weights, n_bins) >= min_bin_count).sum()) \
            >= min_bins

    if min_capacity > 0:
        if ok.size:   # the same capacity in one pass first; holds() decides
            cap, _ = ball_capacities(geom, c[ok], reach * R[ok], taper_start=search.taper_start)
            ok = ok[cap >= min_capacity * (1.0 - 1e-6)]
        ok = np.asarray([i for i in ok if holds(i, False)], dtype=np.int64)
    if ok.size == 0:
        return ok
    if progress:
        progress(f"restarting {ok.size} candidates")
    st = pair_stability(geom, c[ok], p[ok], R[ok], search)
    ok = ok[st >= min_stability]
    if min_search_stability > 0 and ok.size:
        say = None if progress is None else (
            lambda stage, m=ok.size: progress(f"searching again for {m} candidates, {stage}"))
        ok = ok[search_stability(geom, c[ok], R[ok], search, min_vertices=min_capacity,
                                 progress=say, found=searched) >= min_search_stability]
    if min_bins > 0:
        # after the restarts: their draws follow the candidates' order (pair_stability)
        ok = np.asarray([i for i in ok if holds(i, True)], dtype=np.int64)
    key = -R[ok] if order == "largest" else R[ok]
    cand = ok[np.argsort(key, kind="stable")]
    dist = np.linalg.norm(c[cand][:, None] - c[cand][None], axis=2)
    conflict = dist <= separation * np.minimum(R[cand][:, None], R[cand][None])
    np.fill_diagonal(conflict, False)
    return cand[most_separated(conflict)]


def readable_floor(n_readings: int, n_bits: int, false_positive_rate: float,
                   spare: int = 2) -> int:
    """The fewest readable bins a carrier worth marking has: read whole and every bit right, it
    must be detected alone among ``n_readings`` readings (Šidák at ``false_positive_rate``: a
    p-value of 2^-b below rate / readings), with ``spare`` bits to lose. Measured on the shared
    meshes (reach-2 carriers read over twice their pair radius): carriers with 26–32 of 64 bins
    readable among ~500 readings were chosen, marked, and never verified."""
    need = int(np.ceil(np.log2(max(n_readings, 1) / false_positive_rate))) + spare
    return min(need, n_bits)


def most_separated(conflict: np.ndarray, budget: int = 20000) -> np.ndarray:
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
