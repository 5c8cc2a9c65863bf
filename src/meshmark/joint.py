"""The default method ``"joint"`` (and ``"local"``): local carriers, with Cho's global carrier,
chosen, embedded jointly and verified by the blind extractor.

Local carriers (:mod:`meshmark.carriers`, found by :mod:`meshmark.search`) survive crops; Cho's
whole-mesh carrier (read exactly as method ``"global"`` reads it, :mod:`meshmark.regional`) keeps
the robustness to attacks on the whole surface. :func:`embed_carriers` chooses the carriers, embeds
them in one joint solve (:func:`meshmark.embedding.embed_local`: the global carrier first, then held
while the local ones are pushed) and reports only the carriers the blind extractor finds on the
marked mesh, reads without a wrong bin and detects alone. :func:`extract_carriers` reads every
carrier the blind search finds; :func:`read_carriers` is the same reading without the key, for any
number of keys and payloads.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from meshmark.balls import ball_capacities, mean_shift
from meshmark.carriers import Carrier, local_carrier
from meshmark.detection import (
    MIN_DETECTABLE_BITS,
    SCAN_WHEN_BELOW,
    Detection,
    Extraction,
    LocalReading,
    detect_from,
    local_extraction,
    merge_extractions,
    payload_bits,
    read_local,
    read_scanned,
    reading_energy,
    same_carrier,
    scan_share,
    search_for,
)
from meshmark.embedding import CarrierSpec, EmbedReport, RegionReport, embed_local
from meshmark.errors import MeshmarkError
from meshmark.histogram import bin_of, effective_counts
from meshmark.mesh import surface_diagonal
from meshmark.params import Params
from meshmark.payload import to_hex
from meshmark.regional import (
    analyse,
    bound_note,
    extract_regions,
    read_region,
    ring_note,
    whole_capacity,
)
from meshmark.regions import Progress, analyse_partitions, global_region
from meshmark.scan import scan_search, scan_starts
from meshmark.search import choose_carriers, find_pairs, most_separated, readable_floor
from meshmark.smoothing import Smoother, analysis_surface
from meshmark.surface import geometry


def global_params(params: Params) -> Params:
    """The parameters of the global carrier inside method "joint": Cho's, at ``params.strength``."""
    return params.replace(method="global", strength=params.strength)


def too_small(params: Params, held: float) -> str:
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


def _global_measure(F, params: Params):
    """``V -> Carrier``: Cho's whole-mesh carrier exactly as method "global" measures it (its
    region, area weights, centroid and tail-mean range, :func:`meshmark.regions.analyse`)."""
    gp = global_params(params)
    F = np.ascontiguousarray(F, dtype=np.int64)
    referenced = np.unique(F)

    def measure(V):
        # the faces are checked and their vertices sorted once, not at every joint step
        (reg,) = global_region(np.asarray(V, dtype=np.float64), F, gp, referenced=referenced)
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


#: Jittered restarts of an unpaired carrier's mean shift (× its radius), and the share of them that
#: must come back to it (as :func:`meshmark.search.pair_stability` asks of a pair).
UNPAIRED_JITTER = 0.3
UNPAIRED_STABILITY = 0.875
#: A candidate one plain mean shift moves by this × its radius or more is not a fixed point and
#: is not restarted. Measured on the eight shared meshes (bunny, spot, elephant, bimba, casting,
#: fandisk, dragon, igea; /tmp/p22/unp.py): every candidate that passed the restarts moved by at most
#: 2.1e-6 R; igea's 230 candidates are mostly crawling (206 moved ≥ 1e-6 R, none of them passed)
#: and their restarts took 17 s of a 64 s embedding.
UNPAIRED_STEP = 1e-5
#: The grids of radii unpaired carriers are chosen at (× the scan's; the scan covers every radius
#: between). Adding the grid shifted by half a step (1.12) was measured and dropped: a prototype
#: bound (whole balls left by the crop benchmark's crops) promised bimba 16 → 18 and fandisk
#: 17 → 18 of 20 50 % cuts, but the crop benchmark itself (commit 3509162, /tmp/p20/crop-phases.txt)
#: read the same on spot, elephant, bimba, casting and fandisk and lost 2 of bunny's ball crops
#: (18 → 16): smallest first, the shifted radii replaced larger carriers instead of adding some.
UNPAIRED_PHASES = (1.0,)


