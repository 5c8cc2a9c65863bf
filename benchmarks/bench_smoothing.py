"""The analysis surface's solve, ``(I − λQ) S = V``, by each route (meshmark.smoothing).

For each mesh: CHOLMOD (cholespy) factoring from scratch (what every embedding step did before),
the LDLᵀ factor of meshmark.smoothing refactored on its fixed pattern (the route up to
``DIRECT_MAX_VERTICES``), and Jacobi-preconditioned CG (above it: meshmark's block CG, all three
coordinates in one pass over the matrix) from V and warm-started from the previous solution, with
scipy's CG (the route before, one coordinate at a time, assembly included) beside them; each the
best of ``--repeat`` solves of all three coordinates after a warm-up, with the largest
difference from CHOLMOD's solution relative to the surface's size. The embedder solves once per
joint step (20–30 per embedding), the extractor once.

    python benchmarks/bench_smoothing.py [--meshes bunny_12942v,dragon,igea] [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from provenance import header  # noqa: E402

import meshmark.smoothing as sm  # noqa: E402
from meshmark.io import load_mesh  # noqa: E402
from meshmark.spectral import cotan_stiffness  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def best(f, repeat):
    f()  # warm-up (numba, the symbolic factorisation)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def cholmod(V, F, lam):
    from cholespy import CholeskySolverD, MatrixType

    A = (sp.identity(len(V), format="csc") - lam * cotan_stiffness(V, F)).tocsc()
    A.sort_indices()
    f = CholeskySolverD(A.shape[0], A.indptr.astype(np.int32), A.indices.astype(np.int32),
                        A.data.astype(np.float64), MatrixType.CSC)
    out = np.zeros_like(V)
    f.solve(np.ascontiguousarray(V), out)
    return out


def scipy_cg(V, F, lam):
    """The CG route before session 9: scipy's cg, one coordinate at a time, from V, Jacobi."""
    from scipy.sparse.linalg import cg

    A = (sp.identity(len(V), format="csr") - lam * cotan_stiffness(V, F)).tocsr()
    M = sp.diags(1.0 / A.diagonal())
    return np.column_stack([cg(A, V[:, k], x0=V[:, k].copy(), rtol=sm.CG_RTOL,
                               maxiter=sm.CG_MAX_ITERATIONS, M=M)[0] for k in range(3)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="bunny_12942v,dragon,igea")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"# {header()}; λ = 1 (Params.local_smoothing); best of {args.repeat} after a warm-up; "
          f"meshmark routes: LDLᵀ up to {sm.DIRECT_MAX_VERTICES} vertices, CG above")
    print(f"{'mesh':16s} {'V':>8s} {'CHOLMOD':>9s} {'LDLᵀ refactor':>14s} {'scipy CG':>9s} "
          f"{'CG':>9s} {'CG warm':>9s} {'LDLᵀ err':>9s} {'CG err':>9s} {'warm err':>9s}")
    for name in args.meshes.split(","):
        mesh = load_mesh(MESHES / f"{name}.ply")
        V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        size = float(np.linalg.norm(V.max(0) - V.min(0)))
        t_ch, ref = best(lambda V=V, F=F: cholmod(V, F, 1.0), args.repeat)
        direct = sm.Smoother(F, len(V), 1.0, route="direct")
        t_ldl, s_ldl = best(lambda V=V, s=direct: s(V), args.repeat)
        # CG from V (a fresh Smoother: what the extractor pays, its CSR pattern included) ...
        t_cg, s_cg = best(lambda V=V, F=F: sm.Smoother(F, len(V), 1.0, route="cg")(V),
                          args.repeat)
        t_sci, _ = best(lambda V=V, F=F: scipy_cg(V, F, 1.0), args.repeat)
        # ... and warm-started, as in an embedding step: the previous solution, V moved by
        # white noise of 0.05 % of the size (the embedding's RMS; rougher than its steps)
        moved = V + 5e-4 * size * np.random.default_rng(0).normal(size=V.shape)
        warm = sm.Smoother(F, len(V), 1.0, route="cg")
        times = []
        for _ in range(args.repeat):
            warm(V)
            t = time.perf_counter()
            s_warm = warm(moved)
            times.append(time.perf_counter() - t)
        t_warm = min(times)
        err_warm = np.abs(s_warm - cholmod(moved, F, 1.0)).max() / size
        print(f"{name:16s} {len(V):8d} {t_ch:8.3f}s {t_ldl:13.3f}s {t_sci:8.3f}s {t_cg:8.3f}s "
              f"{t_warm:8.3f}s "
              f"{np.abs(s_ldl - ref).max() / size:9.1e} {np.abs(s_cg - ref).max() / size:9.1e} "
              f"{err_warm:9.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
