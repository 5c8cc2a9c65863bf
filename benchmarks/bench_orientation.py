"""The mark after mirroring the mesh or flipping its faces' orientation, alone and after crops.

    python benchmarks/bench_orientation.py [--cuts N] [MESH ...]

A local carrier's norm origin lies behind the surface along its mean normal, whose sign comes from
the faces' winding; mirroring a mesh (without fixing the winding) or flipping its faces reverses
it, and the extractor reads every carrier at both signs (``meshmark.detection.read_local``). For
each mesh (default: the seven of the crop benchmark, from ../shared/meshes), marked with the
default method, the bench's payload and key:

* uncut: the carriers detected (global / local, of those detected on the marked mesh) and the
  best local correlation after a flip of the faces, a mirror (x negated, faces kept) and both;
* ``--cuts`` plane cuts of 30 % (the crop benchmark's seeds), each detected as cut and as cut then
  mirrored — where the global carrier is lost and only local carriers can carry the mark;
* the same mirrored crops of the unmarked mesh (never detected).
"""

from __future__ import annotations

import argparse
import time

from bench_crop import DEFAULT, mesh_path

from meshmark import attacks
from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.payload import parse_hex
from meshmark.watermark import detect_arrays, embed_arrays

PAYLOAD, KEY = "9f3a5c7e12b4d608", "bench-key"


def _summary(det) -> str:
    g = sum(r.detected for r in det.regions if r.kind == "global")
    loc = [r for r in det.regions if r.kind == "local"]
    best = max((r.correlation for r in loc), default=float("nan"))
    return f"{g}/{sum(r.detected for r in loc):<2d} {best:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=list(DEFAULT))
    ap.add_argument("--cuts", type=int, default=5)
    args = ap.parse_args()
    params = Params()
    bits = parse_hex(PAYLOAD, params.n_bits)
    print("detected carriers global/local and the best local correlation; crops: detected of "
          f"{args.cuts} plane cuts of 30 %")
    print(f"{'mesh':16} {'marked':>7} {'flip faces':>10} {'mirror':>10} {'mirror+flip':>11} "
          f"{'cut':>4} {'cut+mirror':>10} {'unmarked cut+mirror':>19} {'s':>5}")
    for name in args.meshes:
        t = time.perf_counter()
        mesh = load_mesh(mesh_path(name))
        V, F = mesh.vertices, mesh.faces
        W, _ = embed_arrays(V, F, bits, key=KEY, params=params)
        cells = []
        for Wa, Fa in [(W, F), attacks.flip_faces(W, F), attacks.mirror(W, F),
                       attacks.flip_faces(*attacks.mirror(W, F))]:
            cells.append(_summary(detect_arrays(Wa, Fa, bits, key=KEY, params=params)))
        cut = cut_mirror = unmarked = 0
        for k in range(args.cuts):
            seed = 1000 * k + 30  # the seeds of bench_crop.py's 30 % plane cuts
            Wc, Fc = attacks.crop_plane(W, F, 0.3, seed=seed)
            cut += detect_arrays(Wc, Fc, bits, key=KEY, params=params).detected
            cut_mirror += detect_arrays(*attacks.mirror(Wc, Fc), bits, key=KEY,
                                        params=params).detected
            Vc, Gc = attacks.crop_plane(V, F, 0.3, seed=seed)
            unmarked += detect_arrays(*attacks.mirror(Vc, Gc), bits, key=KEY,
                                      params=params).detected
        print(f"{name:16} {cells[0]:>7} {cells[1]:>10} {cells[2]:>10} {cells[3]:>11} "
              f"{cut:>4} {cut_mirror:>10} {unmarked:>19} {time.perf_counter() - t:5.0f}",
              flush=True)


if __name__ == "__main__":
    main()
