"""Embed, extract and detect: Cho's histogram mark in every salient-point region (the paper's §II.B).

Pipeline (the same on both sides, so extraction is blind):

1. salient points (ADF maxima, :mod:`meshmark.saliency`) → geodesic Voronoi regions
   (:mod:`meshmark.regions`); for ``method="global"`` (Cho et al. 2007) one region, the whole mesh;
2. in every region: vertex norms ρ from the region centre, N bins over the range, and one payload bit per
   bin (:mod:`meshmark.histogram`, eq. 7–13); the payload is scrambled and permuted by the key
   (:mod:`meshmark.payload`);
3. vertices move only radially from the centre, ``v' = c + (v − c)·ρ'/ρ``; faces, order and attributes
   are untouched.

Choices the paper leaves open, and why
---------------------------------------
The hard part is that the extractor must find, on the marked (and perhaps attacked) mesh, the same
regions, centres and norm ranges the embedder used, to a fraction of a bin width (a region's radius
/ 64), while the embedding itself moves vertices by about a bin width. Every choice below serves that.

* **Geometry on a smoothed copy** (``analysis_smoothing``): salient points, Voronoi cells and weights
  are computed after one implicit heat step (:func:`analysis_positions`), which hardly sees the
  embedding's ripples; the bins are read on the real positions.
* **Region centre: a weighted centroid** (``centre="centroid"``). The salient vertex would not move
  under embedding, but re-detection can pick a neighbouring vertex, moving every norm by up to an edge
  (several bins). Weights = vertex area on the smoothed copy × a taper that fades to 0 towards the
  Voronoi boundary (:func:`_boundary_taper`, Euclidean gaps to continuous ADF *anchors*, see
  :func:`_anchors`), so vertices that change region carry no weight. Measured on the bunny: an
  unweighted cell centroid moved up to one bin width after embedding alone; the tapered one ≤ 0.2.
* **Bin statistics weighted by area** (``weighting="area"``): a statistic of the surface rather than of
  its sampling. Measured in a development run (α = 0.1, ad-hoc script) after 30 % simplification, Cho's
  global method: 0.06/0.28/0.0 correlation with vertex counts, 1.0/0.84/0.85 with area
  (bunny/spot/elephant).
* **ρ range: tail means** (``range_quantiles=(0.02, 0.9)``): ρ_min, ρ_max are the weighted means of the
  lowest 2 % and highest 10 % of the weight mass, continuous in the weights where the min/max jump; the
  top 10 % is mostly the tapered band, whose bins would be too sparse anyway.
* **Fixed point inside the embedding**: moving vertices moves the centroid and the range, so
  :func:`_mark` iterates ``(c, range) = measure(mark(V0; c, range))`` to convergence.
* **Closed loop**: after marking, the extractor runs on the marked mesh; bins that read wrong or weakly
  are pushed harder (up to ``max_boost``·α), and the original is marked again with the geometry found
  on the marked mesh (for ``follow_passes`` passes, then held), up to ``embed_passes``; the best pass
  is kept. ``python benchmarks/bench_roundtrip.py`` (15 random payloads on the three paper meshes):
  90/90 regions read every bit; the payload of ``bench_watermark.py`` left 2 wrong bins on the
  elephant, so this is not a guarantee. :class:`EmbedReport` says, region by region, what the marked
  mesh reads back.
* **Blind resynchronisation** at extraction (:func:`meshmark.histogram.synchronise_centre`,
  :func:`meshmark.histogram.synchronise`): the centre and the range ends are searched for the largest
  payload-blind mark energy, moving only for a clear gain.
* **Alternative partitions** at extraction (``alternative_counts``): a crop removes salient points and
  promotes others, so the regions of the top n points for n = 2…8 are read too; detection corrects for
  every region read.
* **Regions too small** for ``n_bits × min_bin_count`` effective vertices are not marked (and
  reported); a mesh with no usable region is an error. Small meshes get fewer regions.
* Every region carries the whole payload; detection takes the best region (eq. 15, exact null
  distribution, Šidák over the regions read, see :mod:`meshmark.payload`) and the consensus is a soft
  majority vote of the detected regions' bin margins.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from meshmark.carriers import (
    analysis_surface,
    choose_carriers,
    find_pairs,
    geometry,
    local_carrier,
    tail_mean,
)
from meshmark.detection import read_local, same_carrier, search_for
from meshmark.embedding import CarrierSpec, embed_local
from meshmark.errors import MeshmarkError
from meshmark.histogram import BinReading, embed_bits, read_bits, synchronise, synchronise_centre
from meshmark.mesh import check_arrays
from meshmark.params import Params
from meshmark.payload import (
    correlation,
    familywise,
    key_schedule,
    null_tail_probability,
    scramble,
    threshold,
    to_hex,
    unscramble,
)
from meshmark.regions import voronoi_regions
from meshmark.saliency import DEFAULT_N_POINTS, salient_points
from meshmark.spectral import cotan_stiffness, lumped_mass

Progress = Callable[[str], None] | None


# --- the geometry both sides agree on --------------------------------------------------------------


@dataclass(frozen=True)
class Region:
    """One carrier of the payload: its vertices, their weights, seed, centre and norm range."""

    id: int
    seed_vertex: int          # −1 for the global method
    vertices: np.ndarray      # (r,) vertex indices
    weights: np.ndarray       # (r,) weight of each vertex in the centre and the bin statistics
    centre: np.ndarray        # (3,)
    rho_range: tuple[float, float]

    @property
    def capacity(self) -> float:
        """Effective number of vertices, Kish's (Σw)²/Σw² (the count for equal weights)."""
        w = self.weights
        return float(w.sum() ** 2 / (w * w).sum()) if w.size and (w * w).sum() > 0 else 0.0


