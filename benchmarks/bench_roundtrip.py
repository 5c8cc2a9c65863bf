"""How often the unattacked marked mesh reads back every bit, over random payloads.

    python benchmarks/bench_roundtrip.py [--payloads 5] [--seed 100] [--method salient|global|local]

For each paper mesh and each of ``--payloads`` random 64-bit payloads, embeds with the default
parameters of ``--method`` (default: salient) and prints the wrong bins per region that the extractor
reads on the marked mesh (erasures excluded); then the totals. For ``local`` the report lists only the
carriers the blind extractor found and read back, so it also prints how many carriers each embedding
kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.watermark import embed_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--payloads", type=int, default=5)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--method", default="salient")
    args = ap.parse_args()
    params = Params(method=args.method)
    regions = clean = wrong = read = 0
    for name in ("bunny_12942v", "spot_9511v", "elephant_12471v"):
        mesh = load_mesh(SHARED / f"{name}.ply")
        for s in range(1, args.payloads + 1):
            bits = np.random.default_rng(args.seed + s).integers(0, 2, 64)
            _, rep = embed_arrays(mesh.vertices, mesh.faces, bits, params=params)
            errs = [r.errors for r in rep.regions]
            regions += len(errs)
            clean += sum(e == 0 for e in errs)
            wrong += sum(errs)
            read += sum(64 - r.erasures for r in rep.regions)
            print(f"{name:16} payload {s}: wrong bins per region {errs}, passes {rep.passes}", flush=True)
    print(f"regions reading every bit right: {clean}/{regions}; wrong bins {wrong}/{read}")


if __name__ == "__main__":
    main()
