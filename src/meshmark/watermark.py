"""Embed, extract and detect — the front for every method.

``method="local"`` chooses local carriers (:mod:`meshmark.carriers`), embeds them jointly
(:mod:`meshmark.embedding`) and verifies with the blind reader (:mod:`meshmark.detection`); the
default ``method="joint"`` does the same with Cho's whole-mesh carrier in the same embedding (marked
first, then held while the local carriers are pushed) and reads it beside them; the functions of
this module route both there. What follows is the paper's method (and Cho's global one),
whose regions live in :mod:`meshmark.regions` and whose closed-loop embedding is here; the decision
for every method is :func:`meshmark.detection.detect_from`.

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
  distribution, Šidák over the regions read, see :mod:`meshmark.payload`) and the consensus is a soft
  majority vote of the detected regions' bin margins.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from meshmark.carriers import Carrier, analysis_surface, geometry
from meshmark.detection import (
    Detection,
    Extraction,
    LocalReading,
    RegionBits,
    detect_from,
    local_extraction,
    merge_extractions,
    payload_bits,
    read_local,
    same_carrier,
    search_for,
)
from meshmark.embedding import CarrierSpec, clip_moves, embed_local
from meshmark.errors import MeshmarkError
from meshmark.histogram import BinReading, embed_bits, read_bits, synchronise, synchronise_centre
from meshmark.mesh import check_arrays, surface_diagonal
from meshmark.params import Params
from meshmark.payload import key_schedule, scramble, threshold, to_hex, unscramble
from meshmark.regions import (
    Progress,
    Region,
    analyse,
    analyse_partitions,
    centroid,
    norm_range,
)
from meshmark.seams import weld
from meshmark.search import choose_carriers, find_pairs

#: the fewest payload bits a single carrier can be detected with at a false-positive rate of 1e-6:
#: 2^-20 ≈ 9.5e-7 (every bit read right)
MIN_DETECTABLE_BITS = 20

__all__ = ["Detection", "EmbedReport", "Extraction", "Region", "analyse", "decide_readings", "detect",
           "detect_arrays", "detect_from", "embed", "embed_arrays", "extract", "extract_arrays",
           "local_extraction", "read_carriers"]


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
        if region.capacity < params.min_capacity:
            continue
        P = V0[region.vertices]
        centre, rng = region.centre, region.rho_range
        strength = params.strength * (boost.get(V0[region.seed_vertex] if region.seed_vertex >= 0
                                                 else None) if boost else 1.0)
        for _ in range(30):
            Q = _mark_region(P, region, bin_bits, centre, rng, strength, params)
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
    kind: str = "region"      # "region" (salient / global methods), "global" or "local" (joint)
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
    n_tried: int | None = None  # local / joint: carriers embedded (reported: those that read back)
    max_distortion: float | None = None  # the bound (fraction of the diagonal) it was embedded under
    max_rms: float | None = None         # the RMS budget (fraction of the diagonal), if one was set
    rms_distance: float | None = None    # Metro's RMS surface distance reached (with a budget)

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
            "max_distortion": self.max_distortion,
            "max_rms": self.max_rms,
            "rms_distance_relative": (None if self.rms_distance is None
                                      else self.rms_distance / self.bbox_diagonal),
            "n_tried": self.n_tried if self.n_tried is not None else self.n_regions,
            "regions": [r.__dict__.copy() for r in self.regions],
        }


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
    V_marked : (n, 3) float64 — only positions of marked regions change; vertices at exactly the
        same position (seams) are welded for the embedding and move identically
        (:mod:`meshmark.seams`).
    report : EmbedReport
    """
    V0, F = check_arrays(V, F)
    bits = payload_bits(payload, params)
    n1 = int(bits.sum())
    if not np.isfinite(threshold(n1, params.n_bits - n1, 1, params.false_positive_rate)):
        raise MeshmarkError(
            f"a {params.n_bits}-bit payload cannot be detected at the false-positive rate "
            f"{params.false_positive_rate:g} even when every bit reads right: use at least "
            f"{MIN_DETECTABLE_BITS} bits")
    if params.max_rms is not None:
        return _embed_within_rms(V0, F, payload, key, params, progress)
    welded = weld(V0, F)
    if welded.faces.size == 0:
        raise MeshmarkError("mesh has zero surface area (its faces collapse when coincident "
                            "vertices are welded)")
    if not welded.identity:
        marked, report = _embed_welded(welded.vertices, welded.faces, payload, key, params, progress)
        regions = tuple(replace(r, seed_vertex=welded.input_vertex(r.seed_vertex))
                        for r in report.regions)
        return welded.unweld(marked), replace(report, regions=regions)
    return _embed_welded(V0, F, payload, key, params, progress)