def _base_weights(S, F, params: Params) -> np.ndarray:
    """Per-vertex weight of the bin statistics: 1 (Cho's count) or the vertex's lumped area (eq. 2)
    on the analysis positions S, divided by the mean area (scale-free). Area makes a bin's mean a
    statistic of the surface rather than of its sampling, which is what survives re-meshing; taken
    on S, it does not see the embedding's own ripples."""
    if params.weighting == "count":
        return np.ones(len(S))
    a = np.asarray(lumped_mass(S, F).diagonal(), dtype=np.float64)
    return a / a[a > 0].mean()


def analysis_positions(V, F, params: Params = Params()) -> np.ndarray:
    """The positions the region geometry is computed on: one implicit heat-flow step.

    ``(D − t·Q) S = D V`` with Q, D of eq. 2–3 and ``t = (s·√area)²``, s = ``params.analysis_smoothing``.
    Embedding adds radial ripples at the scale of a bin width (about one edge); seen through them,
    Fast Marching distances, Voronoi boundaries and ADF maxima all shift a little, and a region whose
    membership changes reads wrong bits. The smoothed surface hardly sees the ripples (nor 0.1 % noise),
    so the salient points, regions and weights found on it are the same before and after embedding.
    The bins themselves are always read on the real positions. ``s = 0`` returns V unchanged.
    """
    if params.analysis_smoothing <= 0:
        return V
    from scipy.sparse.linalg import factorized

    Q = cotan_stiffness(V, F)
    D = lumped_mass(V, F)
    area = float(D.diagonal().sum())
    t = (params.analysis_smoothing**2) * area
    d = D.diagonal()
    # Unreferenced vertices have no mass and no stiffness: keep them fixed (identity rows).
    free = d > 0
    A = (D - t * Q + sp.diags(np.where(free, 0.0, 1.0))).tocsc()
    solve = factorized(A)
    rhs = V * np.where(free, d, 1.0)[:, None]
    return np.column_stack([solve(rhs[:, j]) for j in range(3)])


def _anchors(S, points, area: float, params: Params) -> np.ndarray:
    """A continuous stand-in for each salient vertex: the ADF-weighted centroid of its near-maximal
    neighbourhood.

    The ADF maximum can hop to a neighbouring vertex when the mesh is perturbed slightly (seen after
    embedding alone), and every distance to the seed hops with it. The anchor
    ``Σ w_v S_v / Σ w_v`` over the vertices within ``anchor_radius·√area`` of the seed, with
    ``w_v = max(0, f_v − (f_max − Δ))²`` and Δ 5 % of the ADF spread in that ball, moves continuously
    instead: two near-equal maxima both carry weight whichever one wins.
    """
    from scipy.spatial import cKDTree

    out = points.positions.copy()
    r = params.anchor_radius * np.sqrt(area)
    if r <= 0:
        return out
    tree = cKDTree(S)
    f = points.field
    for i, seed in enumerate(points.indices):
        ball = np.asarray(tree.query_ball_point(S[seed], r), dtype=np.int64)
        fb = f[ball]
        top = fb.max()
        delta = 0.05 * (top - fb.min())
        w = np.maximum(0.0, fb - (top - delta)) ** 2
        if w.sum() > 0:
            out[i] = (S[ball] * w[:, None]).sum(0) / w.sum()
    return out


def _boundary_taper(S, regions, anchors, params: Params) -> np.ndarray:
    """Per-vertex weight in [0, 1] that fades to 0 towards the region boundary.

    ``clip((e2 − e_own) / h, 0, 1)``: e_own is the Euclidean distance to the vertex's own seed, e2 the
    smallest to any other seed, h = ``boundary_taper`` × the region's mean e_own. A vertex that can
    change region under a small perturbation has e2 ≈ e_own and weighs ~0 on both sides, so the centre
    and the bin statistics do not jump when the boundary moves. Euclidean rather than geodesic gaps:
    they change only by the vertices' own displacement, while Fast Marching distances (and so the
    geodesic gap) also change with the numerical error of the march on the perturbed triangles —
    measured on the bunny, geodesic-gap weights moved by up to 0.17 after embedding alone and the
    centroid by up to a bin width. Vertices Euclidean-nearer another seed than their own (possible on
    curved shapes) weigh 0.
    """
    n, seeds = len(S), regions.seeds
    if len(seeds) < 2 or params.boundary_taper <= 0:
        return np.ones(n)
    e = np.linalg.norm(S[:, None, :] - anchors[None, :, :], axis=2)  # (n, p)
    label = np.maximum(regions.label, 0)
    own = e[np.arange(n), label]
    e[np.arange(n), label] = np.inf
    gap = e.min(axis=1) - own
    mean_own = np.bincount(label, weights=own, minlength=len(seeds)) / np.maximum(
        np.bincount(label, minlength=len(seeds)), 1)
    h = params.boundary_taper * mean_own[label]
    taper = np.clip(gap / np.where(h > 0, h, 1.0), 0.0, 1.0)
    return np.where(regions.label >= 0, taper, 0.0)


