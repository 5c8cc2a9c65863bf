"""Reading local carriers blind: every pair fixed point of a suspect mesh, each one's bins.

The extractor does not know where the embedder put its carriers, nor at what scale: it enumerates
every converged pair fixed point ``(c, c', R)`` the search of :func:`meshmark.carriers.find_pairs`
finds over a band of radii relative to the suspect's own diagonal, builds each carrier
(:func:`meshmark.carriers.local_carrier`) and reads its bins (eq. 13). A crop that leaves a carrier's
two balls whole leaves it exactly as embedded, so it is among them. Every reading enters the
false-positive correction of the decision (Šidák over all readings, in
:func:`meshmark.watermark.detect_from`): a suspect with two thousand fixed points needs a correlation
of about 0.77 (88 % of 64 bits) in one carrier at a familywise rate of 10⁻⁶.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmark.carriers import LocalSearch, analysis_surface, find_pairs, geometry, local_carrier
from meshmark.embedding import CarrierSpec, read_carrier
from meshmark.histogram import BinReading


def search_for(band: tuple[float, float]) -> LocalSearch:
    """The search that finds carriers chosen with radii in ``band`` × diagonal: a crop shrinks the
    diagonal (a 50 % cut by up to ~1.7×), so radii from 0.7× the band's bottom to 1.7× its top."""
    lo, hi = band
    return LocalSearch(radius_min=round(0.7 * lo, 9), radius_max=round(1.7 * hi, 9))


@dataclass(frozen=True)
class LocalReading:
    """One carrier found on a suspect mesh and what its bins say (bin order, key not undone)."""

    spec: CarrierSpec
    n_vertices: int
    reading: BinReading


def read_local(V, F, n_bits: int, search: LocalSearch, *, min_count: float,
               variant: str = "mean", strength: float = 0.1, range_quantiles=(0.02, 0.9),
               smoothing: float = 1.0, min_capacity: float = 0.0) -> list[LocalReading]:
    """Every local carrier of the mesh (blind search on its analysis surface,
    :func:`meshmark.carriers.analysis_surface`) and its bins, read on the real positions V.

    Carriers whose effective vertex count is below ``min_capacity`` are not read at all: the
    embedder never marks them (it needs ``n_bits × min_bin_count``), and each reading costs
    correlation in the false-positive correction. Measured on a 10k-vertex bumpy sphere: 1534
    fixed points, of which 850 can hold 32 bits.
    """
    geom = geometry(analysis_surface(V, F, smoothing), F)
    c, p, R = find_pairs(geom, search)
    out = []
    for i in range(len(R)):
        car = local_carrier(geom, c[i], p[i], float(R[i]), taper_start=search.taper_start,
                            range_quantiles=range_quantiles)
        lo, hi = car.rho_range
        if car.vertices.size < 2 or not hi > lo or car.capacity < min_capacity:
            continue
        r = read_carrier(V, car, n_bits, min_count=min_count, variant=variant,
                         strength=strength)
        out.append(LocalReading(CarrierSpec("local", c[i], p[i], float(R[i])),
                                int(car.vertices.size), r))
    return out


def same_carrier(a: CarrierSpec, b: CarrierSpec, tol: float) -> bool:
    """Two local carriers at the same place and scale (centre, partner and radius within tol)."""
    return bool(np.linalg.norm(a.centre - b.centre) < tol and np.linalg.norm(a.partner - b.partner)
                < tol and abs(a.radius - b.radius) < tol)
