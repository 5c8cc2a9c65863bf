"""Detection: reading carriers blind, and deciding whether a payload is there.

Two halves. The decision, for every method: :class:`Extraction` (what each region or carrier reads,
key undone) → :func:`detect_from` (eq. 15 per reading and, under a key, the margin test, with the
exact null tails of :mod:`meshmark.statistics`; every reading corrected, the stated false-positive
rate shared by the global carrier and each reach's local carriers, :func:`budget_groups`) →
:class:`Detection`.
The reading of local carriers (method ``local``):

The extractor does not know where the embedder put its carriers, nor at what scale: it enumerates
every converged pair fixed point ``(c, c', R)`` the search of :func:`meshmark.search.find_pairs`
finds over a band of radii relative to the suspect's own diagonal, builds each carrier
(:func:`meshmark.carriers.local_carrier`) and reads its bins (eq. 13) — at both signs of its axis,
which a mirror or flipped faces reverse (:func:`read_local`). A crop that leaves a carrier's
two balls whole leaves it exactly as embedded, so it is among them. Every reading enters the
false-positive correction of the decision (:func:`detect_from`): a suspect with two thousand fixed
points would need a correlation of about 0.77 (88 % of 64 bits) in one carrier at a familywise rate
of 10⁻⁶; reading only carriers that can hold the payload keeps it to tens (threshold ≈ 0.67–0.70
at the local carriers' half of the budget, both signs read).

A crop that cuts a carrier's partner ball but leaves its own whole loses the radius the pair gave.
When nothing the pair search or the global carrier reads looks marked, :func:`read_scanned` adds
the carriers the radius scan finds by their own mark (:mod:`meshmark.scan`): few, chosen without
the key, with their own share of the budget (:data:`SCAN_SHARE`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from meshmark.balls import ball_capacities
from meshmark.carriers import Carrier, local_carrier, local_carrier_signs
from meshmark.embedding import CarrierSpec, read_carrier
from meshmark.errors import MeshmarkError
from meshmark.histogram import BinReading
from meshmark.params import Params
from meshmark.payload import key_schedule, to_hex, unscramble
from meshmark.search import LocalSearch, find_pairs
from meshmark.smoothing import analysis_surface
from meshmark.statistics import (
    corrected,
    margin_tails,
    null_tail_probability,
    reading_level,
    threshold,
)
from meshmark.surface import Geometry, geometry

#: the fewest payload bits a single carrier can be detected with at a false-positive rate of 1e-6:
#: 2^-20 ≈ 9.5e-7 (every bit read right)
MIN_DETECTABLE_BITS = 20


def search_for(band: tuple[float, float], reaches=(1.0,)) -> LocalSearch:
    """The search that finds carriers chosen with reading radii in ``band`` × diagonal, each read
    over a reach (one value or several) × its pair radius (:func:`meshmark.carriers.local_carrier`):
    reading radii from 0.7× the band's bottom to 1.7× its top — a crop shrinks the diagonal (a 50 %
    cut by up to ~1.7×) — so pair radii from that bottom over the largest reach to that top over
    the smallest (:meth:`meshmark.search.LocalSearch.pair_radii` splits them by reach)."""
    reaches = tuple(float(r) for r in np.atleast_1d(reaches))
    lo, hi = band
    return LocalSearch(radius_min=round(0.7 * lo / max(reaches), 9),
                       radius_max=round(1.7 * hi / min(reaches), 9), reaches=reaches)


@dataclass(frozen=True)
class LocalReading:
    """One carrier found on a suspect mesh and what its bins say (bin order, key not undone).
    ``mirrored``: read with its axis against the faces' winding (see :func:`read_local`)."""

    spec: CarrierSpec
    n_vertices: int
    reading: BinReading
    mirrored: bool = False
    scanned: bool = False   # found by the radius scan (meshmark.scan), not the pair search