def _centroid(P, w):
    total = w.sum()
    return (P * w[:, None]).sum(0) / total if total > 0 else P.mean(0)


def _norm_range(P, w, centre, params: Params) -> tuple[float, float]:
    """ρ_min, ρ_max of eq. 7–8.

    ρ_min is the smallest norm of a vertex of positive weight (the paper's min; near the region
    centre all weights are 1, so it is stable, and ρ̃ = 0 is a fixed point of the in-bin map).
    ρ_max is the weighted mean of the top ``1 − range_quantiles[1]`` of the weight mass — the paper's
    max when that fraction is 0. The max sits on the region boundary, where vertices come and go; the
    tail mean moves continuously instead.
    """
    rho = np.linalg.norm(P - centre, axis=1)
    lo_q, hi_q = params.range_quantiles
    pos = w > 0
    rho, w = rho[pos], w[pos]
    a = float(rho.min()) if lo_q <= 0 else tail_mean(rho, w, lo_q, upper=False)
    b = float(rho.max()) if hi_q >= 1 else tail_mean(rho, w, 1.0 - hi_q, upper=True)
    return a, b


def _centre_and_range(V, idx, w, seed, params: Params):
    centre = V[seed].copy() if params.centre == "seed" and seed >= 0 else _centroid(V[idx], w)
    return centre, _norm_range(V[idx], w, centre, params)


