"""Cho et al.'s vertex-norm histogram embedding (the paper's eq. 7–13), on one set of norms.

Everything here works on a 1-D array of vertex norms ``rho`` (distances from a centre) and knows nothing
about meshes: the watermark module chooses the vertices, the centre and the range.

Method I (mean, the paper's choice)
    The range ``[rho_min, rho_max]`` is cut into N equal bins (eq. 7–9); inside bin n the norms are
    normalised to ``[0, 1]`` (eq. 10); bit 1 pushes the bin's mean to at least ½ + α, bit 0 to at most
    ½ − α (eq. 11) by the monotone map ρ̃ ↦ ρ̃^k (k < 1 raises the mean, k > 1 lowers it); the result is
    mapped back (eq. 12). A bin is read by comparing its mean with ½ (eq. 13).
Method II (variance)
    Inside each bin the norms are mapped to ``[-1, 1]``; the second moment, 1/3 for a uniform
    distribution, is pushed to ≥ (1 + α)/3 for bit 1 and ≤ (1 − α)/3 for bit 0 by
    ρ̂ ↦ sign(ρ̂)·|ρ̂|^k, and read against 1/3. Kept for the comparison with Cho's paper.

Choices the paper leaves open, and why:

* **k solved, not walked by Δk steps.** The paper walks k by fixed steps Δk until the mean crosses its
  target, which overshoots by up to one step — extra distortion for nothing — and makes the cost
  depend on Δk. The bin mean is strictly monotone and smooth in log k, so a bracketed Newton solve on
  log k (:func:`_solve_exponents`, ~6 evaluations per bin where 60 halvings of a bisection were
  needed) lands on the target to ~1e-12 and always on the safe side of it.
* **Bins already past their target are left alone** (k = 1): the least distortion that carries the bit.
* **Optional weights.** Means may be weighted (the watermark uses per-vertex area) so that a bin's
  statistic describes the surface rather than its sampling, which is what survives re-meshing.
* **Sparse bins are erasures.** A bin whose effective count (Kish, (Σw)²/Σw²) is below ``min_count``
  carries no reliable bit: it is reported as an erasure at extraction, never guessed.
* Bins are half-open ``[lo, hi)`` with ``rho_max`` itself in the last bin; ρ̃ = 0 and ρ̃ = 1 are fixed
  points of the power map, so the range of a set is never changed by embedding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from meshmark.errors import MeshmarkError

#: the exponent is solved to this width of its bracket in log₂ k (a bin mean within ~1e-12 of
#: its target)
_LOGK_TOL = 1e-11
#: k is searched in [2**-_LOGK_SPAN, 2**_LOGK_SPAN].
_LOGK_SPAN = 12.0


@dataclass(frozen=True)
class BinReading:
    """What one set of norms says, bin by bin.

    Attributes
    ----------
    bits : (N,) int8 — 1 or 0 per bin; 0 as well where the bin is an erasure (see ``erased``).
    statistic : (N,) float — the bin mean (method I) or second moment (method II); NaN for erasures.
    margin : (N,) float — signed distance of the statistic from its decision level, scaled so that
        the embedding target sits at ±1 (``(mean − ½)/α``); 0 for erasures. Used for soft voting.
    counts : (N,) int — vertices per bin.
    erased : (N,) bool — bins too sparse to read.
    """

    bits: np.ndarray
    statistic: np.ndarray
    margin: np.ndarray
    counts: np.ndarray
    erased: np.ndarray

    @property
    def n_erasures(self) -> int:
        return int(self.erased.sum())


def bin_of(rho: np.ndarray, rho_min: float, rho_max: float, n_bins: int):
    """Bin index and in-bin normalised norm of every value (eq. 7–10).

    Parameters
    ----------
    rho : (n,) float — vertex norms.
    rho_min, rho_max : float — the range; values outside it get bin −1.
    n_bins : int — N.

    Returns
    -------
    index : (n,) int64 — bin n with ``rho_n,min <= rho < rho_n,max`` (eq. 7–9), ``rho_max`` in bin N−1,
        −1 outside the range.
    normalised : (n,) float64 — ``(rho − rho_n,min)/(rho_n,max − rho_n,min)`` (eq. 10), in [0, 1].
    """
    rho = np.asarray(rho, dtype=np.float64)
    width = (rho_max - rho_min) / n_bins
    if not np.isfinite(width) or width <= 0.0:
        raise MeshmarkError(f"empty norm range [{rho_min}, {rho_max}]: cannot form {n_bins} bins")
    scaled = (rho - rho_min) / width
    index = np.floor(scaled).astype(np.int64)
    index[rho == rho_max] = n_bins - 1
    outside = (rho < rho_min) | (rho > rho_max)
    index[outside] = -1
    normalised = np.clip(scaled - index, 0.0, 1.0)
    normalised[outside] = 0.0
    return index, normalised


def _weighted_bin_mean(values, index, weights, n_bins):
    inside = index >= 0
    w = weights[inside]
    num = np.bincount(index[inside], weights=values[inside] * w, minlength=n_bins)
    den = np.bincount(index[inside], weights=w, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def _prepare(rho, n_bits, rho_range, weights):
    rho = np.asarray(rho, dtype=np.float64)
    if rho.ndim != 1 or rho.size == 0 or not np.all(np.isfinite(rho)):
        raise MeshmarkError("vertex norms must be a non-empty finite 1-D array")
    if rho_range is None:
        rho_range = (float(rho.min()), float(rho.max()))
    weights = np.ones_like(rho) if weights is None else np.asarray(weights, dtype=np.float64)
    if weights.shape != rho.shape or np.any(weights < 0) or not np.all(np.isfinite(weights)):
        raise MeshmarkError("bin weights must be finite, non-negative and one per norm")
    index, normalised = bin_of(rho, rho_range[0], rho_range[1], n_bits)
    counts = np.bincount(index[index >= 0], minlength=n_bits)
    return rho, rho_range, weights, index, normalised, counts


def distinct_per_bin(rho, n_bits: int, rho_range: tuple[float, float], rtol: float = 1e-9):
    """How many distinct norms (equal within ``rtol`` × the range) each of the ``n_bits`` bins holds.

    Cho's map moves every vertex of a bin by a function of where it sits in the bin, so the bin's
    vertices must spread across it: a bin whose vertices all share one or two norms — the rings of
    a lathed, extruded or subdivided-primitive tessellation, every vertex of a sphere — cannot
    take a mark that survives its vertices being jostled, and an empty one not at all.
    """
    lo, hi = float(rho_range[0]), float(rho_range[1])
    index, _ = bin_of(rho, lo, hi, n_bits)
    inside = index >= 0
    key = np.round((np.asarray(rho, dtype=np.float64)[inside] - lo) / (rtol * (hi - lo)))
    pairs = np.unique(np.stack([index[inside].astype(np.float64), key]), axis=1)
    return np.bincount(pairs[0].astype(np.int64), minlength=n_bits)


def effective_counts(index, weights, n_bits) -> np.ndarray:
    """Kish's effective sample size (Σw)²/Σw² per bin: the count for unit weights, fewer when a few
    vertices carry most of the weight. A bin is read only when this reaches ``min_count``."""
    inside = index >= 0
    w = weights[inside]
    s1 = np.bincount(index[inside], weights=w, minlength=n_bits)
    s2 = np.bincount(index[inside], weights=w * w, minlength=n_bits)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s2 > 0, s1 * s1 / s2, 0.0)


def _to_signed(x):  # method II works on [-1, 1]
    return 2.0 * x - 1.0


def _power(x, k, variant):
    """The histogram map: ρ̃^k (method I) or sign(ρ̂)|ρ̂|^k on ρ̂ = 2ρ̃ − 1 (method II)."""
    if variant == "mean":
        return x**k
    s = _to_signed(x)
    return 0.5 * (np.sign(s) * np.abs(s) ** k + 1.0)


def _statistic(x, variant):
    return x if variant == "mean" else _to_signed(x) ** 2


def _levels(variant, strength):
    """(decision level, target for bit 1, target for bit 0) of eq. 11 / Cho's method II."""
    if variant == "mean":
        return 0.5, 0.5 + strength, 0.5 - strength
    if variant == "variance":
        third = 1.0 / 3.0
        return third, third * (1.0 + strength), third * (1.0 - strength)
    raise MeshmarkError(f"unknown histogram variant {variant!r} (use 'mean' or 'variance')")