#: ``max_rms``: at most this many embeddings, each at the strength the last one's RMS suggests,
#: and none below MIN_STRENGTH (bins pushed by less than 1 % of their width do not survive reading)
RMS_ATTEMPTS = 4
MIN_STRENGTH = 0.01


def _embed_within_rms(V0, F, payload, key, params: Params, progress: Progress):
    """Embed within the RMS budget ``params.max_rms``: the RMS surface distance grows about in
    proportion to the strength α (the power map's moves are), so each attempt that measures over
    the budget is repeated at ``α × 0.97 × budget / RMS``; the first within it is kept. The budget
    can only lower α (the default is already the largest the boosts allow). Fails, nothing
    written, when the mark at the strength the budget allows is not found by blind detection."""
    from meshmark.metrics import surface_distances

    budget = params.max_rms * surface_diagonal(V0, F)
    strength = float(params.strength)
    for attempt in range(1, RMS_ATTEMPTS + 1):
        if progress:
            progress(f"embedding within the RMS budget (attempt {attempt}, strength {strength:.3g})")
        p = params.replace(strength=strength, max_rms=None)
        try:
            W, report = embed_arrays(V0, F, payload, key=key, params=p, progress=progress)
        except MeshmarkError as exc:
            raise MeshmarkError(
                f"the mark does not fit the RMS budget of {100 * params.max_rms:g} % of the "
                f"diagonal: at strength {strength:.3g} {exc}") from None
        rms = surface_distances(V0, F, W, F, n_samples=100_000).rms
        if rms <= budget:
            return W, replace(report, max_rms=params.max_rms, rms_distance=rms)
        reached = (f"at strength {strength:.3g} the RMS is "
                   f"{100 * rms / surface_diagonal(V0, F):.3g} %")
        strength *= 0.97 * budget / rms
        if strength < MIN_STRENGTH:
            reached += f"; the budget would need strength {strength:.2g}, below {MIN_STRENGTH:g}"
            break
    raise MeshmarkError(
        f"the mark does not fit the RMS budget of {100 * params.max_rms:g} % of the diagonal "
        f"({reached}); nothing written")


def _embed_welded(V0, F, payload, key, params: Params, progress: Progress):
    bits = payload_bits(payload, params)
    bin_bits = scramble(bits, key)
    if params.method in ("local", "joint"):
        return _embed_local(V0, F, bits, bin_bits, key, params, progress)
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
    best = None  # (errors, passes, marked, found, readings): the pass to keep
    for passes in range(1, params.embed_passes + 1):
        if progress:
            progress(f"embedding (pass {passes})")
        # the distortion bound: clipped moves leave some bins short, which the next pass boosts
        marked = clip_moves(_mark(V0, regions, bin_bits, params, boost), V0, limit)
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
    if not detect_from(_extract_regions(marked, F, key, params), bits, params).detected:
        raise MeshmarkError(
            f"could not embed a {params.n_bits}-bit mark that blind detection finds on this mesh "
            f"({params.method} method, best of {passes} passes{_within(params, marked, V0, limit)})"
            "; nothing written")
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=passes, regions=tuple(reports),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
        max_distortion=params.max_distortion,
    )
    return marked, report