def _choose_unpaired(geom, params: Params, specs: list[CarrierSpec],
                     progress: Progress = None) -> list[CarrierSpec]:
    """Unpaired carriers to mark beside the pair carriers ``specs`` (:class:`CarrierSpec` with
    ``paired`` False): mean-shift fixed points ``c`` of ``B(c, r)`` at the radii ``r`` of the radius
    scan's grid within the band (:data:`UNPAIRED_PHASES`) — the modes the scan follows
    (:func:`meshmark.scan.scan_starts`) —
    that come back from jittered restarts, hold the payload with the same margins as a pair
    carrier, and keep ``local_separation`` × the smaller radius from every carrier chosen; the
    most such, smallest radius first.

    Why: a pair carrier needs a crop to leave two balls whole, its own and its partner's, and
    stable pair fixed points are few (3–6 per shared mesh in the band). The radius scan finds a
    carrier from its own ball alone, by its mark energy, at any radius; so any stable mode can
    carry the payload. Measured before building (docs/crop-carriers.md "Unpaired carriers"): on
    the crop benchmark's crops, whether some marked carrier's own ball survives whole predicts
    detection; with the scan grid's modes added (2–9 per mesh, before the stability and bin
    checks) some ball survives 14–20 of 20 50 % cuts on every mesh (pair carriers alone: 5–20)."""
    D = geom.diagonal
    lo, hi = (x * D for x in params.local_band)
    search = scan_search(search_for(params.local_band, params.reaches), params.local_band)
    need = 1.1 * params.min_capacity   # the pair carriers' margin over what the extractor needs
    Cs, rs = [], []
    for f in UNPAIRED_PHASES:
        # the points 300 plain shifts settle on, as when this choice was measured: with the
        # scan's Newton starts, modes that plain shifts leave crawling become candidates, and on
        # bimba one of them displaced a larger carrier and then failed verification (the crop
        # benchmark's 50 % cuts 15 -> 14 of 20); the scan still follows every carrier chosen
        C, r = scan_starts(geom, replace(search, radius_min=search.radius_min * f,
                                         radius_max=search.radius_max * f), min_capacity=need,
                           shifts=300)
        take = (r >= lo * (1 - 1e-9)) & (r < hi)
        Cs.append(C[take])
        rs.append(r[take])
    C, r = np.concatenate(Cs), np.concatenate(rs)
    if len(C) == 0:
        return []
    if progress:
        progress(f"checking {len(C)} unpaired candidates")
    cap, _ = ball_capacities(geom, C, r, taper_start=search.taper_start)
    keep = cap >= need
    C, r = C[keep], r[keep]
    # restarts: each mode from points UNPAIRED_JITTER·r away in random directions
    rng = np.random.default_rng(0)
    trials = 8
    u = rng.normal(size=(len(C), trials, 3))
    u /= np.linalg.norm(u, axis=2)[..., None]
    back = np.zeros(len(C))
    for level in np.unique(r):   # one batched solve per radius of the grid
        at = np.flatnonzero(r == level)
        # only fixed points can pass: a start one plain shift moves by UNPAIRED_STEP·r or more is
        # still crawling (ill-conditioned patches, where 300 shifts do not converge), and its
        # restarts would run their 300 shifts on the mesh for nothing
        moved = np.linalg.norm(mean_shift(geom, C[at], float(level), taper_start=search.taper_start,
                                          tol=0.0, iters=1) - C[at], axis=1)
        at = at[moved < UNPAIRED_STEP * level]
        if at.size == 0:
            continue
        ends = mean_shift(geom, (C[at, None] + UNPAIRED_JITTER * level * u[at]).reshape(-1, 3),
                          float(level), taper_start=search.taper_start, tol=1e-9, iters=300)
        back[at] = (np.linalg.norm(ends.reshape(len(at), trials, 3) - C[at, None], axis=2)
                    < 1e-4 * level).mean(axis=1)
    keep = back >= UNPAIRED_STABILITY
    C, r = C[keep], r[keep]
    # readable bins: detected alone among the scan's readings, at its share of the budget (the
    # scan reads the best carrier of every fixed point it refines, at its energy's sign: 10–30 on
    # the crop benchmark's crops; counted here as twice every candidate)
    floor = readable_floor(2 * (len(specs) + len(C)), params.n_bits,
                           params.false_positive_rate * scan_share(params))
    ok = []
    for i in range(len(C)):
        car = local_carrier(geom, C[i], C[i], float(r[i]), taper_start=search.taper_start,
                            range_quantiles=params.range_quantiles)
        index, _ = bin_of(car.norms(geom.V), *car.rho_range, params.n_bits)
        ok.append(int((effective_counts(index, car.weights, params.n_bits)
                       >= 1.1 * params.min_bin_count).sum()) >= floor)
    C, r = C[np.asarray(ok, bool)], r[np.asarray(ok, bool)]
    # clear of the pair carriers (reading radii), then the most of them, smallest first
    sep = params.local_separation
    if specs:
        pc = np.array([s.centre for s in specs])
        pr = np.array([s.radius * s.reach for s in specs])
        d = np.linalg.norm(C[:, None] - pc[None], axis=2)
        clear = ~(d <= sep * np.minimum(r[:, None], pr[None])).any(axis=1)
        C, r = C[clear], r[clear]
    order = np.argsort(r, kind="stable")
    C, r = C[order], r[order]
    d = np.linalg.norm(C[:, None] - C[None], axis=2)
    conflict = d <= sep * np.minimum(r[:, None], r[None])
    np.fill_diagonal(conflict, False)
    return [CarrierSpec(C[i], C[i], float(r[i]), 1.0, paired=False)
            for i in most_separated(conflict)]