@njit(cache=True)
def _solve_exponents(logs, members, start, weights, target, power, safe_high, span, tol,
                     clip_lo, clip_hi):
    """Per bin b, log₂ k solving ``Σ w·exp(power·k·L) / Σ w = target`` over its vertices
    ``members[start[b]:start[b + 1]]`` (L = the log of the in-bin value, so the sum is the bin's
    statistic, decreasing in k): Newton on log₂ k inside a bracket that every evaluation shrinks,
    bisection where Newton would leave it, and a last step of ``tol`` across the root so the
    bracket closes on both sides; then the bracket's end on the safe side. Each vertex's term
    ``exp(power·k·L)`` is clipped to ``[clip_lo, clip_hi]`` (the guard band, :func:`embed_bits`;
    0 and 1 clip nothing).
    """
    n_bits = start.size - 1
    ln2 = np.log(2.0)
    out = np.zeros(n_bits)
    for b in range(n_bits):
        a, e = start[b], start[b + 1]
        den = 0.0
        for t in range(a, e):
            den += weights[members[t]]
        lo, hi = -span, span
        if e > a and den > 0.0:
            u = 0.0
            for _ in range(200):
                k = 2.0 ** u
                f = 0.0
                df = 0.0
                for t in range(a, e):
                    i = members[t]
                    L = logs[i]
                    if L == -np.inf:
                        # a zero value stays zero for every k > 0: the guard's floor
                        f += weights[i] * clip_lo
                        continue
                    g = np.exp(power * k * L)
                    if g < clip_lo:
                        f += weights[i] * clip_lo
                        continue
                    if g > clip_hi:
                        f += weights[i] * clip_hi
                        continue
                    v = weights[i] * g
                    f += v
                    df += v * power * L
                f = f / den - target[b]
                df = df / den * k * ln2      # d/du of the statistic, u = log2 k (≤ 0)
                if f > 0.0:
                    lo = max(lo, u)
                else:
                    hi = min(hi, u)
                if hi - lo <= tol:
                    break
                un = u - f / df if df < 0.0 else np.nan
                if not (lo < un < hi):
                    un = 0.5 * (lo + hi)
                elif abs(un - u) < tol:
                    # converged: one step of tol across the root closes the bracket
                    un = min(max(u + (tol if f > 0.0 else -tol), lo + 0.5 * tol), hi - 0.5 * tol)
                u = un
        out[b] = lo if safe_high[b] else hi
    return out