def _n_regions(n_vertices: int, params: Params) -> int:
    if params.n_regions is not None:
        return params.n_regions
    # Small meshes get fewer, larger regions: each should hold ~3× the vertices a full payload
    # needs, or its bins are too sparse to carry bits.
    return int(np.clip(n_vertices // (3 * _capacity(params)), 1, DEFAULT_N_POINTS))


def _partition(V, F, S, points, base, params: Params) -> tuple[Region, ...]:
    """Regions of the geodesic Voronoi diagram of ``points`` (found on S), measured on V."""
    regions = voronoi_regions(S, F, points.indices)
    area = float(lumped_mass(S, F).diagonal().sum())
    anchors = _anchors(S, points, area, params)
    taper = _boundary_taper(S, regions, anchors, params)
    return _measure(V, list(regions.vertices), [int(x) for x in regions.seeds], base, taper, params,
                    anchors=anchors)


def _measure(V, groups, seeds, base, taper, params: Params, anchors=None) -> tuple[Region, ...]:
    out = []
    for i, (idx, seed) in enumerate(zip(groups, seeds, strict=True)):
        idx = np.asarray(idx, dtype=np.int64)
        w = base[idx] * taper[idx]
        if idx.size < 2 or not w.sum() > 0:
            continue
        if params.centre == "anchor" and anchors is not None:
            centre = anchors[i].copy()
            rng = _norm_range(V[idx], w, centre, params)
        else:
            centre, rng = _centre_and_range(V, idx, w, seed, params)
        if rng[1] <= rng[0]:
            continue
        out.append(Region(id=i, seed_vertex=seed, vertices=idx, weights=w, centre=centre,
                          rho_range=rng))
    return tuple(out)


def _prefix(points, n: int):
    return replace(points, indices=points.indices[:n], adf=points.adf[:n],
                   positions=points.positions[:n], persistence=points.persistence[:n])


def analyse_partitions(V, F, params: Params = Params(), *, counts=None,
                       progress: Progress = None) -> list[tuple[Region, ...]]:
    """The regions of a mesh for several numbers of salient points (one eigen-solve).

    The first partition uses the default count (:func:`analyse`); the others the top ``n`` points
    for each ``n`` in ``counts``. Salient points are selected greedily by persistence, so the top
    ``n`` of a larger selection are the selection of ``n``.
    """
    V, F = check_arrays(V, F)
    referenced = np.unique(F)
    if params.method == "global":
        base = _base_weights(V, F, params)
        return [_measure(V, [referenced], [-1], base, np.ones(len(V)), params)]
    S = analysis_positions(V, F, params)
    base = _base_weights(S, F, params)
    n0 = _n_regions(referenced.size, params)
    counts = [n for n in (counts or []) if n != n0]
    if progress:
        progress("salient points")
    kwargs = dict(params.saliency)
    kwargs["n_points"] = max([n0, *counts])
    points = salient_points(S, F, **kwargs)
    if progress:
        progress("geodesic regions")
    parts = [_partition(V, F, S, _prefix(points, n0), base, params)]
    for n in counts:
        if n <= len(points.indices):
            parts.append(_partition(V, F, S, _prefix(points, n), base, params))
    return parts


def analyse(V, F, params: Params = Params(), *, progress: Progress = None) -> tuple[Region, ...]:
    """The regions, weights, centres and norm ranges of a mesh — what embedding and extraction share.

    Parameters
    ----------
    V : (n, 3) float — vertex positions.
    F : (m, 3) int — triangles.
    params : Params — method and detector settings.

    Returns
    -------
    tuple of Region — in seed order (the detector's order), ids 0, 1, …
    """
    return analyse_partitions(V, F, params, progress=progress)[0]


def _capacity(params: Params) -> int:
    return params.n_bits * params.min_bin_count


def _read_region(V, region: Region, params: Params) -> tuple[BinReading, Region]:
    """Read a region's bins after synchronising its norm range; returns the reading and the region
    with the range actually used."""
    P = V[region.vertices]
    common = dict(weights=region.weights, min_count=params.min_bin_count, variant=params.variant,
                  strength=params.strength)
    centre, rng = region.centre, region.rho_range
    for _ in range(params.sync_rounds):  # alternate: centre, then range
        centre = synchronise_centre(P, centre, params.n_bits, rng, search=params.sync_centre,
                                    **common)
        rho = np.linalg.norm(P - centre, axis=1)
        rng = synchronise(rho, params.n_bits, rng, search=params.sync_search, **common)
    region = replace(region, centre=centre, rho_range=rng)
    return read_bits(rho, params.n_bits, rho_range=rng, **common), region


def _mark_region(P, region: Region, bin_bits, centre, rng, strength, params: Params):
    """Marked positions of one region's vertices P, norms taken from ``centre`` (eq. 7–12).

    Bins are marked down to 60 % of the effective count at which they are read, so that a bin whose
    count drifts over the reading threshold is never read unmarked.
    """
    d = P - centre
    rho = np.linalg.norm(d, axis=1)
    rho_new, _ = embed_bits(
        rho, bin_bits, strength, rho_range=rng, weights=region.weights,
        min_count=0.6 * params.min_bin_count, variant=params.variant,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(rho > 0, rho_new / rho, 1.0)
    return centre + d * scale[:, None]


def _mark(V0, regions, bin_bits, params: Params, boost=None) -> np.ndarray:
    """Mark the original positions V0 region by region with the given geometry.

    Moving vertices radially moves the region's centroid and its norm quantiles, which the extractor
    measures on the marked mesh. So the embedding solves the fixed point
    ``(c, range) = measure(mark(V0; c, range))`` by iteration: a few steps, since the map is
    continuous (ρ̃ = 0 and 1 are fixed points of the in-bin power map) and its shift is far below a
    bin width. The extractor, measuring the marked region, then finds the centre and range used.
    """
    V = V0.copy()
    for region in regions:
        if region.capacity < _capacity(params):
            continue
        P = V0[region.vertices]
        centre, rng = region.centre, region.rho_range
        strength = params.strength * (boost.get(V0[region.seed_vertex] if region.seed_vertex >= 0
                                                 else None) if boost else 1.0)
        for _ in range(30):
            Q = _mark_region(P, region, bin_bits, centre, rng, strength, params)
            held = params.centre in ("seed", "anchor") and region.seed_vertex >= 0
            new_centre = centre if held else _centroid(Q, region.weights)
            new_rng = _norm_range(Q, region.weights, new_centre, params)
            step = max(np.linalg.norm(new_centre - centre), abs(new_rng[0] - rng[0]),
                       abs(new_rng[1] - rng[1]))
            converged = step <= 1e-5 * (rng[1] - rng[0])
            centre, rng = new_centre, new_rng
            if converged:
                break
        V[region.vertices] = Q
    return V


class _Boosts:
    """Per-bin strength multipliers of each region, found again by the position of its seed: a seed
    may hop to a neighbouring vertex between passes, and regions are numbered in ADF order, which
    near-equal maxima can swap."""

    def __init__(self, radius: float, n_bits: int):
        self.radius, self.n_bits = radius, n_bits
        self.keys: list = []
        self.values: list[np.ndarray] = []

    def __bool__(self) -> bool:
        return bool(self.values)

    def get(self, position) -> np.ndarray:
        for key, value in zip(self.keys, self.values, strict=True):
            if (key is None and position is None) or (
                    key is not None and position is not None
                    and np.linalg.norm(key - position) <= self.radius):
                return value
        self.keys.append(position)
        self.values.append(np.ones(self.n_bits))
        return self.values[-1]


# --- embedding -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RegionReport:
    id: int
    seed_vertex: int
    n_vertices: int
    marked: bool
    bits_read_back: int       # bins of the final marked mesh that read their embedded bit
    erasures: int             # bins too sparse to carry a bit (neither read nor counted as errors)
    errors: int               # bins read, but not as embedded
    kind: str = "region"      # "region" (salient / global methods) or "local"
    centre: tuple | None = None   # local carriers: the mean-shift centre and radius
    radius: float | None = None


@dataclass(frozen=True)
class EmbedReport:
    """What embedding did, and what the marked mesh reads back (the extractor run on it)."""

    method: str
    n_bits: int
    strength: float
    payload: str              # hex
    passes: int
    regions: tuple[RegionReport, ...]
    max_displacement: float
    bbox_diagonal: float

    @property
    def n_regions(self) -> int:
        return len(self.regions)

    @property
    def n_marked_regions(self) -> int:
        return sum(r.marked for r in self.regions)

    @property
    def all_bits_read_back(self) -> bool:
        return all(r.errors == 0 for r in self.regions if r.marked)

    def to_dict(self) -> dict:
        return {
            "method": self.method, "n_bits": self.n_bits, "strength": self.strength,
            "payload": self.payload, "passes": self.passes, "n_regions": self.n_regions,
            "n_marked_regions": self.n_marked_regions,
            "all_bits_read_back": self.all_bits_read_back,
            "max_displacement": self.max_displacement,
            "max_displacement_relative": self.max_displacement / self.bbox_diagonal,
            "bbox_diagonal": self.bbox_diagonal,
            "regions": [r.__dict__.copy() for r in self.regions],
        }


def _bits_array(payload, params: Params) -> np.ndarray:
    bits = np.asarray(payload, dtype=np.int64).ravel()
    if bits.size != params.n_bits or not np.all((bits == 0) | (bits == 1)):
        raise MeshmarkError(f"payload must be {params.n_bits} bits of 0/1, got {bits.size} values")
    if bits.min() == bits.max():
        # eq. 15 has zero variance for a constant payload: it could never be detected.
        raise MeshmarkError("payload has all bits equal: the correlation of eq. 15 cannot detect it; "
                            "choose a payload with both 0s and 1s")
    return bits.astype(np.int8)


def embed_arrays(V, F, payload, *, key: str | None = None, params: Params = Params(),
                 progress: Progress = None) -> tuple[np.ndarray, EmbedReport]:
    """Watermark vertex positions (the paper's embedding, §II.B.3).

    Parameters
    ----------
    V : (n, 3) float — original positions (not modified).
    F : (m, 3) int — triangles.
    payload : (N,) bits — ``params.n_bits`` of them (see :func:`meshmark.payload.parse_hex`).
    key : str, optional — secret key; None is the paper's plain method.
    params : Params

    Returns
    -------
    V_marked : (n, 3) float64 — only positions of marked regions change.
    report : EmbedReport
    """
    V0, F = check_arrays(V, F)
    bits = _bits_array(payload, params)
    bin_bits = scramble(bits, key)
    if params.method == "local":
        return _embed_local(V0, F, bits, bin_bits, key, params, progress)
    regions = analyse(V0, F, params, progress=progress)
    if not any(r.capacity >= _capacity(params) for r in regions):
        biggest = max((r.vertices.size for r in regions), default=0)
        raise MeshmarkError(
            f"mesh too small to hold {params.n_bits} bits: its largest region has {biggest} vertices, "
            f"a region needs at least {_capacity(params)} ({params.min_bin_count} per bin)"
        )
    boost = _Boosts(radius=0.05 * float(np.linalg.norm(V0.max(0) - V0.min(0))), n_bits=params.n_bits)
    best = None  # (errors, passes, marked, found, readings): the pass to keep
    for passes in range(1, params.embed_passes + 1):
        if progress:
            progress(f"embedding (pass {passes})")
        marked = _mark(V0, regions, bin_bits, params, boost)
        if progress:
            progress(f"verifying (pass {passes})")
        found = analyse(marked, F, params, progress=None)
        readings, found = _read_all(marked, F, found, params)
        errors = 0
        for reg, r in zip(found, readings, strict=True):
            if reg.capacity < _capacity(params):
                continue
            # Bins read wrong, or right by less than 0.7 of the target margin, get a stronger push
            # next pass (informed embedding): the geometry found on the marked mesh differs a little
            # from the geometry used, and the margin absorbs it.
            wrong = ~r.erased & (r.bits != bin_bits)
            weak = ~r.erased & (np.abs(r.margin) < 0.7)
            errors += int(wrong.sum())
            b = boost.get(V0[reg.seed_vertex] if reg.seed_vertex >= 0 else None)
            b[wrong | weak] = np.minimum(b[wrong | weak] * 1.5, params.max_boost)
        if best is None or errors < best[0]:
            best = (errors, passes, marked, found, readings)
        if errors == 0 and len(found) == len(regions):
            break
        # Follow the geometry the extractor finds for a few passes, then hold it and only push the
        # failing bins harder: chasing the geometry forever can cycle (seed hops, sync decisions).
        if passes <= params.follow_passes:
            regions = found
    # Keep the best pass (a seed that hops between two near-equal ADF maxima can make the last one
    # worse than an earlier one); report what extraction sees on it.
    _, passes, marked, found, readings = best
    # Report from what extraction sees on the final marked mesh.
    reports = []
    for reg, r in zip(found, readings, strict=True):
        ok = ~r.erased & (r.bits == bin_bits)
        reports.append(RegionReport(
            id=reg.id, seed_vertex=reg.seed_vertex, n_vertices=int(reg.vertices.size),
            marked=bool(reg.capacity >= _capacity(params)),
            bits_read_back=int(ok.sum()), erasures=r.n_erasures,
            errors=int((~r.erased & (r.bits != bin_bits)).sum()),
        ))
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=passes, regions=tuple(reports),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
    )
    return marked, report


def _read_all(V, F, regions, params: Params) -> tuple[list[BinReading], tuple[Region, ...]]:
    """Readings of all regions, and the regions with their synchronised ranges."""
    pairs = [_read_region(V, reg, params) for reg in regions]
    return [p[0] for p in pairs], tuple(p[1] for p in pairs)


# --- extraction and detection ------------------------------------------------------------------------


@dataclass(frozen=True)
class RegionBits:
    """The payload as read from one region, in payload order (key undone)."""

    id: int
    seed_vertex: int
    n_vertices: int
    bits: np.ndarray          # (N,) int8
    erased: np.ndarray        # (N,) bool
    margin: np.ndarray        # (N,) float, signed: >0 reads 1, ±1 at the embedding target
    partition: int = 0        # 0: the default salient points; k > 0: an alternative count
    kind: str = "region"      # "region" or "local"
    centre: tuple | None = None
    radius: float | None = None

    @property
    def erasures(self) -> int:
        return int(self.erased.sum())


@dataclass(frozen=True)
class Extraction:
    method: str
    n_bits: int
    regions: tuple[RegionBits, ...]
    consensus: np.ndarray     # (N,) int8, soft majority vote over regions
    consensus_erased: np.ndarray  # (N,) bool: no region could read this bit (reported as 0)

    @property
    def consensus_hex(self) -> str:
        return to_hex(self.consensus)

    def to_dict(self) -> dict:
        return {
            "method": self.method, "n_bits": self.n_bits, "consensus": self.consensus_hex,
            "consensus_erasures": int(self.consensus_erased.sum()),
            "n_regions": len(self.regions),
            "regions": [
                {"id": r.id, "seed_vertex": r.seed_vertex, "n_vertices": r.n_vertices,
                 "bits": to_hex(r.bits), "erasures": r.erasures, "partition": r.partition,
                 "kind": r.kind}
                for r in self.regions
            ],
        }


def _same_region(a: Region, b: Region) -> bool:
    return a.seed_vertex == b.seed_vertex and np.array_equal(a.vertices, b.vertices)


def extract_arrays(V, F, *, key: str | None = None, params: Params = Params(),
                   progress: Progress = None) -> Extraction:
    """Blind extraction (eq. 13) from every region of a suspect mesh.

    Besides the regions of the default number of salient points (``partition == 0``), the regions of
    the top n points for every n in ``params.alternative_counts`` are read too, when they differ: a
    crop removes some salient points and can promote others, which changes the Voronoi cells of the
    survivors; one of the alternative partitions often restores them. Detection corrects for every
    region read. The consensus is voted by the default partition only.
    """
    V, F = check_arrays(V, F)
    if params.method == "local":
        return _extract_local(V, F, key, params, progress)
    parts = analyse_partitions(V, F, params, counts=list(params.alternative_counts),
                               progress=progress)
    if progress:
        progress("reading bins")
    _, perm = key_schedule(key, params.n_bits)
    out: list[RegionBits] = []
    kept: list[Region] = []
    votes = np.zeros(params.n_bits)
    seen = np.zeros(params.n_bits, dtype=bool)
    for part, regions in enumerate(parts):
        regions = [r for r in regions if not any(_same_region(r, k) for k in kept)]
        kept += regions
        readings, regions = _read_all(V, F, regions, params)
        for reg, r in zip(regions, readings, strict=True):
            bits = unscramble(r.bits, key)
            erased = r.erased[perm]
            margin = unscramble(r.margin, key, signed=True)
            bits = np.where(erased, 0, bits).astype(np.int8)
            if part == 0:
                votes += np.where(erased, 0.0, np.clip(margin, -1.0, 1.0))
                seen |= ~erased
            out.append(RegionBits(id=len(out), seed_vertex=reg.seed_vertex,
                                  n_vertices=int(reg.vertices.size), bits=bits, erased=erased,
                                  margin=margin, partition=part))
    return Extraction(method=params.method, n_bits=params.n_bits, regions=tuple(out),
                      consensus=(votes > 0).astype(np.int8), consensus_erased=~seen)


@dataclass(frozen=True)
class RegionDetection:
    id: int
    seed_vertex: int
    n_vertices: int
    bits: str
    erasures: int
    correlation: float
    p_value: float            # P(an unmarked region scores at least this), this region alone
    detected: bool
    partition: int = 0
    kind: str = "region"


@dataclass(frozen=True)
class Detection:
    detected: bool
    max_correlation: float
    n_detected_regions: int
    n_regions: int
    threshold: float
    false_positive_probability: float
    consensus: str
    regions: tuple[RegionDetection, ...]

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in (
            "detected", "max_correlation", "n_detected_regions", "n_regions", "threshold",
            "false_positive_probability", "consensus")}
        d["regions"] = [r.__dict__.copy() for r in self.regions]
        return d


def detect_from(extraction: Extraction, payload, params: Params = Params()) -> Detection:
    """Decide whether an extraction carries ``payload`` (eq. 15 with a stated false-positive rate).

    A region is detected when, corrected for the number of regions read, the chance that an unmarked
    mesh has any region correlating as well is at most ``params.false_positive_rate``.
    """
    bits = _bits_array(payload, params)
    n_regions = max(len(extraction.regions), 1)
    out, best_p = [], 1.0
    for r in extraction.regions:
        keep = ~r.erased
        n1 = int(bits[keep].sum())
        n0 = int(keep.sum()) - n1
        corr = correlation(bits[keep], r.bits[keep]) if keep.any() else 0.0
        # Exact tail under either randomness: read bits fair coins (the payload given), or payload
        # bits fair coins (the read bits given). The second matters without a key: an unmarked
        # region can read very unbalanced bits (say 60 ones), against which a random payload
        # correlates far more often than fair reads would. The larger p-value is used.
        m1 = int(r.bits[keep].sum())
        p = max(null_tail_probability(corr, n1, n0),
                null_tail_probability(corr, m1, int(keep.sum()) - m1)) if keep.any() else 1.0
        best_p = min(best_p, p)
        out.append(RegionDetection(
            id=r.id, seed_vertex=r.seed_vertex, n_vertices=r.n_vertices, bits=to_hex(r.bits),
            erasures=r.erasures, correlation=corr, p_value=p,
            detected=familywise(p, n_regions) <= params.false_positive_rate, partition=r.partition,
            kind=r.kind,
        ))
    n1 = int(bits.sum())
    tau = threshold(n1, params.n_bits - n1, n_regions, params.false_positive_rate)
    max_corr = max((r.correlation for r in out), default=0.0)
    fpp = familywise(best_p, n_regions)
    # Regions of different partitions can share a seed (the same place on the mesh): count places.
    # Local carriers have no seed: each detected one is a place of its own.
    n_det = len({r.seed_vertex if r.kind != "local" else ("local", r.id)
                 for r in out if r.detected})
    consensus = extraction.consensus.copy()
    hits = [r for r, d in zip(extraction.regions, out, strict=True) if d.detected]
    if hits:  # vote among the regions that carry the mark, where there are such
        votes = sum(np.where(r.erased, 0.0, np.clip(r.margin, -1.0, 1.0)) for r in hits)
        read = np.any([~r.erased for r in hits], axis=0)
        consensus = np.where(read, votes > 0, consensus).astype(np.int8)
    return Detection(
        detected=n_det > 0, max_correlation=float(max_corr), n_detected_regions=n_det,
        n_regions=len(out), threshold=tau, false_positive_probability=fpp,
        consensus=to_hex(consensus), regions=tuple(out),
    )


def detect_arrays(V, F, payload, *, key: str | None = None, params: Params = Params(),
                  progress: Progress = None) -> Detection:
    return detect_from(extract_arrays(V, F, key=key, params=params, progress=progress), payload,
                       params)


# --- local carriers (method "local") ---------------------------------------------------------------


def _embed_local(V0, F, bits, bin_bits, key, params: Params, progress: Progress):
    """Choose local carriers, embed them jointly, and verify with the blind extractor itself: a
    carrier is reported marked only when the extractor finds it on the marked mesh, reads no bin
    wrong, and detects the payload in it alone (the correction over all readings included)."""
    geom = geometry(analysis_surface(V0, F, params.local_smoothing), F)
    search = search_for(params.local_band)
    if progress:
        progress("finding local carriers")
    c, p, R = find_pairs(geom, search)
    need = _capacity(params)
    lo, hi = params.local_band
    # Small meshes get fewer, larger carriers before they fail: when no carrier of the band holds
    # the payload, the larger radii the extractor searches anyway (up to 1.7 × the band's top) are
    # tried — an uncut suspect still has them; a cut one, less often.
    for band in ((lo, hi), (hi, search.radius_max / 1.05)):
        sel = choose_carriers(geom, c, p, R, search, radius_band=band,
                              separation=params.local_separation)
        specs = [CarrierSpec("local", c[i], p[i], float(R[i])) for i in sel]
        # a margin over what the extractor requires (need): the capacity moves with the mark
        specs = [s for s in specs if _local_capacity(geom, s, search) >= 1.1 * need]
        if specs:
            break
    if not specs:
        raise MeshmarkError(
            f"mesh too small or too irregular to hold {params.n_bits} bits in local carriers: no "
            f"stable carrier of radius {lo:g}-{search.radius_max / 1.05:.3g} x the diagonal holds "
            f"{need} vertices ({params.min_bin_count} per bin); try --method global")
    if progress:
        progress(f"embedding {len(specs)} local carriers")
    res = embed_local(V0, F, bin_bits, specs, strength=params.strength,
                      min_count=params.min_bin_count, variant=params.variant,
                      gamma=search.gamma, beta=search.beta, taper_start=search.taper_start,
                      range_quantiles=params.range_quantiles, smoothing=params.local_smoothing)
    marked = res.V
    if progress:
        progress("verifying with the blind extractor")
    found = read_local(marked, F, params.n_bits, search, min_count=params.min_bin_count,
                       variant=params.variant, strength=params.strength,
                       range_quantiles=params.range_quantiles, smoothing=params.local_smoothing,
                       min_capacity=need)
    det = detect_from(local_extraction(found, key, params), bits, params)
    tol = 1e-6 * geom.diagonal
    reports = []
    for i, spec in enumerate(res.specs):
        j = next((j for j, f in enumerate(found) if same_carrier(f.spec, spec, tol)), None)
        hit = found[j] if j is not None else None
        if hit is None:
            reports.append(RegionReport(id=i, seed_vertex=-1, n_vertices=0, marked=False,
                                        bits_read_back=0, erasures=params.n_bits, errors=0,
                                        kind="local", centre=tuple(map(float, spec.centre)),
                                        radius=float(spec.radius)))
            continue
        r = hit.reading
        ok = ~r.erased & (r.bits == bin_bits)
        errors = int((~r.erased & (r.bits != bin_bits)).sum())
        reports.append(RegionReport(
            id=i, seed_vertex=-1, n_vertices=hit.n_vertices,
            marked=errors == 0 and det.regions[j].detected,
            bits_read_back=int(ok.sum()), erasures=r.n_erasures, errors=errors, kind="local",
            centre=tuple(map(float, hit.spec.centre)), radius=float(hit.spec.radius)))
    if not any(rep.marked for rep in reports):
        raise MeshmarkError(
            f"could not mark any local carrier so that the blind extractor finds it ({len(specs)} "
            f"tried); nothing written; try --method global")
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=res.steps, regions=tuple(rep for rep in reports if rep.marked),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
    )
    return marked, report


