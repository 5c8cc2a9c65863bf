"""Leak tracing: whose copy is this? (issue 10)

The suspect is read once, blind (:func:`meshmark.watermark.extract_arrays` under the key), and every
payload the registry issued under that key is scored against the reading as
:func:`meshmark.detection.detect_from` would score it alone: the best carrier's correlation (eq. 15)
and the exact chance that an unmarked mesh scores as well (eq. 15's tail, or under a key the margin
test's, whichever is smaller, doubled), corrected for the carriers read (the budget shared by the
global carrier, each reach's local carriers and the radius scan,
:func:`meshmark.detection.budget_groups`). Testing M
registered payloads is M more chances for a false match, so each payload's probability is corrected
once more for M; a recipient is identified when the best payload's corrected probability is at most
the false-positive rate (1e-6 by default). Issued payloads are at least a quarter of their bits
apart (:mod:`meshmark.registry`), so a copy read without error correlates 1 with its own payload and
at most ½ with any other.

**Collusion** (:func:`collusion`): the mean of two or three recipients' copies reads, in each bin,
the bit their payloads share and about ½ where they differ, so no single payload is detected
(docs/SECURITY.md). For every pair of issued payloads, the bits where the two agree are read alone:
for the colluding pair they read as marked, for any other pair about half of them do. Under the
null (fair random bits: an unmarked mesh, a wrong key) the agreement on those n bits is exactly
Binomial(n, ½); the best reading's tail is corrected for the readings (as the detector corrects
them) and for every pair of the registry. Tried only when no single recipient is identified.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from meshmark.detection import Extraction, budget_groups, detect_from
from meshmark.params import Params
from meshmark.payload import parse_hex
from meshmark.registry import Issued
from meshmark.statistics import corrected, familywise


@dataclass(frozen=True)
class Candidate:
    issued: Issued
    correlation: float
    n_detected_regions: int
    false_positive_probability: float   # corrected for the carriers read and the payloads tried
    detected: bool

    def to_dict(self) -> dict:
        return {"recipient": self.issued.recipient, "asset": self.issued.asset,
                "payload": self.issued.payload, "mark_id": self.issued.id,
                "correlation": self.correlation, "n_detected_regions": self.n_detected_regions,
                "false_positive_probability": self.false_positive_probability,
                "detected": self.detected}


@dataclass(frozen=True)
class Collusion:
    """The pair of issued payloads whose common bits the suspect reads best (:func:`collusion`)."""

    first: Issued
    second: Issued
    n_common: int        # bits where the two payloads agree, read (not erased) in the best reading
    agreement: int       # of those, read as both payloads say
    false_positive_probability: float   # corrected for the readings and every registered pair
    detected: bool

    def to_dict(self) -> dict:
        return {"recipients": [self.first.recipient, self.second.recipient],
                "mark_ids": [self.first.id, self.second.id], "n_common_bits": self.n_common,
                "agreement": self.agreement,
                "false_positive_probability": self.false_positive_probability,
                "detected": self.detected}


@dataclass(frozen=True)
class Trace:
    identified: bool
    candidates: tuple[Candidate, ...]   # best first
    n_registered: int
    collusion: Collusion | None = None  # tried when no single recipient is identified

    @property
    def best(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None

    def to_dict(self, top: int = 5) -> dict:
        b = self.best if self.identified else None
        return {
            "identified": self.identified,
            "recipient": b.issued.recipient if b else None,
            "asset": b.issued.asset if b else None,
            "payload": b.issued.payload if b else None,
            "correlation": self.best.correlation if self.best else None,
            "false_positive_probability": (self.best.false_positive_probability if self.best
                                           else 1.0),
            "n_registered": self.n_registered,
            "also_detected": [c.issued.recipient for c in self.candidates[1:] if c.detected],
            "candidates": [c.to_dict() for c in self.candidates[:top]],
            "colluders": self.collusion.to_dict() if self.collusion else None,
        }


def _binomial_tail(k: np.ndarray, n: np.ndarray) -> np.ndarray:
    """P(X ≥ k) for X ~ Binomial(n, ½), elementwise (1 where n = 0)."""
    from scipy.stats import binom

    return np.where(n > 0, binom.sf(k - 1, np.maximum(n, 1), 0.5), 1.0)


def collusion(extraction: Extraction, issued: list[Issued], params: Params = Params(), *,
              n_registered: int | None = None) -> Collusion | None:
    """The best-supported pair of ``issued`` payloads combined in the suspect (module doc), or None
    with fewer than two. ``n_registered``: the registry's size, for the correction over all its
    pairs (default ``len(issued)``)."""
    if len(issued) < 2 or not extraction.regions:
        return None
    m = len(issued) if n_registered is None else int(n_registered)
    n_pairs = max(m * (m - 1) // 2, 1)
    bits = [parse_hex(row.payload, params.n_bits) for row in issued]
    read = np.array([r.bits for r in extraction.regions])
    live = ~np.array([r.erased for r in extraction.regions])
    labels, sizes, shares = budget_groups(extraction.regions, extraction.scan_share)
    group_size = np.array([sizes[g] for g in labels])
    group_share = np.array([shares[g] for g in labels])
    best = None
    for i, j in combinations(range(len(issued)), 2):
        ok = (bits[i] == bits[j])[None, :] & live
        n = ok.sum(axis=1)
        k = ((read == bits[i][None, :]) & ok).sum(axis=1)
        p = _binomial_tail(k, n)
        each = corrected(p, group_size, share=group_share)   # every reading at once
        r = int(np.argmin(each))
        fpp = familywise(float(each[r]), n_pairs)
        if best is None or fpp < best[0]:
            best = (fpp, i, j, int(n[r]), int(k[r]))
    fpp, i, j, n, k = best
    return Collusion(issued[i], issued[j], n, k, fpp, fpp <= params.false_positive_rate)


def trace(extraction: Extraction, issued: list[Issued], params: Params = Params(), *,
          n_registered: int | None = None) -> Trace:
    """Rank the ``issued`` payloads against one blind ``extraction`` of the suspect.

    ``issued`` should be the registry's marks under the extraction's key with the extraction's
    ``params.n_bits``; each payload's probability is corrected for ``n_registered`` payloads tried
    (default ``len(issued)``; more when other groups of the registry are tried on other
    extractions, see :func:`trace_suspect`). Ranked by corrected probability, then correlation.
    """
    m = len(issued) if n_registered is None else int(n_registered)
    out = []
    for row in issued:
        det = detect_from(extraction, parse_hex(row.payload, params.n_bits), params)
        fpp = familywise(det.false_positive_probability, m)
        out.append(Candidate(row, det.max_correlation, det.n_detected_regions, fpp,
                             fpp <= params.false_positive_rate and det.detected))
    out.sort(key=_rank)
    identified = bool(out and out[0].detected)
    pair = None if identified else collusion(extraction, issued, params, n_registered=m)
    return Trace(identified=identified, candidates=tuple(out), n_registered=m, collusion=pair)


def _rank(c: Candidate):
    return (c.false_positive_probability, -c.correlation, c.issued.id)


def trace_suspect(V, F, issued: list[Issued], *, key: str | None, progress=None
                  ) -> tuple[Trace, dict[tuple[str, int], tuple[Extraction, Params]]]:
    """Trace a suspect mesh against every issued mark: one blind extraction per (method, bits)
    the registry used, every payload corrected for all of them. Returns the trace and the
    extractions (with their parameters) by ``(method, n_bits)``, e.g. for an evidence report."""
    from meshmark.watermark import extract_arrays

    groups: dict[tuple[str, int], list[Issued]] = {}
    for row in issued:
        groups.setdefault((row.method, row.n_bits), []).append(row)
    found, pairs, extractions = [], [], {}
    for (method, n_bits), group in groups.items():
        params = Params(method=method, n_bits=n_bits)
        ext = extract_arrays(V, F, key=key, params=params, progress=progress)
        extractions[(method, n_bits)] = (ext, params)
        t = trace(ext, group, params, n_registered=len(issued))
        found.extend(t.candidates)
        if t.collusion is not None:
            pairs.append(t.collusion)
    found.sort(key=_rank)
    identified = bool(found and found[0].detected)
    pair = None if identified or not pairs else min(
        pairs, key=lambda c: c.false_positive_probability)
    return (Trace(identified=identified, candidates=tuple(found), n_registered=len(issued),
                  collusion=pair), extractions)