def _clip_bounds(variant, guard):
    """The guard band as bounds on each vertex's term of the bin statistic: ρ̃ in [g, 1 − g]
    (method I), |ρ̂| ≤ 1 − 2g, so ρ̂² ≤ (1 − 2g)² (method II)."""
    if variant == "mean":
        return guard, 1.0 - guard
    return 0.0, (1.0 - 2.0 * guard) ** 2


def _exponents(x, index, weights, target, n_bits, variant, *, safe_high,
               guard: float = 0.0) -> np.ndarray:
    """Per bin, the exponent k of the in-bin map (eq. 11) that brings the bin's weighted statistic to
    ``target`` (it decreases as k grows), to ``_LOGK_TOL`` in log₂ k within ``2**±_LOGK_SPAN``.
    Where ``safe_high``, the end of the final bracket whose statistic is at or above the target is
    taken, elsewhere the one at or below it. Both statistics are a power of one in-bin value
    (the mean of ρ̃^k; the second moment of sign(ρ̂)|ρ̂|^k is the mean of |ρ̂|^2k), so the solve runs
    on its logarithm, computed once (:func:`_solve_exponents`)."""
    with np.errstate(divide="ignore"):
        logs = np.log(np.abs(_to_signed(x)) if variant != "mean" else x)
    inside = np.flatnonzero(index >= 0)
    members = inside[np.argsort(index[inside], kind="stable")]   # vertices grouped by bin
    start = np.searchsorted(index[members], np.arange(n_bits + 1))
    target = np.ascontiguousarray(np.broadcast_to(target, (n_bits,)), np.float64)
    safe_high = np.ascontiguousarray(np.broadcast_to(safe_high, (n_bits,)), np.bool_)
    log_k = _solve_exponents(np.ascontiguousarray(logs, np.float64), members, start,
                             np.ascontiguousarray(weights, np.float64), target,
                             1.0 if variant == "mean" else 2.0, safe_high, _LOGK_SPAN, _LOGK_TOL,
                             *_clip_bounds(variant, guard))
    return 2.0 ** log_k