def _local_capacity(geom, spec, search) -> float:
    car = local_carrier(geom, spec.centre, spec.partner, spec.radius,
                        taper_start=search.taper_start)
    return car.capacity


def _extract_local(V, F, key, params: Params, progress: Progress) -> Extraction:
    if progress:
        progress("finding local carriers")
    found = read_local(V, F, params.n_bits, search_for(params.local_band),
                       min_count=params.min_bin_count, variant=params.variant,
                       strength=params.strength, range_quantiles=params.range_quantiles,
                       smoothing=params.local_smoothing, min_capacity=_capacity(params))
    return local_extraction(found, key, params)


def local_extraction(found, key, params: Params) -> Extraction:
    """The extraction of a list of :class:`meshmark.detection.LocalReading` under ``key``: the
    search does not depend on the key, so many keys can be tried on one search."""
    _, perm = key_schedule(key, params.n_bits)
    out, energy = [], []
    for f in found:
        r = f.reading
        erased = r.erased[perm]
        bits = np.where(erased, 0, unscramble(r.bits, key)).astype(np.int8)
        margin = unscramble(r.margin, key, signed=True)
        out.append(RegionBits(id=len(out), seed_vertex=-1, n_vertices=f.n_vertices, bits=bits,
                              erased=erased, margin=margin, kind="local",
                              centre=tuple(map(float, f.spec.centre)), radius=float(f.spec.radius)))
        # mark energy: the share of read bins at ≥ 0.9 of the target margin. The embedding puts
        # every bin there; unmarked carriers, measured on a 10k-vertex bumpy sphere (32 bits, 850
        # carriers), reach at most 0.86.
        energy.append(float((np.abs(margin[~erased]) >= 0.9).mean()) if (~erased).any() else 0.0)
    # The consensus (payload unknown) is voted by the carriers that read like marked ones — or the
    # single most marked-looking one — not by the hundreds of unmarked ones, whose bins read noise.
    votes = np.zeros(params.n_bits)
    seen = np.zeros(params.n_bits, dtype=bool)
    if out:
        energy = np.asarray(energy)
        voters = np.flatnonzero(energy >= 0.95)
        for i in voters if voters.size else [int(np.argmax(energy))]:
            votes += np.where(out[i].erased, 0.0, np.clip(out[i].margin, -1.0, 1.0))
            seen |= ~out[i].erased
    return Extraction(method=params.method, n_bits=params.n_bits, regions=tuple(out),
                      consensus=(votes > 0).astype(np.int8), consensus_erased=~seen)