def _prefixed(progress: Progress, prefix: str):
    """``progress`` with every stage prefixed (None stays None)."""
    return None if progress is None else (lambda stage: progress(f"{prefix}: {stage}"))


def _choose_local(geom, params: Params, progress: Progress = None) -> list[CarrierSpec]:
    """The local carriers to mark: stable pair fixed points of the band, separated, each holding
    the payload with a margin. Small meshes get fewer, larger carriers before they fail: when no
    carrier of the band holds the payload, the larger radii the extractor searches anyway (up to
    1.7 × the band's top) are tried — an uncut suspect still has them; a cut one, less often.
    With several reaches (``Params.local_reach``) the carriers of each are chosen in turn, in the
    order given, each kept as far from those chosen before (reading radii) as from its own; the
    larger radii only when none was found. Every carrier must hold enough readable bins to be
    detected alone among the readings of its reach the extractor will make, at that reach's share
    of the false-positive budget (:func:`readable_floor`)."""
    search = search_for(params.local_band, params.reaches)
    say = _prefixed(progress, "finding local carriers")
    c, p, R = find_pairs(geom, search, min_vertices=params.min_capacity, progress=say)
    # what a carrier must be detected among: the extractor reads every pair at every reach whose
    # radii hold it and whose reading ball can hold the payload (counted here by vertices, not
    # effective ones: about twice the readings, measured on casting and bunny); each reach's
    # readings share 1/groups of the budget (detection.budget_groups; the global carrier is one);
    # each pair is read at both signs of its axis (detection.read_local)
    n_groups = len(params.reaches) + (params.method == "joint")
    floors = {reach: readable_floor(
        2 * n_groups * int((ball_capacities(geom, c[take], reach * R[take])[1]
                            >= params.min_capacity).sum()),
        params.n_bits, params.false_positive_rate)
        for reach, take in search.readings(R, geom.diagonal)}
    specs: list[CarrierSpec] = []
    searched: dict = {}   # the shifted searches, the same for every reach
    for reach in params.reaches:
        lo, hi = (x / reach for x in params.local_band)   # pair radii
        # chosen carriers' reading radii in this reach's pair units
        avoid = (np.array([s.centre for s in specs]).reshape(-1, 3),
                 np.array([s.radius * s.reach / reach for s in specs]))
        bands = [(lo, hi)]
        if not specs and reach == params.reaches[-1]:
            # larger carriers only when no reach found any of the band (a small mesh)
            bands.append((hi, search.pair_radii(reach)[1] / 1.05))
        for band in bands:
            # a margin over what the extractor requires: the capacity moves with the mark
            sel = choose_carriers(geom, c, p, R, search, radius_band=band,
                                  separation=params.local_separation * reach,
                                  order=params.local_order, reach=reach, avoid=avoid,
                                  min_capacity=1.1 * params.min_capacity, min_search_stability=1.0,
                                  min_bins=floors[reach], n_bins=params.n_bits,
                                  min_bin_count=1.1 * params.min_bin_count, progress=say,
                                  searched=searched)
            if len(sel):
                specs += [CarrierSpec(c[i], p[i], float(R[i]), reach) for i in sel]
                break
    return specs


