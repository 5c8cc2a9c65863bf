"""Embed and extract times, regions and distortion on the paper meshes and igea (134k vertices).

    python benchmarks/bench_watermark.py [--no-igea]

Prints, per mesh and method: regions found, embedding passes, bins erased, errors read back on the
marked mesh, maximum displacement and Hausdorff distance relative to the bounding-box diagonal, and
the wall times of embed and extract (after imports and numba's first call, which are timed apart),
and the smallest correlation over the regions of the default partition.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

T0 = time.perf_counter()
from meshmark.mesh import load_mesh  # noqa: E402
from meshmark.metrics import surface_distances  # noqa: E402
from meshmark.params import Params  # noqa: E402
from meshmark.watermark import detect_from, embed_arrays, extract_arrays  # noqa: E402

IMPORT_SECONDS = time.perf_counter() - T0
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-igea", action="store_true", help="skip the 134k-vertex mesh")
    args = ap.parse_args()
    names = ["bunny_12942v", "elephant_12471v", "spot_9511v"] + ([] if args.no_igea else ["igea"])
    print(f"import meshmark: {IMPORT_SECONDS:.2f} s")
    # First call: numba kernels are loaded from cache (or compiled) here, not in the timings.
    warm = load_mesh(SHARED / "bunny_npm.ply")
    t = time.perf_counter()
    extract_arrays(warm.vertices, warm.faces, params=Params(method="salient"))
    extract_arrays(warm.vertices, warm.faces, params=Params(method="joint"))
    print(f"first call (numba cache load / compile): {time.perf_counter() - t:.2f} s\n")
    payload = np.random.default_rng(0).integers(0, 2, 64)
    print(f"{'mesh':16} {'V':>7} {'method':8} {'regions':>7} {'passes':>6} {'erased':>6} {'errors':>6} "
          f"{'maxdisp%':>8} {'HD%':>7} {'embed s':>8} {'extract s':>9} {'min corr':>8}")
    for name in names:
        mesh = load_mesh(SHARED / f"{name}.ply")
        V, F = mesh.vertices, mesh.faces
        for method in ("joint", "salient", "global", "local"):
            params = Params(method=method)
            t = time.perf_counter()
            V1, rep = embed_arrays(V, F, payload, params=params)
            t_embed = time.perf_counter() - t
            t = time.perf_counter()
            ext = extract_arrays(V1, F, params=params)
            t_extract = time.perf_counter() - t
            det = detect_from(ext, payload, params)
            # local / joint: the minimum over the carriers found marked, not over every fixed
            # point read
            shown = [r.correlation for r in det.regions
                     if r.partition == 0 and (method not in ("local", "joint") or r.detected)]
            hd = surface_distances(V, F, V1, F, n_samples=100_000).hausdorff_relative
            print(f"{name:16} {len(V):7d} {method:8} {rep.n_regions:7d} {rep.passes:6d} "
                  f"{sum(r.erasures for r in rep.regions):6d} {sum(r.errors for r in rep.regions):6d} "
                  f"{100 * rep.max_displacement / rep.bbox_diagonal:8.3f} {100 * hd:7.3f} "
                  f"{t_embed:8.2f} {t_extract:9.2f} "
                  f"{min(shown, default=float('nan')):8.2f}")


if __name__ == "__main__":
    main()
