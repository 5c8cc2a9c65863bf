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
      ``B(c', β·R)``, both solved together (:func:`meshmark.balls.pair_fixed_point`). A length that
      survives scaling and cropping must come from the surface, and in a plane there is none: a
      local rule alone (areas, curvature) has no scale on flat parts. The distance between two
      fixed points does,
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
:class:`meshmark.surface.Geometry`; the sums over tapered balls and their fixed points (mean
shift, pairs, Newton) are :mod:`meshmark.balls`.
Finding local carriers blind (the extractor's search, and the embedder's choice) is
:mod:`meshmark.search`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from meshmark.balls import ball
from meshmark.surface import Geometry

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
