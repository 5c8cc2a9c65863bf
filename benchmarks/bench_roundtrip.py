"""How often the unattacked marked mesh reads back every bit, over random payloads.

    python benchmarks/bench_roundtrip.py [--payloads 5] [--seed 100] [--method joint|salient|global|local]

For each paper mesh and each of ``--payloads`` random 64-bit payloads, embeds with the default
parameters of ``--method`` (default: joint, the default method) and prints the wrong bins per region
that the extractor reads on the marked mesh (erasures excluded); then the totals. For ``local`` and
``joint`` the report lists only the carriers the blind extractor found, read without a wrong bin and
detected alone, so it also prints how many of the carriers embedded each embedding kept — and for
``joint`` whether the global carrier was among them — and checks with an independent ``detect``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.watermark import detect_arrays, embed_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--payloads", type=int, default=5)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--method", default="joint")
    args = ap.parse_args()
    params = Params(method=args.method)
    regions = clean = wrong = read = tried = glob = detected = runs = 0
    for name in ("bunny_12942v", "spot_9511v", "elephant_12471v"):
        mesh = load_mesh(SHARED / f"{name}.ply")
        for s in range(1, args.payloads + 1):
            bits = np.random.default_rng(args.seed + s).integers(0, 2, 64)
            W, rep = embed_arrays(mesh.vertices, mesh.faces, bits, params=params)
            errs = [r.errors for r in rep.regions]
            runs += 1
            tried += rep.to_dict()["n_tried"]
            glob += any(r.kind == "global" for r in rep.regions)
            detected += detect_arrays(W, mesh.faces, bits, params=params).detected
            regions += len(errs)
            clean += sum(e == 0 for e in errs)
            wrong += sum(errs)
            read += sum(64 - r.erasures for r in rep.regions)
            kinds = "".join("g" if r.kind == "global" else "l" if r.kind == "local" else "r"
                            for r in rep.regions)
            print(f"{name:16} payload {s}: wrong bins per region {errs} ({kinds}), kept "
                  f"{len(errs)}/{rep.to_dict()['n_tried']}, erasures "
                  f"{[r.erasures for r in rep.regions]}, steps {rep.passes}", flush=True)
    print(f"regions reading every bit right: {clean}/{regions}; wrong bins {wrong}/{read}; "
          f"kept {regions}/{tried} carriers embedded; global carrier kept {glob}/{runs}; "
          f"detected {detected}/{runs}")


if __name__ == "__main__":
    main()