def embed_bits(
    rho,
    bits,
    strength: float,
    *,
    rho_range: tuple[float, float] | None = None,
    weights=None,
    min_count: int = 5,
    variant: str = "mean",
    guard: float = 0.0,
):
    """Embed one bit per bin into a set of norms (eq. 7–12, Cho's method I or II).

    Parameters
    ----------
    rho : (n,) float — vertex norms.
    bits : (N,) array of 0/1 — one bit per bin, bin n carries ``bits[n]``.
    strength : float or (N,) floats — α of eq. 11 (per bin when an array), in (0, ½) for the mean
        variant, (0, 1) for the variance variant.
    rho_range : (float, float), optional — the range cut into bins; default ``(rho.min(), rho.max())``.
        Norms outside it are returned unchanged.
    weights : (n,) float, optional — per-norm weights of the bin statistics (default: all 1, Cho's count).
    min_count : int — bins with fewer norms are left unchanged (they will read as erasures).
    variant : {"mean", "variance"} — Cho's method I or II.
    guard : float in [0, ¼) — a guard band: in every bin that can be read, every marked norm ends
        at least ``guard`` × the bin width inside its bin's edges (the in-bin value clipped to
        ``[guard, 1 − guard]``; method II: ``|ρ̂| ≤ 1 − 2·guard``), and the exponents are solved
        for the clipped map. Cho's map keeps ρ̃ = 0 and 1 fixed, so vertices sitting on a bin edge
        stay there, and when the extractor's range or centre differs from the embedder's by a
        thousandth of a bin they cross it: on casting (a CAD mesh) the global carrier's lower range
        end moved by 1.5e-5 of the diagonal between two fixed-point steps (0.003 bin widths) and
        its worst bin margin jumped between 0.44 and −0.27, a 2-cycle. 0: Cho's map.

    Returns
    -------
    rho_marked : (n,) float64 — the new norms; each stays in its bin (the map is monotone in-bin).
    k : (N,) float64 — the exponent used in each bin (1 where no change was needed or possible).
    """
    bits = np.asarray(bits)
    n_bits = bits.size
    if n_bits == 0 or not np.all((bits == 0) | (bits == 1)):
        raise MeshmarkError("bits must be a non-empty array of 0/1")
    strength = np.broadcast_to(np.asarray(strength, dtype=np.float64), (n_bits,))
    level, hi, lo = _levels(variant, strength)
    if not np.all((0.0 < strength) & (strength < (0.5 if variant == "mean" else 1.0))):
        raise MeshmarkError(f"strength {strength.max()} out of range for the {variant} variant")
    if not (0.0 <= guard < 0.25):
        raise MeshmarkError(f"guard band must lie in [0, 0.25) of a bin, not {guard}")
    rho, (rmin, rmax), weights, index, x, counts = _prepare(rho, n_bits, rho_range, weights)

    target = np.where(bits == 1, hi, lo)
    current = _weighted_bin_mean(_statistic(x, variant), index, weights, n_bits)
    usable = effective_counts(index, weights, n_bits) >= min_count
    # Bins already on the right side of their target keep k = 1 (no distortion).
    need = usable & np.where(bits == 1, current < hi, current > lo)

    k = np.where(need, _exponents(x, index, weights, target, n_bits, variant,
                                  safe_high=bits == 1, guard=guard), 1.0)
    # with a guard band every readable bin is mapped (those past their target with k = 1: only
    # their vertices inside the band move)
    return _apply(rho, x, index, k, (usable if guard > 0 else need), rmin, rmax, n_bits, variant,
                  guard), k


def _apply(rho, x, index, k, need, rmin, rmax, n_bits, variant, guard: float = 0.0) -> np.ndarray:
    """The new norms: the in-bin map with exponent ``k`` on the bins in ``need`` (eq. 12), its
    in-bin values kept ``guard`` inside the bin's edges (:func:`embed_bits`)."""
    rho_new = rho.copy()
    width = (rmax - rmin) / n_bits
    moved = (index >= 0) & need[np.maximum(index, 0)]
    xm = _power(x[moved], k[index[moved]], variant)
    if guard > 0:
        if variant == "mean":
            xm = np.clip(xm, guard, 1.0 - guard)
        else:
            xm = 0.5 * (np.clip(_to_signed(xm), 2.0 * guard - 1.0, 1.0 - 2.0 * guard) + 1.0)
    rho_new[moved] = rmin + width * (index[moved] + xm)
    return rho_new