def read_local(V, F, n_bits: int, search: LocalSearch, *, min_count: float,
               variant: str = "mean", strength: float = 0.1, range_quantiles=(0.02, 0.9),
               smoothing: float = 1.0, min_capacity: float = 0.0,
               geom: Geometry | None = None, progress=None) -> list[LocalReading]:
    """Every local carrier of the mesh (blind search on its analysis surface,
    :func:`meshmark.smoothing.analysis_surface`) and its bins, read on the real positions V.

    Carriers whose effective vertex count is below ``min_capacity`` are not read at all: the
    embedder never marks them (it needs ``n_bits × min_bin_count``), and each reading costs
    correlation in the false-positive correction. Measured on a 10k-vertex bumpy sphere: 1534
    fixed points, of which 850 can hold 32 bits. ``geom``: the analysis-surface geometry of V, if
    the caller has it; ``progress(stage)`` hears the search's radii, counted.

    Each carrier is read at both signs of its axis (:func:`local_carriers`; ``mirrored`` marks the
    second), and both readings enter the false-positive correction. The axis's sign comes from the
    faces' winding, which mirroring the mesh or flipping its faces (many exporters and "recalculate
    normals" do) reverses: read at one sign only, such a copy lost every local carrier (the seven
    crop-benchmark meshes, default method; the global carrier, whose origin is the centroid, read
    1.00). Keeping only the reading of higher mark energy (a statistic of the margins' sizes, which
    would keep the null exact without the second reading's cost) picked the wrong sign for carriers
    a crop had damaged — on casting their energies differ by 2–4 of ~30 either way — and lost two
    crops of the crop benchmark. Both readings cost ~0.02 of correlation in the threshold (64 bits,
    36 → 72 readings: τ 0.673 → 0.693).
    """
    if geom is None:
        geom = geometry(analysis_surface(V, F, smoothing), F)
    out = []
    for spec, cars in local_carriers(geom, search, range_quantiles=range_quantiles,
                                     min_capacity=min_capacity, progress=progress):
        for car, mirrored in cars:
            r = read_carrier(V, car, n_bits, min_count=min_count, variant=variant,
                             strength=strength)
            out.append(LocalReading(spec, int(car.vertices.size), r, mirrored=mirrored))
    return out


#: The share of the false-positive budget set aside for the radius scan's readings (method
#: "local" and "joint" with ``Params.radius_scan``). Its readings are the best carrier of each start
#: the scan refines (10–30 on the crops of the 5–50k-vertex shared meshes, none on the unmarked
#: igea) and those of a mark read nearly every bit, so a small share suffices: one reading at
#: 5·10⁻⁸ needs a correlation of 0.66 (53 of 64 bits), among 20 readings τ = 0.70, among 30 0.72
#: (balanced bits). The other groups' p-values must be 5 % lower, which leaves their 64-bit
#: thresholds τ as they were (0.601 for the global carrier alone, 0.693 over 72
#: readings) but moves readings right at the bar: at 10 % method local lost elephant's 8-bit
#: quantization in the bench grid (a reading corrected to 1.01e-6, 0.96e-6 at 5 %).
SCAN_SHARE = 0.05
#: The radius scan runs only when no reading of the pair search or the global carrier looks
#: marked (:func:`reading_energy` below this): a whole marked carrier reads ≥ 0.95.
SCAN_WHEN_BELOW = 0.95


def scan_share(params: Params) -> float:
    """The budget share of the radius scan's group for ``params`` (0: no scan)."""
    return SCAN_SHARE if params.radius_scan and params.method in ("local", "joint") else 0.0


def reading_energy(margin, erased) -> float:
    """A reading's mark energy, key-blind: the share of its read bins at ≥ 0.9 of the target
    margin (0 with none read); :func:`mark_energies` for many."""
    read = ~np.asarray(erased, dtype=bool)
    n = int(read.sum())
    return float((np.abs(np.asarray(margin))[read] >= 0.9).sum() / n) if n else 0.0