def _within(params: Params, marked, V0, limit) -> str:
    """", within the distortion bound" when the bound was reached (the likely reason a mark
    failed), with the flag that relaxes it; else ""."""
    if limit is None or np.linalg.norm(marked - V0, axis=1).max() < 0.99 * limit:
        return ""
    return (f", within the distortion bound of {100 * params.max_distortion:g} % of the diagonal; "
            "a larger --max-distortion may carry it")


def _read_all(V, F, regions, params: Params) -> tuple[list[BinReading], tuple[Region, ...]]:
    """Readings of all regions, and the regions with their synchronised ranges."""
    pairs = [_read_region(V, reg, params) for reg in regions]
    return [p[0] for p in pairs], tuple(p[1] for p in pairs)


# --- extraction and detection ------------------------------------------------------------------------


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
    welded = weld(V, F)     # seams: one surface point, several vertices (meshmark.seams)
    if welded.faces.size == 0:
        raise MeshmarkError("mesh has zero surface area (its faces collapse when coincident "
                            "vertices are welded)")
    V, F = welded.vertices, welded.faces
    _check_readable(V, F, params)
    if params.method in ("local", "joint"):
        ext = _extract_local(V, F, key, params, progress)
    else:
        ext = _extract_regions(V, F, key, params, progress)
    if welded.identity:
        return ext
    return replace(ext, regions=tuple(replace(r, seed_vertex=welded.input_vertex(r.seed_vertex))
                                      for r in ext.regions))


def _extract_regions(V, F, key, params: Params, progress: Progress = None) -> Extraction:
    """The salient and global methods' extraction (:func:`extract_arrays`), on checked arrays."""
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


def _check_readable(V, F, params: Params) -> None:
    """A suspect too small for any carrier of the payload cannot be read at all: say so (an error)
    rather than answer "not detected" from bins too sparse to mean anything. The whole mesh's
    effective vertex count bounds every region's and carrier's."""
    held = _whole_capacity(V, F, params)
    if held < params.min_capacity:
        raise MeshmarkError(
            f"mesh too small to read a {params.n_bits}-bit mark: {int(held)} effective vertices, "
            f"a carrier needs at least {params.min_capacity}; nothing could be read")


def _whole_capacity(V, F, params: Params) -> float:
    """The effective vertex count of the whole mesh as one carrier (0 when its vertex norms have no
    spread at all, as on a cube's eight corners: no histogram to write into)."""
    whole = analyse(V, F, _global_params(params))
    return whole[0].capacity if whole else 0.0


