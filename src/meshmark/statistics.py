"""The detection statistics and their exact null distributions, independent of meshes.

* **Eq. 15** (:func:`correlation`): per reading, the correlation between payload and read bits over
  the bins that were read (erasures left out). Under the null hypothesis (an unmarked mesh, or a
  wrong key) the read bits are independent fair coins; the tail probability of the correlation is
  computed *exactly* by enumerating the number of ones read among the payload's ones and among its
  zeros (two independent binomials, :func:`null_tail`). Without a key an unmarked mesh need not read
  fair coins, so detection also takes the tail with the roles swapped (payload fair, reads given)
  and uses the larger.
* **The margin test** (:func:`margin_tail`): every bit's agreement weighted by its bin's margin,
  with an exact sign-flip null (:func:`sign_flip_tail`), for keyed readings.
* **The correction** over readings (:func:`familywise`, Šidák; :func:`corrected` when groups of
  readings share the budget) and the correlation threshold τ a reading must reach
  (:func:`threshold`). A reading counts as detected when, corrected for the number of readings,
  the chance that any reading of an unmarked mesh scores as high is at most
  ``false_positive_rate`` (default 1e-6). The decision itself is
  :func:`meshmark.detection.detect_from`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from meshmark.errors import MeshmarkError


def check_bit_vectors(w, w_read, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two non-empty, equally long, finite vectors as float64 (one-line error naming ``name``)."""
    a = np.asarray(w, dtype=np.float64).reshape(-1)
    b = np.asarray(w_read, dtype=np.float64).reshape(-1)
    if a.size == 0 or a.shape != b.shape:
        raise MeshmarkError(
            f"{name} needs two non-empty bit vectors of equal length, got {a.size} and {b.size}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise MeshmarkError(f"{name}: bit vectors contain NaN or infinite values")
    return a, b


def correlation(w, w_read) -> float:
    """Correlation between embedded and extracted bits (eq. 15), in [−1, 1].

    corr = Σ (w_n − w̄)(w'_n − w̄') / sqrt(Σ (w_n − w̄)² · Σ (w'_n − w̄')²)

    Zero variance: if either vector is constant, eq. 15 is 0/0 and the result is **0.0**, even when both
    are the same constant: a constant vector says nothing about which bits were embedded, so a detector
    must not reward it (an extractor that always read all ones would otherwise "detect" an all-ones
    payload), and 0 is what a random guess scores. :func:`null_tail` uses the same rule.
    """
    a, b = check_bit_vectors(w, w_read, "correlation")
    da, db = a - a.mean(), b - b.mean()
    saa, sbb = float(da @ da), float(db @ db)
    # relative tolerance: the floating-point residue of a constant vector is not variance
    if saa <= 1e-24 * max(1.0, float(np.abs(a).max())) ** 2 * a.size or \
            sbb <= 1e-24 * max(1.0, float(np.abs(b).max())) ** 2 * b.size:
        return 0.0
    return float(np.clip(float(da @ db) / np.sqrt(saa * sbb), -1.0, 1.0))


def _fair_binomial(n: int) -> np.ndarray:
    """P(k heads in n fair tosses), k = 0..n: exact integers divided once (correctly rounded even
    where the float binomial coefficient would overflow). scipy.stats is not imported for this:
    importing it took longer than a whole detection's reading (issue 9)."""
    return np.array([math.comb(n, k) / (1 << n) for k in range(n + 1)])


@lru_cache(maxsize=256)
def null_tail(n1: int, n0: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted attainable correlations and P(corr >= value) for random fair bits, payload with n1 ones
    and n0 zeros. Enumerates a ones read among the n1 and b among the n0 (independent binomials)."""
    a = np.arange(n1 + 1)[:, None]
    b = np.arange(n0 + 1)[None, :]
    n, m = n1 + n0, a + b
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = (n * a - n1 * m) / np.sqrt(float(n1) * n0 * m * (n - m))
    # The guard of `correlation`: a constant read vector (m = 0 or n) or a constant payload scores 0.
    corr = np.where((m == 0) | (m == n) | (n1 == 0) | (n0 == 0), 0.0, corr)
    prob = _fair_binomial(n1)[:, None] * _fair_binomial(n0)[None, :]
    corr, prob = np.round(corr.ravel(), 12), prob.ravel()
    order = np.argsort(corr)
    corr, prob = corr[order], prob[order]
    values, start = np.unique(corr, return_index=True)
    mass = np.add.reduceat(prob, start)
    tail = np.cumsum(mass[::-1])[::-1]
    return values, np.minimum(tail, 1.0)


def null_tail_probability(corr: float, n1: int, n0: int) -> float:
    """P(correlation >= corr) for independent fair bits against a payload with n1 ones, n0 zeros."""
    if n1 + n0 == 0:
        return 1.0
    values, tail = null_tail(int(n1), int(n0))
    i = np.searchsorted(values, round(float(corr), 12) - 1e-12, side="left")
    return float(tail[i]) if i < tail.size else 0.0


def familywise(p, n_regions):
    """Chance that at least one of ``n_regions`` independent regions reaches a level each has
    probability ``p`` of reaching (Šidák). ``p`` and ``n_regions`` may be arrays (elementwise, an
    array back); scalars give a float."""
    p = np.minimum(np.asarray(p, dtype=np.float64), 1.0)
    n = np.maximum(np.asarray(n_regions), 1)
    with np.errstate(divide="ignore"):          # p = 1: log1p(−1) = −inf, familywise 1
        out = np.where(p < 1.0, -np.expm1(n * np.log1p(-p)), 1.0)
    return float(out) if out.ndim == 0 else out


def corrected(p, n_in_group, n_groups: int = 1, share=None):
    """A reading's p-value corrected for every reading of a detection whose false-positive budget
    is shared by groups of readings (weighted Šidák): :func:`familywise` over the ``n_in_group``
    readings of its own group, divided by the group's ``share`` of the budget (default: an equal
    share, ``1 / n_groups``), capped at 1. The reading is detected when this is at most the rate.
    Valid: each group's chance of any false detection is at most its share of the rate, and the
    shares sum to at most 1. One group is the plain correction over all readings. ``p``,
    ``n_in_group`` and ``share`` may be arrays (elementwise, an array back); scalars give a float."""
    frac = 1.0 / max(int(n_groups), 1) if share is None else np.asarray(share, dtype=np.float64)
    out = np.minimum(1.0, np.asarray(familywise(p, n_in_group)) / frac)
    return float(out) if out.ndim == 0 else out


def reading_level(n_in_group: int, n_groups: int, false_positive_rate: float,
                  share: float | None = None) -> float:
    """The p-value one reading must reach: :func:`corrected` at most ``false_positive_rate``."""
    frac = 1.0 / max(int(n_groups), 1) if share is None else float(share)
    return float(-np.expm1(np.log1p(-false_positive_rate * frac) / max(int(n_in_group), 1)))


def threshold(n1: int, n0: int, n_regions: int, false_positive_rate: float = 1e-6) -> float:
    """Smallest attainable correlation τ with familywise(P(corr >= τ), n_regions) <= rate.

    Returns ``inf`` when no correlation is rare enough (too few bits read).
    """
    values, tail = null_tail(int(n1), int(n0))
    ok = np.flatnonzero([familywise(p, n_regions) <= false_positive_rate for p in tail])
    return float(values[ok[0]]) if ok.size else float("inf")


#: The margin test's weights: |margin| in steps of 1/MARGIN_STEPS of the embedding target, capped at
#: MARGIN_CAP targets (one bin far out cannot outweigh many; marked bins sit at ≥ 0.95).
MARGIN_STEPS = 8
MARGIN_CAP = 2.0


def margin_weights(margin, erased) -> np.ndarray:
    """The margin test's integer weight per bit: ``round(MARGIN_STEPS·|margin|)``, capped at
    ``MARGIN_STEPS·MARGIN_CAP``; 0 for erasures."""
    w = np.minimum(np.round(MARGIN_STEPS * np.abs(np.asarray(margin, dtype=np.float64))),
                   MARGIN_STEPS * MARGIN_CAP)
    return np.where(np.asarray(erased, dtype=bool), 0, w).astype(np.int64)


def sign_flip_tail(weights, t: int) -> float:
    """``P(Σ ε_k w_k ≥ t)`` for independent fair signs ε_k = ±1 and non-negative integer weights:
    exact, by convolving one binomial per distinct weight (the sum takes ≤ 2·Σw + 1 values). The
    distribution depends only on how many bits carry each weight — the same for every key and
    payload tried on one reading (a key permutes the bins and flips signs) — so it is cached."""
    w = np.asarray(weights, dtype=np.int64)
    w = w[w > 0]
    if w.size == 0:
        return 1.0 if t <= 0 else 0.0
    total, tail = _positive_part_tail(tuple(np.bincount(w).tolist()))
    # the positive part s gives Σ ε w = 2s − total ≥ t  ⇔  s ≥ (t + total) / 2
    s0 = max(int(np.ceil((t + total) / 2.0)), 0)
    return float(tail[s0]) if s0 <= total else 0.0


@lru_cache(maxsize=4096)
def _positive_part_tail(counts: tuple[int, ...]) -> tuple[int, np.ndarray]:
    """For ``counts[v]`` bits of weight v: the total weight and ``P(S ≥ s)``, s = 0..total, S the
    weight of the bits whose fair sign is +1."""
    total = sum(v * c for v, c in enumerate(counts))
    dist = np.zeros(total + 1)
    dist[0] = 1.0
    for value, count in enumerate(counts):
        if value == 0 or count == 0:
            continue
        # the sum of `count` fair {0, value} draws, spread at multiples of value
        binom = np.zeros(value * count + 1)
        binom[::value] = [math.comb(count, i) / 2.0 ** count for i in range(count + 1)]
        dist = np.convolve(dist, binom)[: total + 1]
    tail = np.minimum(np.cumsum(dist[::-1])[::-1], 1.0)
    tail.flags.writeable = False
    return total, tail


def margin_tail(bits, margin, erased) -> float:
    """The margin test of one reading (payload order, key undone): ``T = Σ_k s_k w_k``, s_k = +1
    where the margin's sign reads the payload bit, w_k its :func:`margin_weights`; the exact tail
    ``P(T' ≥ T)`` with every s_k a fair coin.

    Why: eq. 15 counts every read bit alike, so a bin an attack left at the decision level weighs as
    much as one still at its target. Weighting each agreement by the bin's margin is the
    log-likelihood ratio of a bit read through Gaussian noise (linear in the margin), so it keeps
    the evidence that smoothing or noise after a crop leaves. The null is exact whenever the
    payload's bits, as compared, are fair coins given the reading — true under a secret key, whose
    HMAC mask is XORed into every bit before embedding, on an unmarked mesh or under a wrong key,
    whatever the payload. Without a key a chosen payload (say all ones but one) against an unmarked
    region reading unbalanced bits would break it, so :func:`detect_from` uses it only for keyed
    extractions.
    """
    return float(margin_tails(bits, np.atleast_2d(margin), np.atleast_2d(erased))[0])


def margin_tails(bits, margins, erased) -> np.ndarray:
    """:func:`margin_tail` of many readings of one payload: ``margins`` and ``erased`` (K, N)."""
    bits = np.asarray(bits, dtype=np.int64)
    m = np.asarray(margins, dtype=np.float64)
    w = margin_weights(m, erased)
    agree = np.where((m > 0) == (bits == 1), 1, -1)
    t = (agree * w).sum(axis=1)
    return np.array([sign_flip_tail(w[k], int(t[k])) for k in range(len(m))])