def embed_carriers(V0, F, bits, bin_bits, key, params: Params, progress: Progress,
                   chosen: list[CarrierSpec] | None = None, store=None):
    """Choose local carriers, embed them (with Cho's global carrier for method "joint") jointly,
    and verify with the blind extractor itself: a carrier is reported marked only when the
    extractor finds it on the marked mesh, reads no bin wrong, and detects the payload in it
    alone (the correction over all readings included). ``chosen``: the local carriers, when a
    previous attempt on the same mesh chose them (the choice does not depend on how moves turn).
    ``store``: the positions as the output file holds them (:func:`meshmark.watermark.embed_arrays`);
    the verification reads those, and they are what is returned."""
    joint = params.method == "joint"
    # one Smoother for the first analysis surface and every step of the embedding
    smoother = Smoother(F, len(V0), params.local_smoothing)
    geom = geometry(analysis_surface(V0, F, params.local_smoothing, smoother=smoother), F)
    search = search_for(params.local_band, params.reaches)
    if chosen is None:
        if progress:
            progress("finding local carriers")
        specs = _choose_local(geom, params, progress)
        if params.unpaired_carriers and scan_share(params):
            specs += _choose_unpaired(geom, params, specs, _prefixed(progress,
                                                                     "finding local carriers"))
    else:
        specs = list(chosen)
    lo = params.local_band[0]
    diag = surface_diagonal(V0, F)
    limit = params.move_limit(diag)
    measure_global = _global_measure(F, params) if joint else None
    held = whole_capacity(V0, F, params) if joint else 0.0
    if joint and held < params.min_capacity:
        measure_global = None  # too small for the global carrier: the local ones alone, if any
        if not specs:
            raise MeshmarkError(too_small(params, held) + ring_note(V0, F, params))
    with_global = measure_global is not None
    if not specs and not with_global:
        raise MeshmarkError(
            f"mesh too small or too irregular to hold {params.n_bits} bits in local carriers: no "
            f"stable carrier of radius {lo:g}-{1.7 * params.local_band[1] / 1.05:.3g} x the "
            f"diagonal holds {params.min_capacity} vertices ({params.min_bin_count} per bin); "
            f"try --method global")
    if progress:
        progress(f"embedding {len(specs)} local carriers"
                 + (" and the global one" if with_global else ""))

    def attempt(chosen):
        res = embed_local(V0, F, bin_bits, chosen, strength=params.carrier_strength,
                          min_count=params.min_bin_count, variant=params.variant,
                          gamma=search.gamma, beta=search.beta, taper_start=search.taper_start,
                          range_quantiles=params.range_quantiles, smoothing=params.local_smoothing,
                          geom0=geom, smoother=smoother, global_carrier=measure_global,
                          global_strength=params.strength, progress=progress, max_move=limit,
                          tangent_cost=params.tangent_cost, guard=params.bin_guard,
                          **(_JOINT_STEPS if with_global else {}))
        marked, vgeom = res.V, res.geom
        if store is not None:
            marked = np.asarray(store(res.V), dtype=np.float64)
            if not np.array_equal(marked, res.V):
                # what the file holds (float32 …) is read, on its own analysis surface
                vgeom = geometry(analysis_surface(marked, F, params.local_smoothing,
                                                  smoother=smoother), F)
        if progress:
            progress("verifying with the blind extractor")
        found = _read_local(marked, F, params, geom=vgeom,
                            progress=_prefixed(progress, "verifying with the blind extractor"))
        unpaired = [s.centre for s in res.specs if not s.paired]
        if unpaired:
            # unpaired carriers are found by the radius scan alone: run it as the extractor does
            # on a crop that took every pair (its readings in their own budget group), on the
            # modes near them (each mode is followed on its own: these are what it would read)
            if progress:
                progress("verifying with the blind extractor: scanning radii")
            found = found + _read_scanned(marked, F, params, vgeom, near=np.array(unpaired))
        ext = local_extraction(found, key, params)
        glob = extract_global(marked, F, key, params) if with_global else None
        if glob is not None:
            ext = merge_extractions(params.method, glob, ext)
        det = detect_from(ext, bits, params)
        reports = []
        n_glob = 0 if glob is None else len(glob.regions)
        global_found = any(det.regions[i].detected for i in range(n_glob))
        clean = [g for i, g in enumerate(glob.regions if glob else ())  # payload order, key undone
                 if det.regions[i].detected and not (~g.erased & (g.bits != bits)).any()]
        if clean:   # either reading of the global carrier (synchronised, as measured)
            g = clean[0]
            reports.append(RegionReport(
                id=0, seed_vertex=-1, n_vertices=g.n_vertices, marked=True,
                bits_read_back=int((~g.erased).sum()), erasures=g.erasures, errors=0,
                kind="global"))
        offset = n_glob
        tol = 1e-6 * geom.diagonal
        for spec in res.specs:
            # the embedder marks the winding's sign (the extractor reads both)
            j = next((j for j, f in enumerate(found) if not f.mirrored and (
                same_carrier(f.spec, spec, tol) if spec.paired else
                f.scanned and _same_unpaired(f.spec, spec))), None)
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
                radius=float(found[j].spec.radius), reach=float(found[j].spec.reach),
                paired=spec.paired))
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
    if not reports and params.tangent_cost < 1.0:
        # Slides are up to (1 + τ)/(2√τ) × the radial move and are clipped to the triangle heights
        # and the distortion bound first; on a coarse mesh that can leave the mark short where
        # Cho's radial move carries it (fuze.obj, 502 vertices, while the global carrier's hold
        # rows slid too). Then the radial move (the report states the tangent cost used).
        if progress:
            progress("moves along the surface could not carry the mark: moving radially")
        return embed_carriers(V0, F, bits, bin_bits, key, params.replace(tangent_cost=1.0),
                              progress, chosen=specs, store=store)
    if not reports:
        what = "any carrier" if with_global else "any local carrier"
        hint = "" if joint else "; try --method joint or global"
        raise MeshmarkError(
            f"could not mark {what} so that the blind extractor finds it ({len(specs)} local "
            f"tried{', and the global one' if with_global else ''}"
            f"{bound_note(params, marked, V0, limit)})"
            f"{ring_note(V0, F, params) if with_global else ''}; nothing written{hint}")
    report = EmbedReport(
        method=params.method, n_bits=params.n_bits, strength=params.strength, payload=to_hex(bits),
        passes=res.steps, regions=tuple(reports),
        max_displacement=float(np.linalg.norm(marked - V0, axis=1).max()), bbox_diagonal=diag,
        n_tried=len(specs) + with_global, max_distortion=params.max_distortion,
        tangent_cost=params.tangent_cost,
    )
    return marked, report