def _too_small(params: Params, held: float) -> str:
    """The error of a mesh too small for the payload, naming the size that works."""
    fit = int(held // params.min_bin_count) // 4 * 4     # a hex payload takes multiples of 4 bits
    hint = (f"; {fit} bits would fit in one whole-mesh carrier (--bits {fit} --method global), with "
            "little margin against attacks" if fit >= MIN_DETECTABLE_BITS else
            f"; a mark needs at least {MIN_DETECTABLE_BITS} bits to be detectable at the "
            f"false-positive rate, i.e. {MIN_DETECTABLE_BITS * params.min_bin_count} effective "
            "vertices (a denser or larger mesh)")
    has = (f"{int(held)} effective vertices (area-weighted)" if held > 0 else
           "no spread of vertex distances from its centre to write into")
    return (f"mesh too small to hold {params.n_bits} bits: it has {has}, a carrier needs at least "
            f"{params.min_capacity} effective vertices "
            f"({params.min_bin_count} per bin){hint}")



def detect_arrays(V, F, payload, *, key: str | None = None, params: Params = Params(),
                  progress: Progress = None) -> Detection:
    return detect_from(extract_arrays(V, F, key=key, params=params, progress=progress), payload,
                       params)


# --- local carriers (methods "local" and "joint") ------------------------------------------------


def _global_params(params: Params) -> Params:
    """The parameters of the global carrier inside method "joint": Cho's, at ``params.strength``."""
    return params.replace(method="global", strength=params.strength)


def _global_measure(F, params: Params):
    """``V -> Carrier``: Cho's whole-mesh carrier exactly as method "global" measures it (its
    region, area weights, centroid and tail-mean range, :func:`meshmark.regions.analyse`)."""
    gp = _global_params(params)

    def measure(V):
        (reg,) = analyse(V, F, gp)
        return Carrier(kind="global", vertices=reg.vertices, weights=reg.weights,
                       movable=np.ones(reg.vertices.size, bool), origin=reg.centre,
                       rho_range=reg.rho_range, centre=reg.centre)

    return measure


#: Method "joint"'s joint steps. Once the global carrier reads with margin, the local carriers'
#: demands on a vertex are nearly parallel to the global one's where a carrier's origin lies
#: towards the centroid; meeting both exactly (ε = 0.02) turns them into tangential moves
#: (measured, HD / diagonal: elephant_12471v 0.39 %, fandisk 0.49 %); a compromise (ε = 0.2)
#: gives 0.28 % on both, and the local carriers then need more steps to converge.
_JOINT_STEPS = {"eps": 0.2, "max_steps": 24}


def _choose_local(geom, params: Params) -> list[CarrierSpec]:
    """The local carriers to mark: stable pair fixed points of the band, separated, each holding
    the payload with a margin. Small meshes get fewer, larger carriers before they fail: when no
    carrier of the band holds the payload, the larger radii the extractor searches anyway (up to
    1.7 × the band's top) are tried — an uncut suspect still has them; a cut one, less often."""
    search = search_for(params.local_band)
    c, p, R = find_pairs(geom, search)
    lo, hi = params.local_band
    for band in ((lo, hi), (hi, search.radius_max / 1.05)):
        # a margin over what the extractor requires: the capacity moves with the mark
        sel = choose_carriers(geom, c, p, R, search, radius_band=band,
                              separation=params.local_separation, order=params.local_order,
                              min_capacity=1.1 * params.min_capacity, min_search_stability=1.0)
        specs = [CarrierSpec(c[i], p[i], float(R[i])) for i in sel]
        if specs:
            return specs
    return []


def _embed_local(V0, F, bits, bin_bits, key, params: Params, progress: Progress):
    """Choose local carriers, embed them (with Cho's global carrier for method "joint") jointly,
    and verify with the blind extractor itself: a carrier is reported marked only when the
    extractor finds it on the marked mesh, reads no bin wrong, and detects the payload in it
    alone (the correction over all readings included)."""
    joint = params.method == "joint"
    geom = geometry(analysis_surface(V0, F, params.local_smoothing), F)
    search = search_for(params.local_band)
    if progress:
        progress("finding local carriers")
    specs = _choose_local(geom, params)
    lo = params.local_band[0]
    diag = surface_diagonal(V0, F)
    limit = params.move_limit(diag)
    measure_global = _global_measure(F, params) if joint else None
    held = _whole_capacity(V0, F, params) if joint else 0.0
    if joint and held < params.min_capacity:
        measure_global = None  # too small for the global carrier: the local ones alone, if any
        if not specs:
            raise MeshmarkError(_too_small(params, held))
    with_global = measure_global is not None
    if not specs and not with_global:
        raise MeshmarkError(
            f"mesh too small or too irregular to hold {params.n_bits} bits in local carriers: no "
            f"stable carrier of radius {lo:g}-{search.radius_max / 1.05:.3g} x the diagonal holds "
            f"{params.min_capacity} vertices ({params.min_bin_count} per bin); try --method global")
    if progress:
        progress(f"embedding {len(specs)} local carriers"
                 + (" and the global one" if with_global else ""))

    def attempt(chosen):
        res = embed_local(V0, F, bin_bits, chosen, strength=params.carrier_strength,
                          min_count=params.min_bin_count, variant=params.variant,
                          gamma=search.gamma, beta=search.beta, taper_start=search.taper_start,
                          range_quantiles=params.range_quantiles, smoothing=params.local_smoothing,
                          geom0=geom, global_carrier=measure_global,
                          global_strength=params.strength, progress=progress, max_move=limit,
                          **(_JOINT_STEPS if with_global else {}))
        marked = res.V
        if progress:
            progress("verifying with the blind extractor")
        found = read_local(marked, F, params.n_bits, search, min_count=params.min_bin_count,
                           variant=params.variant, strength=params.carrier_strength,
                           range_quantiles=params.range_quantiles, smoothing=params.local_smoothing,
                           min_capacity=params.min_capacity, geom=res.geom)
        ext = local_extraction(found, key, params)
        glob = _extract_global(marked, F, key, params) if with_global else None
        if glob is not None:
            ext = merge_extractions(params.method, glob, ext)
        det = detect_from(ext, bits, params)
        reports = []
        global_found = glob is not None and det.regions[0].detected
        if glob is not None:
            g = glob.regions[0]  # payload order, key undone
            if not (~g.erased & (g.bits != bits)).any() and det.regions[0].detected:
                reports.append(RegionReport(
                    id=0, seed_vertex=-1, n_vertices=g.n_vertices, marked=True,
                    bits_read_back=int((~g.erased).sum()), erasures=g.erasures, errors=0,
                    kind="global"))
        offset = 0 if glob is None else len(glob.regions)
        tol = 1e-6 * geom.diagonal
        for spec in res.specs:
            j = next((j for j, f in enumerate(found) if same_carrier(f.spec, spec, tol)), None)
            if j is None:
                continue  # the blind search does not find it: not reported
            r = found[j].reading
            errors = int((~r.erased & (r.bits != bin_bits)).sum())
            if errors or not det.regions[offset + j].detected:
                continue
            reports.append(RegionReport(
                id=len(reports), seed_vertex=-1, n_vertices=found[j].n_vertices, marked=True,
                bits_read_back=int((~r.erased & (r.bits == bin_bits)).sum()), erasures=r.n_erasures,
                errors=0, kind="local", centre=tuple(map(float, found[j].spec.centre)),
                radius=float(found[j].spec.radius)))
        return res, marked, reports, global_found

    res, marked, reports, global_found = attempt(specs)
    if with_global and specs and not global_found:
        # The local carriers took the global carrier's bins (on a small mesh they cover much of
        # it: a 2.6k-vertex sphere, two carriers of a quarter of it each). The global carrier is
        # what every whole-surface attack relies on, so it is marked alone instead, when that
        # works. A global carrier that is detected but reads a bin wrong (casting: 0.97, beside
        # three local carriers at 1.00) is not reported, and does not trigger this: falling back
        # there dropped casting's three crop carriers for one wrong global bin.
        alone = attempt([])
        if any(r.kind == "global" for r in alone[2]):
            res, marked, reports, _ = alone
    if not reports:
        what = "any carrier" if with_global else "any local carrier"
        hint = "" if joint else "; try --method joint or global"
        raise MeshmarkError(
            f"could not mark {what} so that the blind extractor finds it ({len(specs)} local "
            f"tried{', and the global one' if with_global else ''}"
            f"{_within(params, marked, V0, limit)}); nothing written{hint}")
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=res.steps, regions=tuple(reports),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
        n_tried=len(specs) + with_global, max_distortion=params.max_distortion,
    )
    return marked, report


