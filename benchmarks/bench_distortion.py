"""The default's distortion on every shared mesh and asset, against the bound (issue 11) and the
RMS budget (issue 12).

    python benchmarks/bench_distortion.py [MESH ...]

Marks every mesh of ../shared/meshes and every asset of ../shared/assets that can hold the default
64-bit payload with the default method and prints Metro's Hausdorff and RMS distance (100k samples a
side) relative to the surface's diagonal, the RMS the embedder measured against its budget (first
order, ``metrics.moved_surface_rms``; ``Params().max_rms``) and the strength it kept, the largest
vertex displacement and the bound (``Params().max_distortion``), whether the mark is detected
after 0.1 % noise, and the time of one first-order RMS against one Metro measurement. An asset
too small for the mark is listed with embed's one-line reason.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from meshmark.attacks import noise
from meshmark.errors import MeshmarkError
from meshmark.mesh import load_mesh, surface_diagonal
from meshmark.metrics import moved_surface_rms, surface_distances
from meshmark.params import Params
from meshmark.watermark import detect_arrays, embed_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def main() -> None:
    paths = [Path(p) for p in sys.argv[1:]] or sorted(
        [*(SHARED / "meshes").glob("*.ply"), *(SHARED / "assets").glob("*.glb"),
         *(SHARED / "assets").glob("*.obj")])
    bound, budget = Params().max_distortion, Params().rms_budget[0]
    print(f"default method, 64 bits, bound {100 * bound:g} %, RMS budget {100 * budget:g} % of the "
          f"diagonal; RMS: Metro's (100k samples a side) and the embedder's first-order figure")
    print(f"{'mesh':22} {'vertices':>8} {'HD %':>7} {'RMS %':>7} {'1st %':>7} {'α':>5} "
          f"{'max move %':>10} {'within':>6} {'after noise':>11} {'embed s':>7} {'1st s':>6} "
          f"{'Metro s':>7}")
    worst = worst_rms = 0.0
    for path in paths:
        mesh = load_mesh(path)
        V, F = mesh.vertices, mesh.faces
        bits = np.random.default_rng(0).integers(0, 2, 64)
        t = time.perf_counter()
        try:
            W, report = embed_arrays(V, F, bits, key="distortion")
        except MeshmarkError as exc:
            print(f"{path.name:22} {len(V):8d}  not marked: {exc}")
            continue
        seconds = time.perf_counter() - t
        diag = surface_diagonal(V, F)
        t = time.perf_counter()
        d = surface_distances(V, F, W, F, n_samples=100_000)
        metro_s = time.perf_counter() - t
        t = time.perf_counter()
        moved_surface_rms(V, W, F)
        first_s = time.perf_counter() - t
        move = float(np.linalg.norm(W - V, axis=1).max()) / diag
        hd, rms = d.hausdorff / diag, d.rms / diag
        first = report.rms_distance / diag
        worst, worst_rms = max(worst, hd), max(worst_rms, rms)
        found = detect_arrays(noise(W, F, 0.1, seed=1)[0], F, bits, key="distortion").detected
        within = hd <= bound and rms <= budget
        print(f"{path.name:22} {len(V):8d} {100 * hd:7.3f} {100 * rms:7.4f} {100 * first:7.4f} "
              f"{report.strength:5.3g} {100 * move:10.3f} {'yes' if within else 'NO':>6} "
              f"{'detected' if found else 'NOT found':>11} {seconds:7.1f} {first_s:6.3f} "
              f"{metro_s:7.2f}", flush=True)
    print(f"largest Hausdorff distance: {100 * worst:.3f} % of the diagonal (bound {100 * bound:g} %); "
          f"largest RMS {100 * worst_rms:.4f} % (budget {100 * budget:g} %)")


if __name__ == "__main__":
    main()