def read_scanned(V, F, n_bits: int, search: LocalSearch, *, min_count: float,
                 variant: str = "mean", strength: float = 0.1, range_quantiles=(0.02, 0.9),
                 smoothing: float = 1.0, min_capacity: float = 0.0,
                 geom: Geometry | None = None, near=None) -> list[LocalReading]:
    """The local carriers the radius scan finds (:func:`meshmark.scan.scan_radii`: carriers whose
    partner ball a crop cut, found by their own mark energy) and their bins, read on V — each at
    the one sign of its axis whose energy is higher (``mirrored`` the flipped one). Each reading
    enters the false-positive correction in the group ``("scan", None)`` of
    :func:`budget_groups`. ``geom``: the analysis-surface geometry of V, if the caller has it;
    ``near``: only the modes near these centres are scanned (:func:`meshmark.scan.scan_starts`)."""
    from meshmark.scan import scan_radii  # numba kernels compiled only where scanned

    if geom is None:
        geom = geometry(analysis_surface(V, F, smoothing), F)
    c, R, flipped, _ = scan_radii(geom, V, search, n_bits=n_bits, min_count=min_count,
                                  strength=strength, range_quantiles=range_quantiles,
                                  min_capacity=min_capacity, near=near)
    out = []
    for ci, Ri, fi in zip(c, R, flipped, strict=True):
        car = local_carrier(geom, ci, ci, float(Ri), taper_start=search.taper_start,
                            range_quantiles=range_quantiles, flip=bool(fi))
        if car.vertices.size < 2 or not car.rho_range[1] > car.rho_range[0] \
                or car.capacity < min_capacity:
            continue
        r = read_carrier(V, car, n_bits, min_count=min_count, variant=variant, strength=strength)
        out.append(LocalReading(CarrierSpec(ci, ci, float(Ri), 1.0), int(car.vertices.size), r,
                                mirrored=bool(fi), scanned=True))
    return out


def local_carriers(geom: Geometry, search: LocalSearch, *, range_quantiles=(0.02, 0.9),
                   min_capacity: float = 0.0, progress=None
                   ) -> list[tuple[CarrierSpec, tuple[tuple[Carrier, bool], ...]]]:
    """Every local carrier the blind search finds on ``geom`` that can be read: a norm range of
    positive width and at least ``min_capacity`` effective vertices (see :func:`read_local`).
    Each comes at both signs of its axis, as ``(carrier, mirrored)``: the faces' winding's first,
    then the mirrored one (:func:`meshmark.carriers.local_carrier_signs`) — those of the two that
    can be read."""
    c, p, R = find_pairs(geom, search, min_vertices=min_capacity, progress=progress)
    out = []
    for reach, take in search.readings(R, geom.diagonal):
        if min_capacity > 0 and take.size:
            # most pairs of the smallest radii hold too few vertices to be read: skip them before
            # building their carriers (the same capacity, computed in one pass; the check below
            # stays the one that decides)
            cap, _ = ball_capacities(geom, c[take], reach * R[take], taper_start=search.taper_start)
            take = take[cap >= min_capacity * (1.0 - 1e-6)]
        for i in take:
            both = local_carrier_signs(geom, c[i], p[i], float(R[i]),
                                       taper_start=search.taper_start, reach=reach,
                                       range_quantiles=range_quantiles)
            cars = [(car, flip) for car, flip in zip(both, (False, True), strict=True)
                    if car.vertices.size >= 2 and car.rho_range[1] > car.rho_range[0]
                    and car.capacity >= min_capacity]
            if cars:
                out.append((CarrierSpec(c[i], p[i], float(R[i]), reach), tuple(cars)))
    return out


def same_carrier(a: CarrierSpec, b: CarrierSpec, tol: float) -> bool:
    """Two local carriers at the same place and scale (centre, partner and radius within tol) and
    read at the same reach."""
    return bool(np.linalg.norm(a.centre - b.centre) < tol and np.linalg.norm(a.partner - b.partner)
                < tol and abs(a.radius - b.radius) < tol and a.reach == b.reach)


# --- the decision, for every method ---------------------------------------------------------------


