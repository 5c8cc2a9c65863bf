"""What the shared false-positive budget buys: detections after strong whole-surface attacks and
crops, decided with the budget split between the global carrier and the local carriers (the
detector, :func:`meshmark.detection.detect_from`) and pooled over all readings (the rule before).

    python benchmarks/bench_budget.py [MESH ...] [--seeds 3] [--seed 0]

For each mesh (default: the seven of ``bench_crop.py``) a random 64-bit payload is marked with a key
(the default method), then every attack below runs with ``--seeds`` seeds; each attacked copy is
read once (the readings do not depend on the rule) and decided both ways: split — each reading's
``p_corrected`` — and pooled — Šidák over every reading alike, ``1 − (1 − p)^K ≤ 1e-6``. The same
for the unmarked mesh under the same attacks (false positives; should be 0 both ways). Printed per
mesh and attack: marked copies detected split / pooled, unmarked copies detected split / pooled,
and the global carrier's correlation (median).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from meshmark import attacks
from meshmark.mesh import load_mesh
from meshmark.params import Params
from meshmark.statistics import familywise
from meshmark.watermark import detect_from, embed_arrays, extract_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "casting", "fandisk", "dragon")

#: label -> attack of (V, F, seed); the grid's strongest settings and two crops
ATTACKS = {
    "noise 0.3 %": lambda V, F, s: attacks.noise(V, F, 0.3, seed=s),
    "noise 0.5 %": lambda V, F, s: attacks.noise(V, F, 0.5, seed=s),
    "smoothing 30": lambda V, F, s: attacks.smooth(V, F, 30),
    "smoothing 50": lambda V, F, s: attacks.smooth(V, F, 50),
    "quantization 8 bits": lambda V, F, s: attacks.quantize(V, F, 8),
    "simplification 70 %": lambda V, F, s: attacks.simplify(V, F, 0.7, seed=s),
    "plane cut 30 %": lambda V, F, s: attacks.crop_plane(V, F, 0.3, seed=s),
    "plane cut 50 %": lambda V, F, s: attacks.crop_plane(V, F, 0.5, seed=s),
}
#: attacks that do not depend on the seed run once
SEEDLESS = {"smoothing 30", "smoothing 50", "quantization 8 bits"}


def decide(V, F, key, bits, params):
    """(split, pooled, global correlation) for one suspect."""
    det = detect_from(extract_arrays(V, F, key=key, params=params), bits, params)
    k = len(det.regions)
    pooled = any(familywise(r.p_value, k) <= params.false_positive_rate for r in det.regions)
    glob = [r.correlation for r in det.regions if r.kind == "global"]
    return det.detected, pooled, (glob[0] if glob else float("nan"))


def run(name: str, seeds: int, seed: int) -> str:
    mesh = load_mesh(SHARED / f"{name}.ply")
    V, F = mesh.vertices, mesh.faces
    params = Params()
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2, 64)
    key = f"bench-budget-{seed}"
    W, report = embed_arrays(V, F, bits, key=key, params=params)
    lines = [f"{name:16s} {report.n_regions} carriers marked"]
    for label, attack in ATTACKS.items():
        runs = [seed] if label in SEEDLESS else [seed + 100 * i for i in range(seeds)]
        got = np.zeros(4, dtype=int)
        corr = []
        for s in runs:
            split, pooled, g = decide(*attack(W, F, s)[:2], key, bits, params)
            got[:2] += (split, pooled)
            corr.append(g)
            u_split, u_pooled, _ = decide(*attack(V, F, s)[:2], key, bits, params)
            got[2:] += (u_split, u_pooled)
        lines.append(f"{name:16s}   {label:20s} detected split {got[0]}/{len(runs)}, pooled "
                     f"{got[1]}/{len(runs)}; unmarked {got[2]} / {got[3]}; global corr "
                     f"{np.nanmedian(corr):.2f}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=list(DEFAULT))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"default method, {args.seeds} seeds per seeded attack; split = the detector's rule, "
          "pooled = Šidák over all readings")
    for name in args.meshes:
        print(run(name, args.seeds, args.seed), flush=True)


if __name__ == "__main__":
    main()
