"""Attacks on the mark itself, by someone who wants it gone (issue 11; figures in docs/SECURITY.md).

The benchmark's attacks (:mod:`meshmark.attacks`) are what pipelines do to a mesh. These are what an
adversary who has read this code does:

* :func:`flatten` — knows the method and its public parameters, not the key. Carriers and bins do
  not depend on the key (it only masks and permutes the payload's bits, :mod:`meshmark.payload`), so
  the adversary finds every carrier blind exactly as the detector does and moves every readable
  bin's statistic to the decision level with the embedder's own least-change map
  (:func:`meshmark.histogram.flatten_bins`) — every bit erased at once, whatever the key.
* :func:`average` — several recipients' copies of one asset (same vertex order) averaged, the
  collusion attack on fingerprints.

Over-marking (the marked mesh marked again with another key and payload) and key search (random
keys tried on a marked mesh) need nothing beyond the public API; ``benchmarks/bench_security.py``
runs all four and writes docs/SECURITY.md.
"""

from __future__ import annotations

import numpy as np

from meshmark.detection import local_carriers, search_for
from meshmark.embedding import solve_step
from meshmark.histogram import flatten_bins
from meshmark.mesh import check_arrays
from meshmark.params import Params
from meshmark.regions import analyse
from meshmark.smoothing import analysis_surface
from meshmark.surface import geometry


def _carriers(V, F, params: Params):
    """Every carrier the detector of ``params.method`` reads on (V, F), key-free:
    ``(vertices, weights, origin, rho_range, taper)`` each."""
    out = []
    if params.method in ("salient", "global"):
        for reg in analyse(V, F, params):
            if reg.capacity >= params.min_capacity:
                out.append((reg.vertices, reg.weights, reg.centre, reg.rho_range, None))
    else:
        geom = geometry(analysis_surface(V, F, params.local_smoothing), F)
        # both signs of each axis, as the detector reads them
        for _, cars in local_carriers(geom, search_for(params.local_band, params.reaches),
                                      range_quantiles=params.range_quantiles,
                                      min_capacity=params.min_capacity):
            out += [(car.vertices, car.weights, car.origin, car.rho_range, car.taper)
                    for car, _ in cars]
    return out


def flatten(V, F, *, params: Params = Params(), sweeps: int = 2, eps: float = 0.02) -> np.ndarray:
    """The removal attack by someone who knows the method but not the key (module doc).

    Each sweep finds every carrier of ``params.method`` on the current positions, asks each
    readable bin of each one for the norm changes that bring its statistic to the decision level,
    and meets all of them at once with the embedder's per-vertex least-norm solve
    (:func:`meshmark.embedding.solve_step`, weighted by each local carrier's taper). Sweeps repeat
    because moving vertices moves the carriers. Method "joint" is flattened coarse before fine, as
    it is embedded: the global carrier first, then the local ones (all at once, the global
    carrier's demands were outvoted by the overlapping local readings and it still read 1.00 —
    measured on spot_9511v). Returns the attacked positions (faces unchanged).
    """
    V, F = check_arrays(V, F)
    if params.method == "joint":
        V = flatten(V, F, params=params.replace(method="global", strength=params.strength),
                    sweeps=sweeps, eps=eps)
        return flatten(V, F, params=params.replace(method="local", strength=params.strength),
                       sweeps=sweeps, eps=eps)
    V = V.copy()
    for _ in range(sweeps):
        pushes = []
        for idx, w, origin, rng, taper in _carriers(V, F, params):
            P = V[idx] - origin
            rho = np.linalg.norm(P, axis=1)
            new = flatten_bins(rho, params.n_bits, rho_range=rng, weights=w,
                               min_count=params.min_bin_count, variant=params.variant)
            with np.errstate(invalid="ignore", divide="ignore"):
                u = P / np.where(rho > 0, rho, 1.0)[:, None]
            pushes.append((idx, u, new - rho, np.ones(idx.size) if taper is None else taper))
        if not pushes:
            break
        V = V + solve_step(len(V), pushes, eps=eps)
    return V


def average(copies) -> np.ndarray:
    """The collusion attack: the mean position of each vertex over several copies of one mesh
    (same vertex order and faces), e.g. differently fingerprinted copies of one asset."""
    arrays = [np.asarray(c, dtype=np.float64) for c in copies]
    if len(arrays) < 2 or any(a.shape != arrays[0].shape for a in arrays):
        raise ValueError("average needs two or more copies of the same shape")
    return np.mean(arrays, axis=0)