def flatten_bins(rho, n_bits: int, *, rho_range=None, weights=None, min_count: float = 5,
                 variant: str = "mean") -> np.ndarray:
    """A removal attack on eq. 11–13 (docs/SECURITY.md): every readable bin's statistic moved to
    the decision level (½ for the mean variant) by the same in-bin map the embedder uses, with the
    least change — what someone who knows the method and the bin layout, but not the key, does to
    erase every bit at once. Returns the new norms."""
    rho, (rmin, rmax), weights, index, x, _ = _prepare(rho, n_bits, rho_range, weights)
    level = _levels(variant, 0.1)[0]
    current = _weighted_bin_mean(_statistic(x, variant), index, weights, n_bits)
    need = (effective_counts(index, weights, n_bits) >= min_count) & np.isfinite(current)
    k = _exponents(x, index, weights, np.full(n_bits, level), n_bits, variant,
                   safe_high=current < level)
    return _apply(rho, x, index, np.where(need, k, 1.0), need, rmin, rmax, n_bits, variant)


def read_bits(
    rho,
    n_bits: int,
    *,
    rho_range: tuple[float, float] | None = None,
    weights=None,
    min_count: int = 5,
    variant: str = "mean",
    strength: float = 0.1,
) -> BinReading:
    """Read one bit per bin (eq. 13): the bin statistic above its level (½, or ⅓) reads 1.

    ``strength`` only scales :attr:`BinReading.margin`; it does not change the bits.
    """
    level, hi, _ = _levels(variant, strength)
    rho, _, weights, index, x, counts = _prepare(rho, n_bits, rho_range, weights)
    stat = _weighted_bin_mean(_statistic(x, variant), index, weights, n_bits)
    erased = (effective_counts(index, weights, n_bits) < min_count) | ~np.isfinite(stat)
    bits = np.where(erased, 0, stat > level).astype(np.int8)
    margin = np.where(erased, 0.0, (stat - level) / (hi - level))
    stat = np.where(erased, np.nan, stat)
    return BinReading(bits=bits, statistic=stat, margin=margin, counts=counts, erased=erased)


# --- blind resynchronisation of the range ------------------------------------------------------------


@njit(cache=True)
def _energy(rho, w, lo, hi, n_bits, min_count, cap, level, variance, sums, wsum, w2sum):
    """Mark energy Σ_n min(|s_n − level|, cap) of the norms ``rho`` cut into ``n_bits`` bins of
    ``[lo, hi]``; bins with an effective count below ``min_count`` count 0. ``sums``, ``wsum`` and
    ``w2sum`` are (n_bits,) scratch buffers, overwritten (preallocated by the caller's loop)."""
    width = (hi - lo) / n_bits
    sums[:] = 0.0
    wsum[:] = 0.0
    w2sum[:] = 0.0
    for k in range(rho.size):
        x = (rho[k] - lo) / width
        if x < 0.0 or x > n_bits:
            continue
        b = min(int(x), n_bits - 1)
        f = x - b
        if variance:
            f = (2.0 * f - 1.0) ** 2
        sums[b] += w[k] * f
        wsum[b] += w[k]
        w2sum[b] += w[k] * w[k]
    e = 0.0
    for b in range(n_bits):
        if wsum[b] > 0.0 and wsum[b] * wsum[b] >= min_count * w2sum[b]:
            e += min(abs(sums[b] / wsum[b] - level), cap)
    return e


@njit(cache=True)
def _prefix_sums(x, w):
    """Compensated (Kahan) prefix sums over sorted values: Σw, Σw·x, Σw², Σw·x² of the first k
    elements, k = 0..n (each (n + 1,)). Compensated so that a bin's sum, a difference of two
    prefixes, keeps its own relative precision however long the array."""
    n = x.size
    out = np.zeros((4, n + 1))
    comp = np.zeros(4)
    for k in range(n):
        terms = (w[k], w[k] * x[k], w[k] * w[k], w[k] * x[k] * x[k])
        for j in range(4):
            y = terms[j] - comp[j]
            t = out[j, k] + y
            comp[j] = (t - out[j, k]) - y
            out[j, k + 1] = t
    return out


