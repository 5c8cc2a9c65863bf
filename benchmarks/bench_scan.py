"""What the radius scan costs where it runs: on whole unmarked meshes, where nothing looks marked.

    python benchmarks/bench_scan.py [MESH ...] [--threads 1]

For each mesh (default: the crop benchmark's seven from ../shared/meshes) the analysis surface is
built and the radius scan (:func:`meshmark.scan.scan_radii`, default parameters) run twice — the
first call includes numba's load or compile — on the unmarked mesh. Printed: vertices, the
mean-shift modes followed, the time to find them, the scan's whole time (second call, modes
included), the carriers it finds and reads (the best one of every start its fine pass refines, whatever its
energy: :data:`meshmark.scan.MIN_ENERGY`) and, against a random payload under a key, the smallest
p-value among those readings, the level each must reach in the scan's share of the budget, and
whether any detects (none should).
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np
from bench_crop import DEFAULT, mesh_path  # benchmarks/ is on the path

from meshmark.detection import (
    detect_from,
    local_extraction,
    read_scanned,
    scan_share,
    search_for,
)
from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.scan import scan_radii, scan_search, scan_starts
from meshmark.smoothing import analysis_surface
from meshmark.surface import geometry


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--threads", type=int, default=1, help="numba threads (default 1)")
    args = ap.parse_args()
    numba.set_num_threads(args.threads)
    p = Params()
    search = scan_search(search_for(p.local_band, p.reaches), p.local_band)
    print(f"radius scan on whole unmarked meshes, default parameters, {args.threads} thread(s)")
    for name in args.meshes or DEFAULT:
        mesh = load_mesh(mesh_path(name))
        V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        geom = geometry(analysis_surface(V, F, p.local_smoothing), F)
        kw = dict(n_bits=p.n_bits, min_count=p.min_bin_count, strength=p.carrier_strength,
                  range_quantiles=p.range_quantiles, min_capacity=p.min_capacity)
        scan_radii(geom, V, search, **kw)   # numba's load or compile
        t = time.perf_counter()
        C0, _ = scan_starts(geom, search, min_capacity=p.min_capacity)
        t_modes = time.perf_counter() - t
        t = time.perf_counter()
        found = scan_radii(geom, V, search, **kw)[1]
        t_scan = time.perf_counter() - t
        read = read_scanned(V, F, p.n_bits, search, min_count=p.min_bin_count,
                            strength=p.carrier_strength, range_quantiles=p.range_quantiles,
                            min_capacity=p.min_capacity, geom=geom)
        payload = np.random.default_rng(0).integers(0, 2, p.n_bits)
        det = detect_from(local_extraction(read, "bench-scan", p), payload, p)
        best = min((r.p_value for r in det.regions), default=1.0)
        level = det.regions[0].level if det.regions else float("nan")
        verdict = "YES" if det.detected else "no"
        print(f"{name:16} {len(V):7d} vertices, {len(C0):4d} modes (found in {t_modes:.2f} s), "
              f"scan {t_scan:.2f} s, {len(found)} carriers, {len(read)} readable and read "
              f"(smallest p {best:.2g}, each needs <= {level:.2g} in the scan's "
              f"{scan_share(p):.0%} of the budget; detected: {verdict})", flush=True)


if __name__ == "__main__":
    main()