def payload_bits(payload, params: Params) -> np.ndarray:
    """The payload as ``params.n_bits`` int8 bits, checked (one-line errors)."""
    bits = np.asarray(payload, dtype=np.int64).ravel()
    if bits.size != params.n_bits or not np.all((bits == 0) | (bits == 1)):
        raise MeshmarkError(f"payload must be {params.n_bits} bits of 0/1, got {bits.size} values")
    if bits.min() == bits.max():
        # eq. 15 has zero variance for a constant payload: it could never be detected.
        raise MeshmarkError("payload has all bits equal: the correlation of eq. 15 cannot detect it; "
                            "choose a payload with both 0s and 1s")
    return bits.astype(np.int8)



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
    #                           (method joint's global carrier: 0 synchronised, 1 as measured)
    kind: str = "region"      # "region" (salient / global), "global" or "local" (joint)
    centre: tuple | None = None
    radius: float | None = None
    reach: float | None = None  # a local carrier's reading reach (× its pair radius)
    mirrored: bool = False      # a local carrier read with its axis against the faces' winding
    scanned: bool = False       # a local carrier the radius scan found (meshmark.scan)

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
    keyed: bool = False       # a secret key masked the bits: the margin test applies (detect_from)
    # the share of the false-positive budget set aside for the radius scan's readings (group
    # "scan", budget_groups) — whether or not the scan ran and found any: it runs only when no
    # other carrier reads like a marked one, so the other readings' bar must not depend on it
    scan_share: float = 0.0
    # the radius scan would have run but was skipped: the readings before it already decided
    # (detection with a payload, :func:`meshmark.watermark.detect_arrays`; the decision is the
    # same either way, only the scan's readings are not listed)
    scan_skipped: bool = False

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
    centre: tuple | None = None   # a local carrier's ball, in the suspect's coordinates
    radius: float | None = None
    p_correlation: float = 1.0    # the tail of eq. 15's correlation alone
    p_margin: float | None = None  # the tail of the margin test alone (keyed extractions)
    reach: float | None = None
    mirrored: bool = False        # a local carrier read against the faces' winding (read_local)
    scanned: bool = False         # a local carrier found by the radius scan (read_scanned)
    # p_value corrected for every reading (its group's share of the budget, budget_groups):
    # the reading is detected when this is at most the false-positive rate
    p_corrected: float = 1.0
    level: float = 0.0            # the p_value this reading had to reach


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
    scan_skipped: bool = False    # Extraction.scan_skipped: the radius scan's readings not read

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in (
            "detected", "max_correlation", "n_detected_regions", "n_regions", "threshold",
            "false_positive_probability", "consensus", "scan_skipped")}
        d["regions"] = [r.__dict__.copy() for r in self.regions]
        return d


def budget_groups(regions, scan_share: float = 0.0) -> tuple[list, dict, dict]:
    """The groups of readings that share the false-positive budget: the whole-surface carrier, the
    local carriers of each reach, and the carriers of the radius scan (regions of the paper's
    methods are one group).

    Why: the correction over all readings alike let the many local readings set the bar for the
    one global carrier — corrected over ~50 readings it needed a correlation of 0.66 where Cho's
    method alone needs 0.58, so the default could miss a smoothed or noisy copy that ``global``
    finds — and, with reach-2 carriers (~500 readings), for the reach-1 ones too. With the budget
    split, the global carrier is corrected ×2 (τ 0.60) and each reach's carriers over their own
    count × the number of groups. The radius scan (group ``("scan", None)``) gets ``scan_share``
    of the budget whenever it is set aside (:attr:`Extraction.scan_share`), present or not, the
    other groups equal parts of the rest. Returns (each reading's group, readings per group, each
    group's share of the budget)."""
    labels = [("scan", None) if r.scanned
              else ("local", r.reach) if r.kind == "local" else (r.kind, None) for r in regions]
    sizes: dict = {}
    for g in labels:
        sizes[g] = sizes.get(g, 0) + 1
    others = [g for g in sizes if g != ("scan", None)]
    if scan_share > 0.0:
        shares = {g: (1.0 - scan_share) / max(len(others), 1) for g in others}
        shares[("scan", None)] = scan_share
    else:
        shares = {g: 1.0 / max(len(sizes), 1) for g in sizes}
    return labels, sizes, shares