def _read_local(V, F, params: Params, geom=None, progress: Progress = None) -> list[LocalReading]:
    """Every local carrier the blind search finds and its bins (key not applied), as the
    extractor reads them: :func:`meshmark.detection.read_local` with ``params``."""
    return read_local(V, F, params.n_bits, search_for(params.local_band, params.reaches),
                      min_count=params.min_bin_count, variant=params.variant,
                      strength=params.carrier_strength, range_quantiles=params.range_quantiles,
                      smoothing=params.local_smoothing, min_capacity=params.min_capacity,
                      geom=geom, progress=progress)


def _read_found(V, F, params: Params, energies=(), progress: Progress = None, decided=None
                ) -> tuple[list[LocalReading], bool]:
    """The pair search's readings (:func:`_read_local`) and, when none of them nor any reading
    whose mark energies are ``energies`` (the global carrier's) looks marked, the radius scan's
    (:func:`meshmark.detection.read_scanned`, ``Params.radius_scan``) — one analysis surface for
    both. The rule is key- and payload-blind, so the extraction stays one function of the mesh.

    ``decided``: called with the readings before the scan; when it returns True the scan is
    skipped (the detector's short cut, :func:`extract_carriers`). Returns ``(readings, skipped)``.
    """
    geom = geometry(analysis_surface(V, F, params.local_smoothing), F)
    found = _read_local(V, F, params, geom=geom, progress=progress)
    if not scan_share(params):
        return found, False
    best = max([*energies, *(reading_energy(f.reading.margin, f.reading.erased) for f in found)],
               default=0.0)
    if best >= SCAN_WHEN_BELOW:
        return found, False
    if decided is not None and decided(found):
        return found, True
    if progress:
        progress("scanning radii for carriers whose partner was cut")
    return found + _read_scanned(V, F, params, geom), False