def read_carriers(V, F, params: Params = Params()) -> list[LocalReading]:
    """Every reading of method "joint" on (V, F) in bin order, key not applied: the global
    carrier first (its centre and range synchronised as the detector does), then every local
    carrier the blind search finds. The key only masks and permutes bits, so one call serves any
    number of keys and payloads (:func:`decide_readings`) — the wrong-key and key-search
    benchmarks, and an adversary's view of the mark (docs/SECURITY.md)."""
    gp = _global_params(params)
    (reg,) = analyse(V, F, gp)
    r, reg = _read_region(V, reg, gp)
    glob = LocalReading(CarrierSpec(reg.centre, reg.centre, float("inf")), int(reg.vertices.size),
                        r)
    found = read_local(V, F, params.n_bits, search_for(params.local_band),
                       min_count=params.min_bin_count, variant=params.variant,
                       strength=params.carrier_strength, range_quantiles=params.range_quantiles,
                       smoothing=params.local_smoothing, min_capacity=params.min_capacity)
    return [glob, *found]


def decide_readings(found: list[LocalReading], key: str | None, payload,
                    params: Params = Params()) -> Detection:
    """The detector's decision on readings from :func:`read_carriers` under ``key``."""
    ext = local_extraction(found, key, params)
    regions = (replace(ext.regions[0], kind="global"), *ext.regions[1:])
    return detect_from(replace(ext, regions=regions), payload_bits(payload, params), params)