@njit(cache=True, parallel=True)
def _sync_energy_sorted(xs, pre, lo0, hi0, du, dv, n_bits, min_count, cap, level, variance):
    """Mark energy (:func:`_energy`) of every candidate range ``[lo0 + du[i], hi0 + dv[j]]``
    (−1 for an empty one), from prefix sums over the sorted norms ``xs`` (:func:`_prefix_sums`):
    each bin's sums are a difference of two prefixes found by bisection, so a candidate range costs
    O(n_bits log n) instead of :func:`_energy`'s O(n). Norms and ranges are relative to the same
    origin (the caller subtracts the mean norm, so the prefixes of w·x stay small)."""
    out = np.empty((du.size, dv.size))
    n = xs.size
    for i in prange(du.size):
        for j in range(dv.size):
            lo = lo0 + du[i]
            hi = hi0 + dv[j]
            out[i, j] = -1.0
            if hi <= lo:
                continue
            width = (hi - lo) / n_bits
            e = 0.0
            a = np.searchsorted(xs, lo, side="left")
            for b in range(n_bits):
                top = lo + (b + 1) * width
                # the last bin keeps a norm at the range's top (x = n_bits), as _energy does
                z = np.searchsorted(xs, hi, side="right") if b == n_bits - 1 else \
                    np.searchsorted(xs, top, side="left")
                if z > n:
                    z = n
                s0 = pre[0, z] - pre[0, a]
                if s0 > 0.0 and s0 * s0 >= min_count * (pre[2, z] - pre[2, a]):
                    s1 = pre[1, z] - pre[1, a]
                    base = lo + b * width
                    if variance:
                        # f = (2(x − base)/width − 1)² = (α x + γ)²
                        al = 2.0 / width
                        ga = -2.0 * base / width - 1.0
                        sf = al * al * (pre[3, z] - pre[3, a]) + 2.0 * al * ga * s1 + ga * ga * s0
                    else:
                        sf = (s1 - base * s0) / width
                    e += min(abs(sf / s0 - level), cap)
                a = z
            out[i, j] = e
    return out


def synchronise(
    rho,
    n_bits: int,
    rho_range: tuple[float, float],
    *,
    search: float = 3.0,
    weights=None,
    min_count: int = 5,
    variant: str = "mean",
    strength: float = 0.1,
) -> tuple[float, float]:
    """Find the norm range a marked set was embedded with, blindly, near a first estimate.

    The extractor re-derives ``rho_range`` from the suspect mesh; after an attack (or the embedding's
    own shift of the region centre) its ends move, and a shift of the top end by a fraction e of the
    range moves bin n by e·n bin widths — at N = 64 a 0.2 % error already scrambles the upper bins.
    Marked bins sit at ``level ± strength`` while unmarked ones scatter around ``level``, so the
    range is searched that maximises the *mark energy* Σ_n min(|s_n − level|, 2α) — a statistic of
    magnitudes only, blind to the payload, so the bits it yields stay fair coins on unmarked meshes.
    Coarse grid (0.05 bin widths) over ±``search`` bin widths on both ends, then a fine grid (0.005);
    ties go to the candidate nearest the estimate. ``search`` must stay below 1: moving both ends by
    a whole bin width gives the same bins renumbered, with the same energy.

    Returns
    -------
    (rho_min, rho_max) : the synchronised range (the estimate itself when ``search`` is 0).
    """
    if search <= 0:
        return rho_range
    level, hi_t, _ = _levels(variant, strength)
    rho = np.ascontiguousarray(rho, dtype=np.float64)
    w = np.ones_like(rho) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    lo, hi = float(rho_range[0]), float(rho_range[1])
    width = (hi - lo) / n_bits
    cap = 2.0 * (hi_t - level)
    start = _energy(rho, w, lo, hi, n_bits, min_count, cap, level, variant == "variance",
                    np.zeros(n_bits), np.zeros(n_bits), np.zeros(n_bits))
    # The grid's candidates from prefix sums over the sorted norms (O(n_bits log n) each, not O(n):
    # the coarse grid has 121² candidates), relative to the mean norm.
    order = np.argsort(rho, kind="stable")
    mid = float(rho.mean())
    xs = rho[order] - mid
    pre = _prefix_sums(xs, w[order])
    lo0, hi0 = lo, hi
    for step, span in ((0.05, search), (0.005, 0.05)):
        offsets = np.arange(-span, span + step / 2, step) * width
        energy = _sync_energy_sorted(xs, pre, lo - mid, hi - mid, offsets, offsets, n_bits,
                                     min_count, cap, level, variant == "variance")
        # Tie-break towards the estimate: a penalty far below any real energy difference.
        penalty = 1e-9 * (offsets[:, None] ** 2 + offsets[None, :] ** 2) / width**2
        i, j = np.unravel_index(np.argmax(energy - penalty), energy.shape)
        lo, hi = lo + offsets[i], hi + offsets[j]
        best = energy[i, j]
    # Move only for a clear gain (half a bin's worth of energy): on an intact mark the estimate is
    # already on the plateau of maximal energy, and an argmax over a plateau would let rounding noise
    # (a rotated copy, say) pick a different point of it.
    return (lo, hi) if best >= start + 0.5 * (hi_t - level) else (lo0, hi0)


