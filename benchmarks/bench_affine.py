"""The mark after non-uniform scaling: what vertex norms do not survive.

    python benchmarks/bench_affine.py [MESH ...]

Cho's histogram reads vertex norms, which a similarity keeps (up to scale) and an affine map does
not. For each mesh (default: the seven of the crop benchmark, from ../shared/meshes), marked with
the default method, the bench's payload and key: detected or not, the global carrier's correlation
and the local carriers detected, after stretching x by 1 %, 2 % and 5 % (``attacks.stretch``,
``meshmark attack --stretch``) and after a shear of 5 % (y added to x).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_crop import DEFAULT, mesh_path

from meshmark import attacks
from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.payload import parse_hex
from meshmark.watermark import detect_arrays, embed_arrays

PAYLOAD, KEY = "9f3a5c7e12b4d608", "bench-key"
SHEAR = np.array([[1.0, 0.05, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def _cell(det) -> str:
    g = next((r.correlation for r in det.regions if r.kind == "global"), float("nan"))
    loc = len({(r.centre, r.radius) for r in det.regions if r.kind == "local" and r.detected})
    return f"{'yes' if det.detected else 'no':>3} {g:5.2f} {loc:2d}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=list(DEFAULT))
    args = ap.parse_args()
    params = Params()
    bits = parse_hex(PAYLOAD, params.n_bits)
    print("per attack: detected, the global carrier's correlation, local carriers detected")
    print(f"{'mesh':16} {'marked':>12} {'stretch 1 %':>12} {'stretch 2 %':>12} "
          f"{'stretch 5 %':>12} {'shear 5 %':>12} {'s':>5}")
    for name in args.meshes:
        t = time.perf_counter()
        mesh = load_mesh(mesh_path(name))
        W, F = embed_arrays(mesh.vertices, mesh.faces, bits, key=KEY, params=params)[0], mesh.faces
        copies = [(W, F), *(attacks.stretch(W, F, p) for p in (1.0, 2.0, 5.0)), (W @ SHEAR.T, F)]
        cells = [_cell(detect_arrays(X, G, bits, key=KEY, params=params)) for X, G in copies]
        print(f"{name:16} " + " ".join(f"{c:>12}" for c in cells)
              + f" {time.perf_counter() - t:5.0f}", flush=True)


if __name__ == "__main__":
    main()
