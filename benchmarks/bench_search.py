"""The carrier search on a lumped proxy against the search on the mesh itself, and the carrier choice.

    python benchmarks/bench_search.py [MESH ...]

For each mesh (default: bunny_12942v, dragon, bimba from ../shared/meshes), on its analysis surface,
with the default method's search (``detection.search_for(Params().local_band)``):

* the search on the mesh itself (``proxy_cell=0``) and the default proxy search (``find_pairs``):
  pairs returned and time, and how many of the full search's *stable* pairs of the embedder's band
  (radius within ``local_band`` × diagonal, ``pair_stability`` ≥ 7/8) the proxy search returns too
  (centre and radius within 1e-5 of the diagonal);
* the embedder's choice (``choose_carriers``, the default method's settings) on the proxy search's
  pairs: the carriers taken as a maximum independent set (the default) and greedily in radius order
  (``most_separated`` with no branch budget).
"""

from __future__ import annotations

import argparse
import functools
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import meshmark.search as search_mod
from meshmark.detection import search_for
from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.smoothing import analysis_surface
from meshmark.surface import geometry

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
EXACT = search_mod._most_separated


def _timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=["bunny_12942v", "dragon", "bimba"])
    args = ap.parse_args()
    params = Params()
    s = search_for(params.local_band)
    choose = dict(radius_band=params.local_band, separation=params.local_separation,
                  order=params.local_order, min_capacity=1.1 * params.min_capacity,
                  min_search_stability=1.0)
    warm = load_mesh(SHARED / "bunny_npm.ply")
    search_mod.find_pairs(geometry(warm.vertices, warm.faces), s)  # numba's cache, not timed
    print(f"{'mesh':16} {'full pairs':>10} {'full s':>7} {'proxy pairs':>11} {'proxy s':>7} "
          f"{'stable in band found':>20}   carriers chosen: most separated / greedy")
    for name in args.meshes:
        mesh = load_mesh(SHARED / f"{name}.ply")
        g = geometry(analysis_surface(mesh.vertices, mesh.faces), mesh.faces)
        D = g.diagonal
        (c0, p0, R0), t0 = _timed(search_mod.find_pairs, g, replace(s, proxy_cell=0.0))
        (c, p, R), t1 = _timed(search_mod.find_pairs, g, s)
        band = np.flatnonzero((R0 > params.local_band[0] * D) & (R0 < params.local_band[1] * D))
        stable = band[search_mod.pair_stability(g, c0[band], p0[band], R0[band], s) >= 0.875]
        if len(R) and stable.size:
            d = (np.linalg.norm(c0[stable][:, None] - c[None], axis=2)
                 + np.abs(R0[stable][:, None] - R[None]))
            found = int((d.min(axis=1) < 1e-5 * D).sum())
        else:
            found = 0
        best = search_mod.choose_carriers(g, c, p, R, s, **choose)
        try:
            search_mod._most_separated = functools.partial(EXACT, budget=0)
            greedy = search_mod.choose_carriers(g, c, p, R, s, **choose)
        finally:
            search_mod._most_separated = EXACT
        print(f"{name:16} {len(R0):>10} {t0:>7.1f} {len(R):>11} {t1:>7.1f} "
              f"{f'{found} of {stable.size}':>20}   {len(best)} / {len(greedy)}", flush=True)


if __name__ == "__main__":
    main()
