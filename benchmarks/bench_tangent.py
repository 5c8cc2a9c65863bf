"""How far should the embedding's moves turn along the surface? A sweep of ``Params.tangent_cost``.

    python benchmarks/bench_tangent.py [MESH ...] [--costs 1,0.1,0.05] [--method joint]
                                       [--strength A] [--seed 0]

For each mesh (default: the seven meshes of the crop benchmark) and each tangent cost τ (1 is Cho's
radial move; below 1 the move of the same norm change turns along the surface, see
:func:`meshmark.embedding.move_directions`), one random 64-bit payload is embedded at the same
strength, and printed: the carriers marked (what crop survival rests on), Metro's RMS and Hausdorff
distance (% of the diagonal, 100k samples a side), the mean angle change of the face normals
(degrees) and the faces turned by more than 90°, and the detector's best correlation after noise
0.3 % and 0.5 %, 10 and 30 smoothing steps, 9-bit quantization, 30 % and 70 % QEM simplification,
and a remeshing (midpoint subdivision, then 75 % QEM simplification back to the vertex count).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import provenance  # benchmarks/provenance.py (the script's directory is on the path)
from bench_rd import normal_change

from meshmark import attacks
from meshmark.errors import MeshmarkError
from meshmark.mesh import load_mesh
from meshmark.metrics import surface_distances
from meshmark.params import Params
from meshmark.watermark import detect_arrays, embed_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "casting", "fandisk", "dragon")


def _remesh(V, F):
    Vs, Fs = attacks.subdivide(V, F)
    return attacks.simplify(Vs, Fs, 0.75)


ATTACKS = {
    "noise .3": lambda V, F: attacks.noise(V, F, 0.3, seed=1),
    "noise .5": lambda V, F: attacks.noise(V, F, 0.5, seed=2),
    "smooth 10": lambda V, F: attacks.smooth(V, F, 10),
    "smooth 30": lambda V, F: attacks.smooth(V, F, 30),
    "quant 9": lambda V, F: attacks.quantize(V, F, 9),
    "simp 30": lambda V, F: attacks.simplify(V, F, 0.3),
    "simp 70": lambda V, F: attacks.simplify(V, F, 0.7),
    "remesh": _remesh,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--costs", default="1,0.1,0.05")
    ap.add_argument("--method", default="joint")
    ap.add_argument("--strength", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    costs = [float(c) for c in args.costs.split(",")]
    print(f"# {provenance.header()}")
    print(f"method {args.method}, strength {args.strength or 'default'}, 64 bits; RMS, HD: % of the "
          "diagonal; normals: mean angle change (degrees), flipped faces; then each attack's best "
          "correlation")
    print(f"{'mesh':16s} {'tau':>5s} {'marked':>6s} {'RMS':>7s} {'HD':>6s} {'normals':>11s} "
          + " ".join(f"{a:>9s}" for a in ATTACKS) + "   embed s")
    bits = np.random.default_rng(args.seed).integers(0, 2, 64)
    for name in args.meshes or DEFAULT:
        mesh = load_mesh(SHARED / f"{name}.ply")
        V, F = mesh.vertices, mesh.faces
        for tau in costs:
            params = Params(method=args.method, strength=args.strength, tangent_cost=tau)
            t0 = time.perf_counter()
            try:
                W, report = embed_arrays(V, F, bits, key="tangent", params=params)
            except MeshmarkError as exc:
                print(f"{name:16s} {tau:5g} not marked: {exc}", flush=True)
                continue
            te = time.perf_counter() - t0
            d = surface_distances(V, F, W, F, n_samples=100_000)
            mean_deg, _, flipped = normal_change(V, F, W)
            cells = []
            for attack in ATTACKS.values():
                Va, Fa = attack(W, F)
                det = detect_arrays(Va, Fa, bits, key="tangent", params=params)
                cells.append(f"{det.max_correlation:9.2f}")
            marked = sum(r.marked for r in report.regions)
            print(f"{name:16s} {tau:5g} {marked:6d} {100 * d.rms_relative:7.4f} "
                  f"{100 * d.hausdorff_relative:6.3f} {mean_deg:6.2f} {flipped:4d} "
                  + " ".join(cells) + f"   {te:7.1f}", flush=True)


if __name__ == "__main__":
    main()
