"""Fast Marching benchmark: meshmark vs potpourri3d (geometry-central) FMM and heat method.

For each mesh and source count, the three solvers run interleaved in the same loop (the machine is
shared: only ratios within one run mean something). meshmark's ``fast_marching`` is timed whole
(input checks, CSR adjacency, edge lengths, obtuse unfolding, march); potpourri3d's solvers are built
beforehand (their set-up, e.g. the heat method's factorisation, is reported separately and not in
the ratio). numba's first-call time (compile, or load from the on-disk cache) is reported apart.
Accuracy is against exact polyhedral geodesics (pygeodesic, MMP algorithm), on vertices farther
than 2 % of the bounding-box diagonal from every source.

    python benchmarks/bench_geodesic.py [--reps 15] [--meshes bunny_12942v igea] [--no-exact]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _load(name):
    m = trimesh.load(MESHES / f"{name}.ply", process=False)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _err(d, exact, far):
    rel = np.abs(d[far] - exact[far]) / exact[far]
    return f"mean {100 * rel.mean():6.3f} %  max {100 * rel.max():7.3f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--meshes", nargs="+", default=["bunny_12942v", "igea"])
    ap.add_argument("--no-exact", action="store_true", help="skip the exact-geodesic accuracy")
    args = ap.parse_args()

    import potpourri3d as pp3d

    t0 = time.perf_counter()
    from meshmark.geodesic import fast_marching

    tiny = trimesh.creation.icosphere(subdivisions=1)
    for upd in ("point", "kimmel-sethian"):
        fast_marching(tiny.vertices, tiny.faces, [0], update=upd)
    print(f"numba first call (import + compile or cache load), both updates: "
          f"{time.perf_counter() - t0:.2f} s  [excluded from the timings below]")

    for name in args.meshes:
        V, F = _load(name)
        n = len(V)
        diag = np.linalg.norm(V.max(0) - V.min(0))
        t = time.perf_counter()
        fmm = pp3d.MeshFastMarchingDistanceSolver(V, F)
        t_fmm_build = time.perf_counter() - t
        t = time.perf_counter()
        heat = pp3d.MeshHeatMethodDistanceSolver(V, F)
        t_heat_build = time.perf_counter() - t
        print(f"\n== {name}: {n} vertices, {len(F)} faces; potpourri3d set-up (not timed below): "
              f"FMM {1e3 * t_fmm_build:.1f} ms, heat {1e3 * t_heat_build:.1f} ms")
        rng = np.random.default_rng(0)
        for k in (1, 8):
            src = np.sort(rng.choice(n, size=k, replace=False)).astype(np.int64)
            curves = [[(int(s), [])] for s in src]
            heat_run = (
                (lambda src=src, heat=heat: heat.compute_distance(int(src[0]))) if k == 1
                else (lambda src=src, heat=heat: heat.compute_distance_multisource(
                    [int(s) for s in src]))
            )
            runs = {
                "meshmark point": lambda src=src, V=V, F=F: fast_marching(V, F, src)[0],
                "meshmark KS": lambda src=src, V=V, F=F: fast_marching(
                    V, F, src, update="kimmel-sethian")[0],
                "pp3d FMM": lambda curves=curves, fmm=fmm: fmm.compute_distance(curves),
                "pp3d heat": heat_run,
            }
            out = {key: f() for key, f in runs.items()}  # warm-up + results
            times = {key: [] for key in runs}
            for _ in range(args.reps):
                for key, f in runs.items():
                    t = time.perf_counter()
                    f()
                    times[key].append(time.perf_counter() - t)
            med = {key: float(np.median(v)) for key, v in times.items()}
            per_rep = np.array(times["pp3d FMM"]) / np.array(times["meshmark point"])
            print(f"-- {k} source(s), {args.reps} interleaved repetitions, median times:")
            for key in runs:
                print(f"   {key:15s} {1e3 * med[key]:8.2f} ms")
            print(f"   speed-up meshmark point vs pp3d FMM: {med['pp3d FMM'] / med['meshmark point']:.2f}x"
                  f" (median of per-repetition ratios {np.median(per_rep):.2f}x); "
                  f"KS vs pp3d FMM: {med['pp3d FMM'] / med['meshmark KS']:.2f}x; "
                  f"point vs pp3d heat: {med['pp3d heat'] / med['meshmark point']:.2f}x")
            if args.no_exact:
                continue
            import pygeodesic.geodesic as pg

            t = time.perf_counter()
            exact, _ = pg.PyGeodesicAlgorithmExact(V, F.astype(np.int32)).geodesicDistances(
                src.astype(np.int32), None)
            t_exact = time.perf_counter() - t
            far = exact > 0.02 * diag
            print(f"   accuracy vs exact geodesics (pygeodesic, {t_exact:.1f} s), {far.sum()} vertices:")
            for key, d in out.items():
                print(f"   {key:15s} {_err(np.asarray(d).ravel(), exact, far)}")


if __name__ == "__main__":
    main()
