"""The paper's method and Cho's: marking and reading regions, in a closed loop.

Methods ``"salient"`` (the paper) and ``"global"`` (Cho et al. 2007, one region: the whole mesh);
their regions live in :mod:`meshmark.regions`, their bins in :mod:`meshmark.histogram`. The default
method's local carriers are :mod:`meshmark.joint`; :mod:`meshmark.watermark` is the front for all.

Pipeline of the salient method, the paper's §II.B (the same on both sides, so extraction is blind):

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
  distribution, Šidák over the regions read, see :mod:`meshmark.statistics`) and the consensus is a soft
  majority vote of the detected regions' bin margins.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from meshmark.detection import Extraction, RegionBits, detect_from
from meshmark.embedding import (
    EmbedReport,
    RegionReport,
    clip_moves,
    clip_slides,
    move_directions,
    slide_limits,
)
from meshmark.errors import MeshmarkError
from meshmark.histogram import (
    BinReading,
    distinct_per_bin,
    embed_bits,
    read_bits,
    synchronise,
    synchronise_centre,
)
from meshmark.mesh import surface_diagonal
from meshmark.params import Params
from meshmark.payload import key_schedule, to_hex, unscramble
from meshmark.regions import Progress, Region, analyse, analyse_partitions, centroid, norm_range
from meshmark.surface import vertex_areas_normals


def read_region(V, region: Region, params: Params) -> tuple[BinReading, Region]:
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


def _mark_region(P, region: Region, bin_bits, centre, rng, strength, params: Params,
                 normals=None):
    """Marked positions of one region's vertices P, norms taken from ``centre`` (eq. 7–12).

    Bins are marked down to 60 % of the effective count at which they are read, so that a bin whose
    count drifts over the reading threshold is never read unmarked. Each vertex moves radially
    (Cho), or along :func:`meshmark.embedding.move_directions` given the region's ``normals``
    and ``params.tangent_cost`` < 1 — to first order the same norm change.
    """
    d = P - centre
    rho = np.linalg.norm(d, axis=1)
    rho_new, _ = embed_bits(
        rho, bin_bits, strength, rho_range=rng, weights=region.weights,
        min_count=0.6 * params.min_bin_count, variant=params.variant,
    )
    if normals is not None and params.tangent_cost != 1.0:
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(rho[:, None] > 0, d / np.where(rho > 0, rho, 1.0)[:, None], normals)
        return P + (rho_new - rho)[:, None] * move_directions(u, normals, params.tangent_cost)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(rho > 0, rho_new / rho, 1.0)
    return centre + d * scale[:, None]


def _mark(V0, regions, bin_bits, params: Params, boost=None, surface=None) -> np.ndarray:
    """Mark the original positions V0 region by region with the given geometry.

    Moving vertices radially moves the region's centroid and its norm quantiles, which the extractor
    measures on the marked mesh. So the embedding solves the fixed point
    ``(c, range) = measure(mark(V0; c, range))`` by iteration: a few steps, since the map is
    continuous (ρ̃ = 0 and 1 are fixed points of the in-bin power map) and its shift is far below a
    bin width. The extractor, measuring the marked region, then finds the centre and range used.
    ``surface``: V0's vertex normals and slide limits when the moves slide (``tangent_cost`` < 1).
    """
    V = V0.copy()
    normals, slides = surface if surface is not None else (None, None)
    for region in regions:
        if region.capacity < params.min_capacity:
            continue
        P = V0[region.vertices]
        centre, rng = region.centre, region.rho_range
        strength = params.strength * (boost.get(V0[region.seed_vertex] if region.seed_vertex >= 0
                                                 else None) if boost else 1.0)
        for _ in range(30):
            Q = _mark_region(P, region, bin_bits, centre, rng, strength, params,
                             None if normals is None else normals[region.vertices])
            if slides is not None:  # slides that could flip a triangle shortened, as measured
                Q = clip_slides(Q, P, normals[region.vertices], slides[region.vertices])
            held = params.centre in ("seed", "anchor") and region.seed_vertex >= 0
            new_centre = centre if held else centroid(Q, region.weights)
            new_rng = norm_range(Q, region.weights, new_centre, params)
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


def embed_regions(V0, F, bits, bin_bits, key, params: Params,
                  progress: Progress = None, store=None) -> tuple[np.ndarray, EmbedReport]:
    """The salient and global methods' closed-loop embedding (module doc) of the key-scrambled
    ``bin_bits`` (payload ``bits``) on welded, checked arrays; verified by blind detection, on
    the positions as ``store`` (the output file) holds them, if given."""
    regions = analyse(V0, F, params, progress=progress)
    if not any(r.capacity >= params.min_capacity for r in regions):
        biggest = max((r.vertices.size for r in regions), default=0)
        raise MeshmarkError(
            f"mesh too small to hold {params.n_bits} bits: its largest region has {biggest} vertices, "
            f"a region needs at least {params.min_capacity} ({params.min_bin_count} per bin)"
        )
    diag = surface_diagonal(V0, F)
    limit = params.move_limit(diag)
    boost = _Boosts(radius=0.05 * diag, n_bits=params.n_bits)
    # sliding moves: the original's normals and slide limits, once for every pass
    surface = ((vertex_areas_normals(V0, F)[1], slide_limits(V0, F))
               if params.tangent_cost != 1.0 else None)
    best = None  # (errors, passes, marked, found, readings): the pass to keep
    for passes in range(1, params.embed_passes + 1):
        if progress:
            progress(f"embedding (pass {passes})")
        # the distortion bound: clipped moves leave some bins short, which the next pass boosts
        marked = clip_moves(_mark(V0, regions, bin_bits, params, boost, surface), V0, limit)
        if store is not None:
            marked = np.asarray(store(marked), dtype=np.float64)
        if progress:
            progress(f"verifying (pass {passes})")
        found = analyse(marked, F, params, progress=None)
        readings, found = _read_all(marked, F, found, params)
        errors = 0
        for reg, r in zip(found, readings, strict=True):
            if reg.capacity < params.min_capacity:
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
            marked=bool(reg.capacity >= params.min_capacity),
            bits_read_back=int(ok.sum()), erasures=r.n_erasures,
            errors=int((~r.erased & (r.bits != bin_bits)).sum()),
        ))
    # No silent failure: the marked mesh must carry a mark the blind detector finds.
    if progress:
        progress("verifying the mark blind")
    if not detect_from(extract_regions(marked, F, key, params), bits, params).detected:
        raise MeshmarkError(
            f"could not embed a {params.n_bits}-bit mark that blind detection finds on this mesh "
            f"({params.method} method, best of {passes} passes{bound_note(params, marked, V0, limit)})"
            f"{ring_note(V0, F, params) if params.method == 'global' else ''}; nothing written")
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=passes, regions=tuple(reports),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
        max_distortion=params.max_distortion, tangent_cost=params.tangent_cost,
    )
    return marked, report


def bound_note(params: Params, marked, V0, limit) -> str:
    """", within the distortion bound" when the bound was reached (the likely reason a mark
    failed), with the flag that relaxes it; else ""."""
    if limit is None or np.linalg.norm(marked - V0, axis=1).max() < 0.99 * limit:
        return ""
    return (f", within the distortion bound of {100 * params.max_distortion:g} % of the diagonal; "
            "a larger --max-distortion may carry it")


def whole_norms_per_bin(V, F, params: Params) -> np.ndarray | None:
    """The distinct vertex norms in each bin of the whole-mesh carrier
    (:func:`meshmark.histogram.distinct_per_bin`); None when its norms have no spread (every
    vertex at one distance from the centre, as on a sphere)."""
    whole = analyse(V, F, params.replace(method="global", strength=params.strength))
    lo, hi = whole[0].rho_range if whole else (0.0, 0.0)
    if not hi - lo > 1e-6 * hi:
        return None
    reg = whole[0]
    rho = np.linalg.norm(np.asarray(V, dtype=np.float64)[reg.vertices] - reg.centre, axis=1)
    return distinct_per_bin(rho, params.n_bits, reg.rho_range)


def ring_note(V, F, params: Params) -> str:
    """Why the whole-mesh carrier may hold no mark, when the cause is the tessellation: "; …" when
    at least half of its bins hold at most two distinct vertex norms
    (:func:`whole_norms_per_bin`), or it has no spread at all; else ""."""
    per_bin = whole_norms_per_bin(V, F, params)
    if per_bin is None:
        return ("; every vertex lies at the same distance from the centre (a sphere's "
                "tessellation): the norm histogram has nothing to write into")
    if (per_bin <= 2).sum() < params.n_bits / 2:
        return ""
    return (f"; its vertices lie on few distinct distances from the centre ({int((per_bin == 0).sum())}"
            f" of the {params.n_bits} bins empty, {int(((per_bin > 0) & (per_bin <= 2)).sum())} "
            "holding one or two), as the rings of a lathed, extruded or primitive tessellation do; "
            "an irregular re-meshing of it can be marked")


def _read_all(V, F, regions, params: Params) -> tuple[list[BinReading], tuple[Region, ...]]:
    """Readings of all regions, and the regions with their synchronised ranges."""
    pairs = [read_region(V, reg, params) for reg in regions]
    return [p[0] for p in pairs], tuple(p[1] for p in pairs)


def _same_region(a: Region, b: Region) -> bool:
    return a.seed_vertex == b.seed_vertex and np.array_equal(a.vertices, b.vertices)


def extract_regions(V, F, key, params: Params, progress: Progress = None,
                    parts=None) -> Extraction:
    """The salient and global methods' extraction (:func:`extract_arrays`), on checked arrays.
    ``parts``: the partitions :func:`meshmark.regions.analyse_partitions` gives for ``params``,
    when the caller has them (they do not depend on the synchronisation settings)."""
    if parts is None:
        parts = analyse_partitions(V, F, params, counts=list(params.alternative_counts),
                                   progress=progress)
    if progress:
        progress("reading bins")
    schedule = key_schedule(key, params.n_bits)
    perm = schedule[1]
    out: list[RegionBits] = []
    kept: list[Region] = []
    votes = np.zeros(params.n_bits)
    seen = np.zeros(params.n_bits, dtype=bool)
    for part, regions in enumerate(parts):
        regions = [r for r in regions if not any(_same_region(r, k) for k in kept)]
        kept += regions
        readings, regions = _read_all(V, F, regions, params)
        for reg, r in zip(regions, readings, strict=True):
            bits = unscramble(r.bits, key, schedule=schedule)
            erased = r.erased[perm]
            margin = unscramble(r.margin, key, signed=True, schedule=schedule)
            bits = np.where(erased, 0, bits).astype(np.int8)
            if part == 0:
                votes += np.where(erased, 0.0, np.clip(margin, -1.0, 1.0))
                seen |= ~erased
            out.append(RegionBits(id=len(out), seed_vertex=reg.seed_vertex,
                                  n_vertices=int(reg.vertices.size), bits=bits, erased=erased,
                                  margin=margin, partition=part))
    return Extraction(method=params.method, n_bits=params.n_bits, regions=tuple(out),
                      consensus=(votes > 0).astype(np.int8), consensus_erased=~seen,
                      keyed=key is not None)


def whole_capacity(V, F, params: Params) -> float:
    """The effective vertex count of the whole mesh as one carrier (0 when its vertex norms have no
    spread at all, as on a cube's eight corners: no histogram to write into)."""
    whole = analyse(V, F, params.replace(method="global", strength=params.strength))
    return whole[0].capacity if whole else 0.0
