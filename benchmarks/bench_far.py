"""The default method on a mesh moved far from the origin: the same mesh at each offset.

    python benchmarks/bench_far.py [MESH ...] [--offsets 0,1e4,1e6]

For each mesh (default: bunny_12942v from ../shared/meshes) and offset (× its bounding-box
diagonal, along a fixed oblique direction; float64 positions, so only the arithmetic sees the
offset): the carriers marked (local among them), the joint steps, and whether the marked mesh is
detected, with its number of detected carriers. The method is invariant to translation; a mesh
more than :data:`meshmark.watermark.FAR` diagonals out is marked about its own centre
(:func:`meshmark.watermark.far_origin`), so every offset should read like the first.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_crop import mesh_path  # benchmarks/ is on the path

from meshmark.mesh import load_mesh
from meshmark.payload import parse_hex
from meshmark.watermark import detect_arrays, embed_arrays


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=["bunny_12942v"])
    ap.add_argument("--offsets", default="0,1e4,1e6", help="× the diagonal, comma-separated")
    args = ap.parse_args()
    payload = parse_hex("9f3a5c7e12b4d608")
    direction = np.array([0.8, -0.5, 0.3])
    for name in args.meshes:
        mesh = load_mesh(mesh_path(name))
        V0, F = mesh.vertices, mesh.faces
        diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
        for off in (float(x) for x in args.offsets.split(",")):
            V = V0 + off * diag * direction
            t = time.perf_counter()
            W, report = embed_arrays(V, F, payload, key="bench-far")
            det = detect_arrays(W, F, payload, key="bench-far")
            local = sum(r.kind == "local" for r in report.regions)
            print(f"{name:16} offset {off:8.0e} diagonals: {report.n_marked_regions:2d} carriers "
                  f"marked ({local} local), {report.passes} steps, detected "
                  f"{'yes' if det.detected else 'NO'} ({det.n_detected_regions} carriers), "
                  f"{time.perf_counter() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main()