def detect_from(extraction: Extraction, payload, params: Params = Params()) -> Detection:
    """Decide whether an extraction carries ``payload`` (eq. 15 with a stated false-positive rate).

    A region is detected when, corrected for the regions read, the chance that an unmarked mesh has
    any region scoring as well is at most ``params.false_positive_rate``: the budget is split
    equally between the groups of :func:`budget_groups` (one group, all readings, for the paper's
    methods and Cho's), Šidák within each (:func:`meshmark.statistics.corrected`). Each region's
    p-value: the exact tail of its correlation (eq. 15); for a keyed extraction the smaller of that
    and the tail of the margin test (:func:`margin_tail`), doubled (Bonferroni over the two tests).
    """
    bits = payload_bits(payload, params)
    regions = extraction.regions
    labels, sizes, shares = budget_groups(regions, extraction.scan_share)
    levels = {g: reading_level(k, 1, params.false_positive_rate, share=shares[g])
              for g, k in sizes.items()}
    out, best_fpp = [], 1.0
    if regions:
        # every reading at once: eq. 15 over the read bins from counts (for 0/1 vectors exactly
        # the expression the null's table enumerates, so the tail lookup matches it)
        read = ~np.stack([r.erased for r in regions])
        got = np.stack([r.bits for r in regions]).astype(bool) & read
        want = bits.astype(bool)
        n = read.sum(axis=1)
        n1 = (read & want).sum(axis=1)
        m1 = got.sum(axis=1)
        both = (got & want).sum(axis=1)
        n0 = n - n1
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = (n * both - n1 * m1) / np.sqrt(n1.astype(np.float64) * n0 * m1 * (n - m1))
        corr = np.where((n1 == 0) | (n0 == 0) | (m1 == 0) | (m1 == n), 0.0, np.clip(corr, -1, 1))
        if extraction.keyed:
            p_margins = margin_tails(bits, np.stack([r.margin for r in regions]), ~read)
    for i, r in enumerate(regions):
        c = float(corr[i])
        # Exact tail under either randomness: read bits fair coins (the payload given), or payload
        # bits fair coins (the read bits given). The second matters without a key: an unmarked
        # region can read very unbalanced bits (say 60 ones), against which a random payload
        # correlates far more often than fair reads would. The larger p-value is used.
        p_corr = max(null_tail_probability(c, int(n1[i]), int(n0[i])),
                     null_tail_probability(c, int(m1[i]), int(n[i] - m1[i]))) if n[i] else 1.0
        p, p_margin = p_corr, None
        if extraction.keyed:
            p_margin = float(p_margins[i])
            p = min(1.0, 2.0 * min(p_corr, p_margin))
        adjusted = corrected(p, sizes[labels[i]], share=shares[labels[i]])
        best_fpp = min(best_fpp, adjusted)
        out.append(RegionDetection(
            id=r.id, seed_vertex=r.seed_vertex, n_vertices=r.n_vertices, bits=to_hex(r.bits),
            erasures=r.erasures, correlation=c, p_value=p,
            detected=adjusted <= params.false_positive_rate, partition=r.partition,
            kind=r.kind, centre=r.centre, radius=r.radius, p_correlation=p_corr,
            p_margin=p_margin, reach=r.reach, mirrored=r.mirrored, scanned=r.scanned,
            p_corrected=adjusted,
            level=levels[labels[i]],
        ))
    n1 = int(bits.sum())
    # τ of the group of the best reading (all readings, for one group)
    best = max(range(len(out)), key=lambda i: out[i].correlation, default=None)
    n_best = sizes[labels[best]] if best is not None else 1
    share = shares[labels[best]] if best is not None else 1.0
    tau = threshold(n1, params.n_bits - n1, n_best, params.false_positive_rate * share)
    max_corr = out[best].correlation if best is not None else 0.0
    # Regions of different partitions can share a seed (the same place on the mesh): count places.
    # Local carriers have no seed: each detected one is a place of its own, once whichever sign of
    # its axis reads it (read_local reads both).
    n_det = len({r.seed_vertex if r.kind != "local" else ("local", r.centre, r.radius, r.reach)
                 for r in out if r.detected})
    consensus = extraction.consensus.copy()
    hits = [r for r, d in zip(extraction.regions, out, strict=True) if d.detected]
    if hits:  # vote among the regions that carry the mark, where there are such
        votes = sum(np.where(r.erased, 0.0, np.clip(r.margin, -1.0, 1.0)) for r in hits)
        read = np.any([~r.erased for r in hits], axis=0)
        consensus = np.where(read, votes > 0, consensus).astype(np.int8)
    return Detection(
        detected=n_det > 0, max_correlation=float(max_corr), n_detected_regions=n_det,
        n_regions=len(out), threshold=tau, false_positive_probability=best_fpp,
        consensus=to_hex(consensus), regions=tuple(out), scan_skipped=extraction.scan_skipped,
    )



