"""Blind recovery of local carriers after crops (the geometry half of the cropping issue).

    python benchmarks/bench_carriers.py [MESH ...] [--cuts 5] [--seed 0] [--band 0.10 0.22]
                                        [--separation 1.2] [--tol 1e-4]

For each mesh (default: the paper's three and bimba, casting, fandisk from ../shared/meshes), the
embedder's carriers are chosen (:func:`meshmark.search.choose_carriers`, on the analysis surface
:func:`meshmark.smoothing.analysis_surface`, as the local method does); then for ``--cuts``
random crops of each kind — plane cuts removing 10 / 30 / 50 % of the area, and balls keeping 50 %
around a random vertex — the blind search (:func:`meshmark.search.find_pairs`) runs on the
cropped mesh. Printed per mesh and kind: carriers the crop left whole (both balls), how many of
those the search found again (centre and radius within ``--tol`` × the diagonal: 1e-4, a tenth of
a local bin width; the analysis surface changes a little near a cut, so not exactly), the crops in
which at least one carrier was left whole / was found, the readings the search returned (what a
detector would have to correct for) and its time. No payload is embedded: this measures whether
the extractor can find the carriers, not whether it can read them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from meshmark import attacks
from meshmark.balls import ball
from meshmark.mesh import load_mesh
from meshmark.search import LocalSearch, choose_carriers, find_pairs
from meshmark.smoothing import analysis_surface
from meshmark.surface import geometry

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "casting", "fandisk")
KINDS = (("plane", 0.10), ("plane", 0.30), ("plane", 0.50), ("ball", 0.50))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--cuts", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tol", type=float, default=1e-4,
                    help="found = centre and radius within this × the diagonal (default 1e-4, a "
                         "tenth of a bin width)")
    ap.add_argument("--separation", type=float, default=1.2,
                    help="chosen carriers' centres at least this × the smaller radius apart")
    ap.add_argument("--band", type=float, nargs=2, default=(0.10, 0.22),
                    help="radius band of the chosen carriers, × the diagonal")
    args = ap.parse_args()
    paths = [Path(m) for m in args.meshes] or [SHARED / f"{n}.ply" for n in DEFAULT]
    lo, hi = args.band
    # the search must reach radii a crop makes look larger (up to ~1.7× on a 50 % cut)
    # (rounded, so that the default band searches exactly LocalSearch()'s grid of radii)
    search = LocalSearch(radius_min=round(0.7 * lo, 9), radius_max=round(1.7 * hi, 9))
    print(f"{'mesh':16} {'crop':10} {'whole':>6} {'found':>6} {'cuts≥1 whole':>13} "
          f"{'cuts≥1 found':>13} {'readings':>9} {'search s':>9}")
    for path in paths:
        mesh = load_mesh(path)
        V, F = mesh.vertices, mesh.faces
        # on the analysis surface, as the local method finds its carriers
        g = geometry(analysis_surface(V, F), F)
        t0 = time.perf_counter()
        c, p, R = find_pairs(g, search)
        t_find = time.perf_counter() - t0
        sel = choose_carriers(g, c, p, R, search, radius_band=(lo, hi), separation=args.separation)
        c, p, R = c[sel], p[sel], R[sel]
        print(f"{path.stem:16} carriers {len(c)}, R/diag {np.round(np.sort(R / g.diagonal), 3)}, "
              f"search on the whole mesh {t_find:.1f} s", flush=True)
        for kind, frac in KINDS:
            whole = found = any_whole = any_found = 0
            readings, secs = [], []
            for k in range(args.cuts):
                seed = args.seed + 1000 * k + int(100 * frac)
                if kind == "plane":
                    V2, F2, vmap = attacks.crop_plane(V, F, frac, seed=seed, return_map=True)
                else:
                    V2, F2, vmap = attacks.crop_ball(V, F, frac, seed=seed, return_map=True)
                kept = np.zeros(len(V), bool)
                kept[vmap] = True
                g2 = geometry(analysis_surface(V2, F2), F2)
                t0 = time.perf_counter()
                c2, _, R2 = find_pairs(g2, search)
                secs.append(time.perf_counter() - t0)
                readings.append(len(c2))
                w = f = 0
                for i in range(len(c)):
                    if not (kept[ball(g, c[i], R[i])].all() and kept[ball(g, p[i], R[i])].all()):
                        continue
                    w += 1
                    if len(c2):
                        err = np.min(np.linalg.norm(c2 - c[i], axis=1) + np.abs(R2 - R[i]))
                        f += err < args.tol * g.diagonal
                whole += w
                found += f
                any_whole += w > 0
                any_found += f > 0
            label = f"{kind} {int(frac * 100)}%" + (" kept" if kind == "ball" else "")
            print(f"{path.stem:16} {label:10} {whole:6d} {found:6d} {any_whole:>9d}/{args.cuts:<3d} "
                  f"{any_found:>9d}/{args.cuts:<3d} {int(np.median(readings)):9d} "
                  f"{np.median(secs):9.1f}", flush=True)


if __name__ == "__main__":
    main()
