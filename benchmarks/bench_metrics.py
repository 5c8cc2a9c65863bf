"""Our Metro-style Hausdorff distance against MeshLab's (pymeshlab), and timings.

Run:  python benchmarks/bench_metrics.py [--mesh PATH] [--samples N]

Compares, on a real mesh, ``meshmark.metrics.surface_distances`` with pymeshlab's
``get_hausdorff_distance`` (Metro's implementation; sampleface=True and a large samplenum, both
directions, two-sided = max) for a noised copy (0.1 % uniform noise) and simplified copies (30 %,
fast and qslim). Also times the two exact point-to-triangle back-ends that were candidates
(libigl, point-cloud-utils) and the attacks. Needs the optional ``pymeshlab`` package.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh
from threadpoolctl import threadpool_limits

from meshmark import attacks, metrics

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _timed(fn, *args, repeat=3, **kw):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args, **kw)
        best = min(best, time.perf_counter() - t)
    return out, best


def _meshlab_hausdorff(V1, F1, V2, F2, n):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V1, F1.astype(np.int32)))
    ms.add_mesh(pymeshlab.Mesh(V2, F2.astype(np.int32)))
    kw = dict(samplevert=True, sampleface=True, sampleedge=False, samplenum=n)
    a = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, **kw)
    b = ms.get_hausdorff_distance(sampledmesh=1, targetmesh=0, **kw)
    return {
        "hausdorff": max(a["max"], b["max"]),
        "rms": max(a["RMS"], b["RMS"]),
        "mean": max(a["mean"], b["mean"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default=str(MESHES / "bunny_12942v.ply"))
    ap.add_argument("--samples", type=int, default=200_000)
    args = ap.parse_args()

    m = trimesh.load(args.mesh, process=False)
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    print(f"mesh {Path(args.mesh).name}: {len(V)} V, {len(F)} F, bbox diagonal {diag:.4g}")
    print(f"samples per side: {args.samples} (+ vertices)\n")

    with threadpool_limits(1):
        # --- back-ends for exact point-to-triangle distance --------------------------------------
        import igl
        import point_cloud_utils as pcu

        P = metrics.sample_surface(V, F, args.samples, seed=0)
        P = P + np.random.default_rng(1).normal(scale=1e-3 * diag, size=P.shape)
        (d_igl, _, _), t_igl = _timed(igl.point_mesh_squared_distance, P, V, F)
        (d_pcu, _, _), t_pcu = _timed(pcu.closest_points_on_mesh, P, V, F.astype(np.int32))
        print(f"point-to-mesh distance, {len(P)} query points:")
        print(f"  libigl point_mesh_squared_distance   {t_igl * 1e3:7.1f} ms")
        print(f"  point-cloud-utils closest_points     {t_pcu * 1e3:7.1f} ms")
        print(f"  max |difference|                     {np.abs(np.sqrt(d_igl) - d_pcu).max():.2e}\n")

        # --- attacked copies ----------------------------------------------------------------------
        cases = {}
        (cases["noise 0.1%"], t) = _timed(attacks.noise, V, F, 0.1, seed=0)
        print(f"attack noise 0.1%        {t * 1e3:7.1f} ms")
        (cases["noise 0.5%"], t) = _timed(attacks.noise, V, F, 0.5, seed=0)
        (cases["smooth 10"], t) = _timed(attacks.smooth, V, F, 10)
        print(f"attack smooth 10 it      {t * 1e3:7.1f} ms")
        (cases["simplify 30% fast"], t) = _timed(attacks.simplify, V, F, 0.3)
        print(f"attack simplify 30% fast {t * 1e3:7.1f} ms")
        (cases["simplify 30% qslim"], t) = _timed(attacks.simplify, V, F, 0.3, method="qslim")
        print(f"attack simplify 30% qslim{t * 1e3:7.1f} ms")
        (_, t) = _timed(attacks.crop_ball, V, F, 0.5)
        print(f"attack crop_ball 50%     {t * 1e3:7.1f} ms")
        (_, t) = _timed(attacks.crop_plane, V, F, 0.3)
        print(f"attack crop_plane 30%    {t * 1e3:7.1f} ms\n")

        try:
            import pymeshlab  # noqa: F401

            have_meshlab = True
        except ImportError:
            have_meshlab = False
            print("pymeshlab not installed: MeshLab comparison skipped\n")

        hdr = f"{'case':20s} {'ours HD':>10s} {'Metro HD':>10s} {'ratio':>6s} " \
              f"{'ours RMS':>10s} {'Metro RMS':>10s} {'HD/diag':>9s} {'t ours':>8s} {'t Metro':>8s}"
        print(hdr)
        for name, (V2, F2) in cases.items():
            d, t_ours = _timed(metrics.surface_distances, V, F, V2, F2,
                               n_samples=args.samples, repeat=1)
            if have_meshlab:
                ml, t_ml = _timed(_meshlab_hausdorff, V, F, V2, F2, args.samples, repeat=1)
                print(f"{name:20s} {d.hausdorff:10.4g} {ml['hausdorff']:10.4g} "
                      f"{d.hausdorff / ml['hausdorff']:6.3f} {d.rms:10.4g} {ml['rms']:10.4g} "
                      f"{d.hausdorff_relative:9.2e} {t_ours:7.2f}s {t_ml:7.2f}s")
            else:
                print(f"{name:20s} {d.hausdorff:10.4g} {'-':>10s} {'-':>6s} {d.rms:10.4g} "
                      f"{'-':>10s} {d.hausdorff_relative:9.2e} {t_ours:7.2f}s")

        # sampling error of the estimates: spread over seeds, and Metro with 10x the samples
        for name in ("noise 0.1%", "simplify 30% qslim"):
            V2, F2 = cases[name]
            hs = [metrics.hausdorff_distance(V, F, V2, F2, n_samples=args.samples, seed=s)
                  for s in range(5)]
            line = (f"\n{name}: our HD over 5 seeds: min {min(hs):.4g} max {max(hs):.4g} "
                    f"(spread {(max(hs) - min(hs)) / np.mean(hs):.1%})")
            if have_meshlab:
                ml = _meshlab_hausdorff(V, F, V2, F2, 10 * args.samples)
                line += f"; Metro with {10 * args.samples} samples: {ml['hausdorff']:.4g}"
            print(line)
        print("(every HD here is a max of exact distances of surface points, i.e. a lower bound of "
              "the true HD:\n the larger of two estimates is the better one)")

if __name__ == "__main__":
    main()