def _read_scanned(V, F, params: Params, geom, near=None) -> list[LocalReading]:
    """The radius scan's readings with ``params`` (:func:`meshmark.detection.read_scanned`;
    ``near``: only the modes near these centres)."""
    search = scan_search(search_for(params.local_band, params.reaches), params.local_band)
    return read_scanned(V, F, params.n_bits, search, min_count=params.min_bin_count,
                        variant=params.variant, strength=params.carrier_strength,
                        range_quantiles=params.range_quantiles,
                        min_capacity=params.min_capacity, geom=geom, near=near)


#: An unpaired carrier is the one the scan found when their centres and radii agree to this × its
#: radius. The scan refines the radius in steps of 0.025 % (scan.FINE_STEP) around its energy's
#: peak, which can be flat over several steps: at 1e-3 a bimba carrier the scan read with 0 wrong
#: bins of 53, 1.1e-3 R off its radius, was not reported (carriers are ≥ 1.2 R apart).
UNPAIRED_MATCH = 3e-3


def _same_unpaired(found: CarrierSpec, spec: CarrierSpec) -> bool:
    tol = UNPAIRED_MATCH * spec.radius
    return bool(np.linalg.norm(found.centre - spec.centre) < tol
                and abs(found.radius - spec.radius) < tol)


def _unsynchronised(params: Params) -> Params | None:
    """Method "joint"'s second reading of the global carrier: at the centre and norm range the
    suspect itself gives (area-weighted centroid, tail means), without the synchronisation search
    (:func:`meshmark.histogram.synchronise`, :func:`~meshmark.histogram.synchronise_centre`);
    None when the first reading does not search either (the two would be the same).

    Why both. The search maximises the *mark energy* Σ min(|s − ½|, 2α), blind to the payload. On
    a mesh whose vertices sit on few distinct norms — the rings of a lathed, extruded or
    subdivided-primitive tessellation — a range or centre that puts a ring on a bin edge drives
    that bin's mean to 0 or 1, so after 0.1 % noise the search prefers such a spurious range: a
    subdivided cube (6k vertices, two distinct norms per bin) marked by the default read 0.44
    synchronised and 1.00 as measured; a torus re-meshed by MeshLab (rings of 120 vertices) could
    be marked only with neither search. On the shared meshes the search is what carries the global
    carrier through most smoothing (bimba after 10 steps: 1.00 against 0.41), but the reading as
    measured is the better one after some attacks (fandisk, 3 Taubin steps: 0.76 against 0.50;
    spot, 50 smoothing steps: 0.75 against 0.59). Detection takes both, corrected as two readings
    of the global carrier's share of the budget (:func:`meshmark.detection.budget_groups`) — or
    as one where the search did not move (the two readings the same bins: the count of readings
    depends on the mesh alone, never on the key or payload, as the local carriers' does)."""
    if params.sync_search <= 0 and params.sync_centre <= 0:
        return None
    return params.replace(sync_search=0.0, sync_centre=0.0)


