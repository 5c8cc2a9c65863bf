"""The method's parameters: one frozen dataclass, with the paper's defaults where the paper gives them."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from meshmark.errors import MeshmarkError

METHODS = ("salient", "global", "local", "joint")
VARIANTS = ("mean", "variance")
CENTRES = ("centroid", "seed", "anchor")
WEIGHTINGS = ("area", "count")
ORDERS = ("largest", "smallest")
#: α of eq. 11 when none is given. The local method's joint embedding converges reliably at 0.1 and
#: not at 0.2 (measured on spot_9511v: the pair fixed points drift 3× more per step and the vertex
#: displacement RMS triples, 0.039 % → 0.11 % of the diagonal); the others keep the paper's 0.2.
DEFAULT_STRENGTH = {"salient": 0.2, "global": 0.2, "local": 0.1, "joint": 0.2}
#: Method "joint": the local carriers are pushed to this share of ``strength`` (the global carrier
#: to all of it), so that one knob scales both and the default (0.2 → 0.1) keeps each part at the
#: strength its own method uses.
LOCAL_SHARE = 0.5
#: The default distortion bound (Hausdorff distance / bounding-box diagonal), see ``max_distortion``.
DEFAULT_MAX_DISTORTION = 0.002
#: The cost of a vertex move along the surface relative to one across it (``tangent_cost``) when
#: none is given, per method. 1 is Cho's radial move: the salient and global methods keep it, so that
#: they mean what the paper and Cho measured. Method joint's local carriers always move radially
#: (sliding them lost local carriers on CAD-like meshes, fandisk 5 → 4, casting 3 → 1, and 34 of
#: 480 crops); its global carrier slides at 0.1, which cuts the RMS surface distance by a third to a
#: half at the same strength and crops as many (docs/crop-carriers.md "Moves along the surface").
DEFAULT_TANGENT_COST = {"salient": 1.0, "global": 1.0, "local": 1.0, "joint": 0.1}
#: The RMS distortion budget when none is given (``max_rms`` "default"), per method, a fraction of
#: the diagonal. The default method's: 0.06 %, what Cho's global method writes at its default
#: strength on the shared meshes (0.049–0.057 %, docs/RD.md), above what the default writes on
#: every shared mesh and asset (0.023–0.039 %, docs/bench/distortion.txt; it varies with the payload
#: and key — fuze.obj 0.044 % with key "k" — which is why 0.04 % was not chosen), so that it changes none
#: of the measured figures and holds a mesh unlike them — where the default strength would move
#: the surface further — to no more than Cho's method would. A default budget is a target, not a
#: condition: where lowering the strength cannot meet it, the mark is written at the strength asked
#: for and the report says so (a budget the user gives is a condition). The paper's and Cho's
#: methods keep their strength as the only knob (they mean what was published).
DEFAULT_MAX_RMS = {"salient": None, "global": None, "local": None, "joint": 0.0006}


@dataclass(frozen=True)
class Params:
    """Everything that decides where and how the mark goes; embed and extract must use the same.

    Attributes
    ----------
    method : "salient" (the paper: salient points → geodesic Voronoi regions, the payload in every
        region), "global" (Cho et al. 2007: one region, the whole mesh), "local" (crop-resilient
        local carriers, :mod:`meshmark.carriers`, embedded jointly by :mod:`meshmark.embedding`)
        or "joint" (the default: Cho's whole-mesh carrier and the local carriers in one joint
        embedding — the global carrier keeps Cho's robustness to global attacks, the local ones
        survive crops; see :func:`meshmark.embedding.embed_local` and docs/RESULTS.md).
    n_bits : payload length N, one bit per bin (the paper: 64).
    strength : α of eq. 11: bin means are pushed to ½ ± α; None: the method's default
        (:data:`DEFAULT_STRENGTH`).
    variant : "mean" (Cho's method I, the paper's) or "variance" (Cho's method II).
    min_bin_count : bins with fewer vertices are erasures; a region needs ``n_bits * min_bin_count``
        vertices to be marked at all.
    n_regions : number of salient points (regions) asked of the detector; None: its default.
    saliency : extra keyword arguments for :func:`meshmark.saliency.salient_points` (e.g. ``t``, ``k``),
        as a tuple of (name, value) pairs so that the dataclass stays hashable.
    centre : "centroid" (weighted centroid of the region, the default), "seed" (the salient vertex) or
        "anchor" (the continuous ADF-weighted peak position, see ``regions._anchors``). Measured with
        ``meshmark bench --quick`` after switching this default: "anchor" reads smoothing better (6/6
        regions on all three meshes against 3–5/6) and cropping about as well, but its maximum
        displacement reaches 0.28 % of the diagonal on the paper meshes (0.4 % on bunny_npm, over the
        paper's 0.3 %) and ``benchmarks/bench_roundtrip.py`` found 87/90 regions clean (centroid:
        90/90), so it is not the default.
    weighting : "area" (bin statistics weighted by vertex area) or "count" (Cho's plain mean).
    analysis_smoothing : the salient points, regions and weights are found on the mesh smoothed by one
        implicit heat step of length this × √area (see :func:`meshmark.regions.analysis_positions`);
        the bins are read on the real positions. 0 disables.
    boundary_taper : vertices weigh ``clip((d2 − d1) / h, 0, 1)`` with d1, d2 the geodesic distances to
        the nearest and second-nearest seed and h this fraction of the region's mean d1, so that
        vertices that change region under small perturbations carry no weight; 0 disables.
    anchor_radius : radius (× √area) of the neighbourhood whose ADF-weighted centroid stands in for a
        salient vertex in the taper (see :func:`meshmark.regions._anchors`); 0 uses the vertex.
    range_quantiles : (lo, hi): ρ_min is the weighted mean of the lowest ``lo`` of the weight mass of
        the region's norms, ρ_max that of the highest ``1 − hi`` (tail means, continuous in the
        weights); (0, 1) is the paper's min/max.
    sync_search : at extraction, the norm range is searched within ± this many bin widths for the
        one that maximises the mark energy (see :func:`meshmark.histogram.synchronise`); 0 disables.
        Must stay below 1: shifting both ends by a whole bin gives the same bins renumbered.
    sync_centre : likewise for the region centre, within ± this many bin widths per axis
        (:func:`meshmark.histogram.synchronise_centre`); 0 disables.
    alternative_counts : extraction also reads the regions of the top n salient points for each of
        these n (see :func:`meshmark.watermark.extract_arrays`); () reads the default count only.
    sync_rounds : how many times the centre and range searches alternate.
    embed_passes : at most this many re-embeddings from the original, each using the regions, centres
        and ranges that extraction finds on the previous marked mesh, until every region reads back
        every bit.
    follow_passes : for this many passes the next one uses the geometry found on the marked mesh;
        after that the geometry is held and only failing bins are pushed harder.
    max_boost : bins that read back wrong (or weakly) are pushed harder in the next pass, up to this
        multiple of ``strength`` (and always below the variant's limit).
    false_positive_rate : detection threshold: chance that an unmarked mesh is detected.
    local_band : (lo, hi) radii, × the diagonal, of the local carriers' reading balls the
        embedder chooses; the extractor searches 0.7·lo … 1.7·hi of the suspect's own diagonal (a
        crop shrinks it), over ``local_reach`` for the pairs.
    local_reach : a local carrier's bins are read over this × the radius of its pair fixed point,
        and its axis, origin and range come from the pair's own ball (the core) alone
        (:func:`meshmark.carriers.local_carrier`): a crop that leaves the pair whole and takes part
        of the reading ball leaves the carrier's geometry exact and only removes vertices from its
        bins. 1, the default: the carrier is its pair ball, geometry from all of it. Several
        values, e.g. ``(2, 1)``: carriers of each reach, chosen in that order, each away from those
        chosen before (:func:`meshmark.joint._choose_local`); the extractor reads every pair at
        every reach whose radii hold it. Measured with ``python benchmarks/bench_crop.py --cuts 20
        --method joint --set local_reach=2,1`` against the default (docs/crop-carriers.md "Mixed
        reaches"): summed over the seven meshes 137 / 123 / 82 / 83 of 140 plane 10 / 30 / 50 % and
        ball crops detected against 139 / 108 / 57 / 60, but bunny lower on every kind (3 local
        carriers against 5: two reach-2 carriers stall short of their targets, one with bins
        1.8× as wide as the distortion bound, a prototype trace), detection 4–5× slower (5–14× the
        readings; the benchmark's uncut bunny 15.2 s against 3.3 s, most of it the pair search at
        the small pair radii only reach 2 reads), and the test suite ran 44 minutes beside the crop
        benchmark, the quick start's demo over its 10-minute limit: not the default until that
        search is faster and bunny keeps its carriers. Reach 2 alone (``--set local_reach=2``,
        10 crops) lost carriers and 10 % / 30 % cuts on bimba, casting and fandisk.
    local_separation : chosen local carriers' centres are at least this × the smaller reading
        radius apart.
        ``python benchmarks/bench_crop.py --cuts 5 --set local_separation=0.8`` against the default
        1.2 (both measured before the joint steps were damped): about the same crop survival,
        Hausdorff distance up to 0.50 % of the diagonal (fandisk) against ≤ 0.21 %; at 0.5
        (prototype, before the analysis surface) one vertex served five or more carriers and the
        joint solve did not converge.
    local_order : which stable carriers the embedder takes first, "largest" or "smallest" radius
        (then the most that stay separated, see :func:`meshmark.search.choose_carriers`). Smallest first
        was meant to pack more, smaller carriers, which crops leave whole more often; measured
        like for like it hardly matters: ``python benchmarks/bench_crop.py MESH --cuts 5 --method
        joint --set local_order=largest`` (plane 10/30/50 %, ball 50 %, of 5 each) gives bimba
        5/5/3/3 and fandisk 5/4/1/1, against 5/5/2/3 and 5/4/3/0 for smallest first (the same
        command at the default, one commit earlier in the search code: 3 grid phases instead
        of 1). An earlier pair of runs that seemed to show a large gain mixed in the fix of the
        global carrier's hold. The default stays "smallest" because the published figures were
        measured with it.
    max_distortion : the distortion bound, a fraction of the bounding-box diagonal: no vertex moves
        further than this, so the Hausdorff distance between the original and the marked surface
        (what Metro measures, the paper's distortion figure) never exceeds it — by construction, see
        :func:`meshmark.embedding.clip_moves`; embedding fails (nothing written) when the payload
        cannot be carried within it. None: no bound.
    max_rms : an RMS distortion budget, a fraction of the bounding-box diagonal (Metro's RMS surface
        distance between the original and the marked surface, the larger side, to first order:
        :func:`meshmark.metrics.moved_surface_rms`): the embedding lowers ``strength`` until the
        RMS is within it (see :func:`meshmark.watermark.embed_arrays`), and fails when the mark
        cannot be carried within it. None: no budget (``strength`` as given). "default": the
        method's, :data:`DEFAULT_MAX_RMS` (0.06 % for joint, none for the others), as a target
        (see :attr:`rms_budget`).
    local_smoothing : λ of the analysis surface ``(I − λQ) S = V`` on which local carriers are
        found and measured (:func:`meshmark.smoothing.analysis_surface`); bins are read on V.
    tangent_cost : how the embedding moves a vertex to change its norm by δ: the move x of least
        ``(n·x)² + τ |x − (n·x) n|²`` with ``u·x = δ`` (n the vertex normal, u the unit vector from
        the carrier's origin, τ this), see :func:`meshmark.embedding.move_directions`. 1 is Cho's
        radial move; below 1 the move turns along the surface, which the surface distance (Metro's
        RMS) and the face normals hardly see, while the vertex norms the detector reads change as
        much. It turns the moves of Cho's global carrier (methods global and joint) and of the
        salient method's regions; method joint's local carriers always move radially. Only the
        embedding uses it (a detector needs no setting). None: the method's default,
        :data:`DEFAULT_TANGENT_COST` (0.1 for joint, 1 for the others).
    bin_guard : methods joint and local: every norm the embedding writes stays this × the bin
        width inside its bin (a guard band, :func:`meshmark.histogram.embed_bits`), so that a
        vertex on a bin edge does not cross it when the extractor measures the carrier's origin or
        range a hair away from where the embedder did. 0 is Cho's map, which keeps the edges
        fixed. Measured (docs/crop-carriers.md "A guard band at the bin edges"). The salient and
        global methods use Cho's map as published.
    radius_scan : methods local and joint: when no carrier the pair search finds reads like a
        marked one (nor the global carrier), the extractor also scans the radii around every
        mean-shift fixed point for carriers whose partner ball a crop cut (:mod:`meshmark.scan`),
        with its own share of the false-positive budget
        (:data:`meshmark.detection.SCAN_SHARE`). Only the extractor uses it. False: the pair
        search alone, the whole budget to its readings.
    unpaired_carriers : methods local and joint, with ``radius_scan``: besides the pair carriers the
        embedder marks stable mean-shift modes at radii of its own choice, which only the radius
        scan finds again (a crop need leave only their own ball whole;
        :func:`meshmark.joint._choose_unpaired`, docs/crop-carriers.md "Unpaired carriers").
        Only the embedder uses it.
    """

    method: str = "joint"
    n_bits: int = 64
    strength: float | None = None
    variant: str = "mean"
    min_bin_count: int = 5
    n_regions: int | None = None
    saliency: tuple = field(default_factory=tuple)
    centre: str = "centroid"
    weighting: str = "area"
    analysis_smoothing: float = 0.01
    boundary_taper: float = 0.5
    anchor_radius: float = 0.02
    range_quantiles: tuple[float, float] = (0.02, 0.9)
    sync_search: float = 0.5
    sync_centre: float = 0.3
    sync_rounds: int = 2
    alternative_counts: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8)
    embed_passes: int = 10
    follow_passes: int = 3
    max_boost: float = 2.4
    false_positive_rate: float = 1e-6
    local_band: tuple[float, float] = (0.10, 0.22)
    local_separation: float = 1.2
    local_smoothing: float = 1.0
    local_order: str = "smallest"
    local_reach: float | tuple[float, ...] = 1.0
    max_distortion: float | None = DEFAULT_MAX_DISTORTION
    max_rms: float | str | None = "default"
    tangent_cost: float | None = None
    bin_guard: float = 0.05
    radius_scan: bool = True
    unpaired_carriers: bool = True

    def __post_init__(self):
        for name, allowed in (("method", METHODS), ("variant", VARIANTS), ("centre", CENTRES),
                              ("weighting", WEIGHTINGS), ("local_order", ORDERS)):
            if getattr(self, name) not in allowed:
                raise MeshmarkError(f"{name} must be one of {', '.join(allowed)}, "
                                    f"not {getattr(self, name)!r}")
        if self.strength is None:
            object.__setattr__(self, "strength", DEFAULT_STRENGTH[self.method])
        if self.tangent_cost is None:
            object.__setattr__(self, "tangent_cost", DEFAULT_TANGENT_COST[self.method])
        if self.method == "local" and self.tangent_cost != 1.0:
            raise MeshmarkError("tangent cost applies to the global carrier and regions; method "
                                "local's carriers move radially")
        if not (0.0 < float(self.tangent_cost) <= 1.0):
            raise MeshmarkError(f"tangent cost must lie in (0, 1], not {self.tangent_cost}")
        if not (isinstance(self.n_bits, int) and 1 <= self.n_bits <= 4096):
            raise MeshmarkError(f"bit count must be an integer in 1..4096, not {self.n_bits!r}")
        top = 0.5 if self.variant == "mean" else 1.0
        if not (0.0 < float(self.strength) < top):
            raise MeshmarkError(f"strength must lie in (0, {top}) for the {self.variant} variant, "
                                f"not {self.strength}")
        lo, hi = self.range_quantiles
        if not (0.0 <= lo < hi <= 1.0):
            raise MeshmarkError(f"range quantiles must satisfy 0 <= lo < hi <= 1, got {lo}, {hi}")
        if not (1.0 <= self.max_boost) or self.max_boost * self.strength >= top:
            raise MeshmarkError(f"max_boost × strength must stay below {top}")
        lo, hi = self.local_band
        if not (0.0 < lo < hi <= 1.0):
            raise MeshmarkError(f"local carrier band must satisfy 0 < lo < hi <= 1, got {lo}, {hi}")
        if not self.local_smoothing >= 0:
            raise MeshmarkError(f"local smoothing must be >= 0, not {self.local_smoothing}")
        if isinstance(self.local_reach, list):
            object.__setattr__(self, "local_reach", tuple(self.local_reach))
        try:
            reaches = self.reaches
        except (TypeError, ValueError):
            reaches = ()
        if not reaches or len(set(reaches)) != len(reaches) or not all(
                1.0 <= r <= 4.0 for r in reaches):
            raise MeshmarkError(f"local reach must be one or more distinct values in [1, 4], not "
                                f"{self.local_reach}")
        if not self.local_separation >= 0:
            raise MeshmarkError(f"local separation must be >= 0, not {self.local_separation}")
        if self.max_distortion is not None and not (0.0 < float(self.max_distortion) < 1.0):
            raise MeshmarkError(f"max distortion must lie in (0, 1) of the diagonal, not "
                                f"{self.max_distortion}")
        if self.max_rms is not None and self.max_rms != "default" and not (
                isinstance(self.max_rms, (int, float)) and 0.0 < float(self.max_rms) < 1.0):
            raise MeshmarkError(f"RMS budget must lie in (0, 1) of the diagonal, not {self.max_rms}")
        if not (0.0 <= float(self.bin_guard) < 0.25):
            raise MeshmarkError(f"bin guard must lie in [0, 0.25) of a bin width, not "
                                f"{self.bin_guard}")
        if self.n_regions is not None and self.n_regions < 1:
            raise MeshmarkError(f"region count must be positive, not {self.n_regions}")

    @property
    def reaches(self) -> tuple[float, ...]:
        """``local_reach`` as a tuple, in the embedder's order of preference."""
        r = self.local_reach
        return tuple(float(x) for x in r) if isinstance(r, (tuple, list)) else (float(r),)

    @property
    def rms_budget(self) -> tuple[float | None, bool]:
        """The RMS budget (a fraction of the diagonal, or None) and whether it is a condition:
        one the user set is (the embedding fails when it cannot be met); the method's default
        (``max_rms`` "default", :data:`DEFAULT_MAX_RMS`) is a target."""
        if isinstance(self.max_rms, str):
            return DEFAULT_MAX_RMS[self.method], False
        return (None if self.max_rms is None else float(self.max_rms)), True

    @property
    def carrier_strength(self) -> float:
        """α of the local carriers: ``strength`` for method "local", ``LOCAL_SHARE × strength``
        for "joint" (whose ``strength`` is the global carrier's)."""
        return self.strength * (LOCAL_SHARE if self.method == "joint" else 1.0)

    def move_limit(self, diagonal: float) -> float | None:
        """The largest vertex displacement the embedding may make on a mesh of this bounding-box
        diagonal (``max_distortion``, less 0.1 % so that rounding to float32 on writing keeps the
        bound); None when unbounded."""
        if self.max_distortion is None:
            return None
        return 0.999 * float(self.max_distortion) * diagonal

    @property
    def min_capacity(self) -> int:
        """Effective vertices a region or carrier needs to be marked: ``n_bits × min_bin_count``."""
        return self.n_bits * self.min_bin_count

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated). Changing the method without giving a
        strength (tangent cost) keeps one set by the user and moves a default one to the new
        method's."""
        if "method" in changes:
            for name, default in (("strength", DEFAULT_STRENGTH), ("tangent_cost",
                                                                  DEFAULT_TANGENT_COST)):
                if name not in changes and getattr(self, name) == default[self.method]:
                    changes[name] = None
        return replace(self, **changes)

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["saliency"] = dict(self.saliency)
        out["range_quantiles"] = list(self.range_quantiles)
        out["alternative_counts"] = list(self.alternative_counts)
        out["local_band"] = list(self.local_band)
        if isinstance(self.local_reach, (tuple, list)):
            out["local_reach"] = list(self.local_reach)
        return out