def local_extraction(found, key, params: Params) -> Extraction:
    """The extraction of a list of :class:`meshmark.detection.LocalReading` under ``key``: the
    search does not depend on the key, so many keys can be tried on one search."""
    schedule = key_schedule(key, params.n_bits)
    out = []
    if found:
        # every reading undone at once: one key schedule, three permuted stacks
        erased = np.stack([f.reading.erased for f in found])[:, schedule[1]]
        bits = np.where(erased, 0, unscramble(np.stack([f.reading.bits for f in found]), key,
                                              schedule=schedule)).astype(np.int8)
        margin = unscramble(np.stack([f.reading.margin for f in found]), key, signed=True,
                            schedule=schedule)
        for i, f in enumerate(found):
            out.append(RegionBits(
                id=i, seed_vertex=-1, n_vertices=f.n_vertices, bits=bits[i], erased=erased[i],
                margin=margin[i], kind="local", centre=tuple(map(float, f.spec.centre)),
                radius=float(f.spec.radius), reach=float(f.spec.reach), mirrored=f.mirrored,
                scanned=f.scanned))
    return Extraction(method=params.method, n_bits=params.n_bits, regions=tuple(out),
                      keyed=key is not None, scan_share=scan_share(params),
                      **_consensus(out, params.n_bits))


def mark_energies(regions) -> np.ndarray:
    """Per reading, the share of read bins at ≥ 0.9 of the target margin (0 with none read). The
    embedding puts every bin there; unmarked carriers, measured on a 10k-vertex bumpy sphere (32
    bits, 850 carriers), reach at most 0.86."""
    return np.array([reading_energy(r.margin, r.erased) for r in regions])


def _consensus(regions, n_bits: int, always=()) -> dict:
    """The consensus (payload unknown), voted by the carriers that read like marked ones (mark
    energy ≥ 0.95) — or the single most marked-looking one — not by the hundreds of unmarked ones,
    whose bins read noise. ``always``: indices that always vote (the global carrier of "joint")."""
    votes = np.zeros(n_bits)
    seen = np.zeros(n_bits, dtype=bool)
    if regions:
        energy = mark_energies(regions)
        voters = set(np.flatnonzero(energy >= 0.95).tolist()) | set(always)
        for i in sorted(voters) if voters else [int(np.argmax(energy))]:
            votes += np.where(regions[i].erased, 0.0, np.clip(regions[i].margin, -1.0, 1.0))
            seen |= ~regions[i].erased
    return {"consensus": (votes > 0).astype(np.int8), "consensus_erased": ~seen}


def merge_extractions(method: str, glob: Extraction, local: Extraction) -> Extraction:
    """Method "joint": the global carrier's reading first, then every local carrier's, renumbered;
    the consensus voted by the global carrier (its first reading; the second, as measured, like
    the local ones) and the marked-looking local ones. Detection corrects over all of them
    (:func:`detect_from`)."""
    regions = [replace(r, id=i) for i, r in enumerate((*glob.regions, *local.regions))]
    return Extraction(method=method, n_bits=glob.n_bits, regions=tuple(regions),
                      keyed=glob.keyed and local.keyed, scan_share=local.scan_share,
                      scan_skipped=local.scan_skipped,
                      **_consensus(regions, glob.n_bits, always=range(min(len(glob.regions), 1))))