def _extract_global(V, F, key, params: Params) -> Extraction:
    """The global carrier's reading inside method "joint" (method "global"'s extraction)."""
    ext = _extract_regions(V, F, key, _global_params(params))
    return replace(ext, regions=tuple(replace(r, kind="global") for r in ext.regions))


def _extract_local(V, F, key, params: Params, progress: Progress) -> Extraction:
    if progress:
        progress("finding local carriers")
    found = read_local(V, F, params.n_bits, search_for(params.local_band),
                       min_count=params.min_bin_count, variant=params.variant,
                       strength=params.carrier_strength, range_quantiles=params.range_quantiles,
                       smoothing=params.local_smoothing, min_capacity=params.min_capacity)
    ext = local_extraction(found, key, params)
    if params.method == "joint":
        if progress:
            progress("reading the global carrier")
        ext = merge_extractions(params.method, _extract_global(V, F, key, params), ext)
    return ext


# --- Mesh-level API ------------------------------------------------------------------------------


def _arrays(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) of a :class:`meshmark.mesh.Mesh`, a ``trimesh.Trimesh`` or a ``(V, F)`` pair."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    if isinstance(mesh, tuple | list) and len(mesh) == 2:
        return np.asarray(mesh[0], dtype=np.float64), np.asarray(mesh[1], dtype=np.int64)
    raise MeshmarkError(f"expected a Mesh, a trimesh.Trimesh or a (V, F) pair, not "
                        f"{type(mesh).__name__}")


def _with_vertices(mesh, V):
    if hasattr(mesh, "with_vertices"):               # meshmark.mesh.Mesh: file structure kept
        return mesh.with_vertices(V)
    if type(mesh).__module__.split(".")[0] == "trimesh":
        out = mesh.copy()                            # visuals, metadata and face order kept
        out.vertices = V
        return out
    return V, np.asarray(mesh[1])


def embed(mesh, payload, *, key: str | None = None, params: Params = Params(),
          progress: Progress = None):
    """Watermark a mesh; returns ``(marked_mesh, EmbedReport)``, the marked mesh of the type given.

    ``mesh``: a :class:`meshmark.mesh.Mesh` (vertex order, faces, attributes and file structure
    kept for :func:`meshmark.mesh.save_mesh`), a ``trimesh.Trimesh`` (a copy with new vertices; the
    Trimesh should be loaded with ``process=False``, or trimesh may have merged or reordered its
    vertices), or a ``(V, F)`` pair. Only vertex positions change.
    """
    V, F = _arrays(mesh)
    W, report = embed_arrays(V, F, payload, key=key, params=params, progress=progress)
    return _with_vertices(mesh, W), report


def extract(mesh, *, n_bits: int | None = None, key: str | None = None,
            params: Params = Params(), progress: Progress = None) -> Extraction:
    """Blind extraction from a mesh (a ``Mesh``, ``trimesh.Trimesh`` or ``(V, F)`` pair)."""
    if n_bits is not None and n_bits != params.n_bits:
        params = params.replace(n_bits=n_bits)
    V, F = _arrays(mesh)
    return extract_arrays(V, F, key=key, params=params, progress=progress)


def detect(mesh, payload, *, key: str | None = None, params: Params = Params(),
           progress: Progress = None) -> Detection:
    """Is ``payload`` in this mesh (a ``Mesh``, ``trimesh.Trimesh`` or ``(V, F)`` pair)? (see
    :func:`detect_from`)."""
    V, F = _arrays(mesh)
    return detect_arrays(V, F, payload, key=key, params=params, progress=progress)