@njit(cache=True, parallel=True)
def _centre_energy(P, w, centres, lo, hi, n_bits, min_count, cap, level, variance):
    """Mark energy (:func:`_energy`) of the norms from each candidate centre (in parallel)."""
    out = np.empty(centres.shape[0])
    for c in prange(centres.shape[0]):
        rho = np.empty(P.shape[0])
        sums = np.zeros(n_bits)
        wsum = np.zeros(n_bits)
        w2sum = np.zeros(n_bits)
        for k in range(P.shape[0]):
            dx = P[k, 0] - centres[c, 0]
            dy = P[k, 1] - centres[c, 1]
            dz = P[k, 2] - centres[c, 2]
            rho[k] = np.sqrt(dx * dx + dy * dy + dz * dz)
        out[c] = _energy(rho, w, lo, hi, n_bits, min_count, cap, level, variance,
                         sums, wsum, w2sum)
    return out


def synchronise_centre(
    P,
    centre,
    n_bits: int,
    rho_range: tuple[float, float],
    *,
    search: float = 0.3,
    weights=None,
    min_count: int = 5,
    variant: str = "mean",
    strength: float = 0.1,
) -> np.ndarray:
    """Find, blindly, the centre a marked set of points was embedded around, near an estimate.

    Like :func:`synchronise` for the range: the centre is searched on a 7×7×7 grid within ±``search``
    bin widths along each principal axis of the points, then on a finer one around the best, for the
    largest mark energy. A centre
    off by a fraction of a bin width biases the norms of a curved patch (whose points all lie to one
    side of its centroid) by that much, which is enough to flip bins pushed to ½ ± α.
    """
    centre = np.asarray(centre, dtype=np.float64)
    if search <= 0:
        return centre
    level, hi_t, _ = _levels(variant, strength)
    P = np.ascontiguousarray(P, dtype=np.float64)
    w = np.ones(len(P)) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    lo, hi = float(rho_range[0]), float(rho_range[1])
    width = (hi - lo) / n_bits
    cap = 2.0 * (hi_t - level)
    axis = np.linspace(-1.0, 1.0, 7)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    # The grid's axes are the points' principal axes, so that a rotated copy is searched on the
    # rotated grid: the cube is symmetric under the sign flips and swaps PCA leaves open.
    Pc = P - (P * w[:, None]).sum(0) / w.sum()
    _, frame = np.linalg.eigh((Pc * w[:, None]).T @ Pc)
    grid = grid @ frame.T
    start = _centre_energy(P, w, centre[None, :], lo, hi, n_bits, min_count, cap, level,
                           variant == "variance")[0]
    best, best_energy = centre, start
    for span in (search, search / 3.0):
        cands = best + grid * span * width
        energy = _centre_energy(P, w, cands, lo, hi, n_bits, min_count, cap, level,
                                variant == "variance")
        penalty = 1e-9 * ((cands - centre) ** 2).sum(1) / width**2
        i = int(np.argmax(energy - penalty))
        best, best_energy = cands[i], energy[i]
    # As in `synchronise`: move only for a clear gain.
    return best if best_energy >= start + 0.5 * (hi_t - level) else centre