# --- Mesh-level API ------------------------------------------------------------------------------


def embed(mesh, payload, *, key: str | None = None, params: Params = Params(),
          progress: Progress = None):
    """Watermark a :class:`meshmark.mesh.Mesh`; returns ``(marked_mesh, EmbedReport)``.

    Only vertex positions change: vertex order, faces and attributes are those of ``mesh``.
    """
    V, report = embed_arrays(mesh.vertices, mesh.faces, payload, key=key, params=params,
                             progress=progress)
    return mesh.with_vertices(V), report


def extract(mesh, *, n_bits: int | None = None, key: str | None = None,
            params: Params = Params(), progress: Progress = None) -> Extraction:
    """Blind extraction from a :class:`meshmark.mesh.Mesh`."""
    if n_bits is not None and n_bits != params.n_bits:
        params = params.replace(n_bits=n_bits)
    return extract_arrays(mesh.vertices, mesh.faces, key=key, params=params, progress=progress)


def detect(mesh, payload, *, key: str | None = None, params: Params = Params(),
           progress: Progress = None) -> Detection:
    """Is ``payload`` in this :class:`meshmark.mesh.Mesh`? (see :func:`detect_from`)."""
    return detect_arrays(mesh.vertices, mesh.faces, payload, key=key, params=params,
                         progress=progress)