def _same_reading(a, b) -> bool:
    """Two readings of the same bins (one of them is then not read again)."""
    return bool(np.array_equal(a.erased, b.erased) and np.array_equal(a.margin, b.margin))


def extract_global(V, F, key, params: Params) -> Extraction:
    """The global carrier's readings inside method "joint": method "global"'s extraction (centre and
    range synchronised), then the same carrier read as measured (:func:`_unsynchronised`,
    ``partition`` 1)."""
    gp = global_params(params)
    parts = analyse_partitions(V, F, gp, counts=list(gp.alternative_counts))
    ext = extract_regions(V, F, key, gp, parts=parts)
    regions = [replace(r, kind="global") for r in ext.regions]
    plain = _unsynchronised(gp)
    if plain is not None:
        regions += [replace(r, id=len(regions) + i, kind="global", partition=1)
                    for i, r in enumerate(extract_regions(V, F, key, plain, parts=parts).regions)
                    if not _same_reading(r, regions[0])]
    return replace(ext, regions=tuple(regions))


def extract_carriers(V, F, key, params: Params, progress: Progress, until=None) -> Extraction:
    """Every carrier's reading under ``key``: the global carrier (method "joint"), the pair
    search's local carriers and, where the rule of :func:`_read_found` asks, the radius scan's.

    ``until``: a test of an extraction (the detector's decision for a payload). When it already
    holds on the readings before the radius scan, the scan is skipped and the extraction says so
    (``scan_skipped``). The decision cannot change: the scan's readings have a budget share of
    their own, set aside whether they are read or not (:func:`meshmark.detection.budget_groups`),
    so no other reading's corrected p-value depends on them, and a detected reading stays
    detected. Only the scan's own readings go unlisted — on a large mesh the scan costs more
    than the rest of the detection (igea marked, after 0.1 % noise: the scan alone 29 s in
    process, the whole ``meshmark detect`` 7.3 s without it; docs/speed.md "Session 22")."""
    glob = None
    if params.method == "joint":
        if progress:
            progress("reading the global carrier")
        glob = extract_global(V, F, key, params)
    energies = [reading_energy(r.margin, r.erased) for r in glob.regions] if glob else []

    def combined(found, skipped=False):
        ext = replace(local_extraction(found, key, params), scan_skipped=skipped)
        return ext if glob is None else merge_extractions(params.method, glob, ext)

    decided = None if until is None else (lambda found: bool(until(combined(found))))
    found, skipped = _read_found(V, F, params, energies,
                                 progress=_prefixed(progress, "finding local carriers"),
                                 decided=decided)
    return combined(found, skipped)


def read_carriers(V, F, params: Params = Params()) -> list[LocalReading]:
    """Every reading of method "joint" on (V, F) in bin order, key not applied: the global
    carrier first (its centre and range synchronised as the detector does), then every local
    carrier the blind search finds. The key only masks and permutes bits, so one call serves any
    number of keys and payloads (:func:`decide_readings`) — the wrong-key and key-search
    benchmarks, and an adversary's view of the mark (docs/SECURITY.md)."""
    gp = global_params(params)
    (reg,) = analyse(V, F, gp)
    glob = []
    for q in (gp, _unsynchronised(gp)):
        if q is None:
            continue
        r, at = read_region(V, reg, q)
        if not glob or not _same_reading(r, glob[0].reading):
            glob.append(LocalReading(CarrierSpec(at.centre, at.centre, float("inf")),
                                     int(reg.vertices.size), r))
    found, _ = _read_found(V, F, params, [reading_energy(g.reading.margin, g.reading.erased)
                                          for g in glob])
    return [*glob, *found]


def decide_readings(found: list[LocalReading], key: str | None, payload,
                    params: Params = Params()) -> Detection:
    """The detector's decision on readings from :func:`read_carriers` under ``key``."""
    ext = local_extraction(found, key, params)
    n = next((i for i, f in enumerate(found) if np.isfinite(f.spec.radius)), len(found))
    regions = (*(replace(r, kind="global", partition=i) for i, r in enumerate(ext.regions[:n])),
               *ext.regions[n:])
    return detect_from(replace(ext, regions=regions), payload_bits(payload, params), params)
