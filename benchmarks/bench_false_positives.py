"""False positives of the default method: wrong keys on marked meshes, any payload on unmarked ones.

    python benchmarks/bench_false_positives.py [MESH ...] [--keys 1000] [--seed 0]

For each mesh (default: the three paper meshes in ../shared/meshes), marks a random 64-bit payload
with a key (method ``joint``), then reads every carrier once — the global one and every local carrier
the blind search finds, on the marked and on the unmarked mesh — and decides (the detector's own
:func:`meshmark.detection.detect_from`: every reading corrected, the false-positive budget shared
equally by the global carrier and each reach's local carriers) for ``--keys`` wrong keys on the
marked mesh and ``--keys`` random payloads under the right key on the unmarked mesh. Reading is
key-independent (the keys only permute and mask the bins), so one search serves every key. Printed:
detections (should be 0), the smallest whole-mesh false-positive probability seen, and the true key's
verdict.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.watermark import decide_readings as decide
from meshmark.watermark import embed_arrays
from meshmark.watermark import read_carriers as readings

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--keys", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    paths = [Path(m) for m in args.meshes] or [SHARED / f"{n}.ply" for n in
                                               ("bunny_12942v", "spot_9511v", "elephant_12471v")]
    params = Params(method="joint")
    for path in paths:
        mesh = load_mesh(path)
        V, F = mesh.vertices, mesh.faces
        rng = np.random.default_rng(args.seed)
        bits = rng.integers(0, 2, 64)
        key = f"fp-{args.seed}"
        W, _ = embed_arrays(V, F, bits, key=key, params=params)
        marked, unmarked = readings(W, F, params), readings(V, F, params)
        true = decide(marked, key, bits, params)
        hits_key = hits_payload = 0
        fpp_min = 1.0
        for k in range(args.keys):
            d = decide(marked, f"wrong-{k}", bits, params)
            hits_key += d.detected
            fpp_min = min(fpp_min, d.false_positive_probability)
            p = rng.integers(0, 2, 64)
            if p.min() == p.max():
                continue
            d = decide(unmarked, key, p, params)
            hits_payload += d.detected
            fpp_min = min(fpp_min, d.false_positive_probability)
        print(f"{path.stem:16} readings marked {len(marked)}, unmarked {len(unmarked)}; true key "
              f"{'detected' if true.detected else 'NOT detected'} ({true.n_detected_regions} "
              f"carriers); wrong keys detected {hits_key}/{args.keys}; random payloads on the "
              f"unmarked mesh detected {hits_payload}/{args.keys}; smallest false-positive "
              f"probability {fpp_min:.3g}", flush=True)


if __name__ == "__main__":
    main()
