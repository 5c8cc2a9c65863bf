"""Salient-point repeatability under attacks, and the cost of the spectral stage.

Usage::

    python benchmarks/bench_saliency.py            # defaults: points, repeatability table, timings
    python benchmarks/bench_saliency.py --sweep    # parameter sweep used to choose the defaults

Attacks (private to this script; conventions stated here):

* noise   — each coordinate += uniform(-a, a), a = 0.1 % of the bounding-box diagonal, seed 0;
* smooth  — 10 steps of umbrella Laplacian smoothing, v += 0.5 * (mean of 1-ring - v);
* simplify — ``fast_simplification.simplify(V, F, target_reduction=0.3)``;
* crop    — a plane normal to the x axis removes the 30 % of vertices of largest x (faces touching a
  removed vertex go too; unreferenced vertices are dropped).

Repeatability = share of the original salient points (for crop: of those whose vertex is kept) that
have an attacked salient point within 2 % of the original bounding-box diagonal (Euclidean).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from meshmark.saliency import (
    DEFAULT_BOUNDARY_MARGIN,
    DEFAULT_K,
    DEFAULT_MIN_PERSISTENCE,
    DEFAULT_MIN_SEPARATION,
    DEFAULT_N_POINTS,
    DEFAULT_T,
    _select,
    adf,
    salient_points,
)
from meshmark.spectral import cotan_stiffness, eigenpairs, lumped_mass

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
NAMES = ["bunny_12942v", "elephant_12471v", "spot_9511v"]


def load(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        from meshmark.mesh import load_mesh  # written by another helper; may not exist yet

        m = load_mesh(path)
        V, F = (m.vertices, m.faces) if hasattr(m, "vertices") else m[:2]
    except ImportError:
        import trimesh

        m = trimesh.load(path, process=False)
        V, F = m.vertices, m.faces
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)


def diag(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def attack_noise(V, F, seed=0):
    a = 1e-3 * diag(V)
    return V + np.random.default_rng(seed).uniform(-a, a, V.shape), F, np.arange(len(V))


def attack_smooth(V, F, steps=10, lam=0.5):
    n = len(V)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(float)
    deg = np.asarray(A.sum(1)).ravel()
    W = sp.diags(1.0 / np.maximum(deg, 1)) @ A
    X = V.copy()
    for _ in range(steps):
        X = X + lam * (W @ X - X)
    return X, F, np.arange(n)


def attack_simplify(V, F, reduction=0.3):
    import fast_simplification

    V2, F2 = fast_simplification.simplify(V, F.astype(np.int32), target_reduction=reduction)
    return np.asarray(V2, float), np.asarray(F2, np.int64), None


def attack_crop(V, F, share=0.3, axis=0, sign=1.0):
    x = sign * V[:, axis]
    thr = np.quantile(x, 1.0 - share)
    keep_v = x < thr
    keep_f = keep_v[F].all(1)
    F2 = F[keep_f]
    used = np.zeros(len(V), bool)
    used[F2.ravel()] = True
    old = np.flatnonzero(used)
    remap = np.full(len(V), -1)
    remap[old] = np.arange(len(old))
    return V[old], remap[F2], old


CROP_DIRS = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]
ATTACKS = {"noise": attack_noise, "smooth": attack_smooth, "simplify": attack_simplify,
           "crop": attack_crop}


def repeatability(P, Vorig, kept_mask, Q, r):
    """Share of P (rows of positions, restricted to kept_mask) with a Q point within r."""
    P = P[kept_mask]
    if len(P) == 0:
        return float("nan"), 0
    if len(Q) == 0:
        return 0.0, len(P)
    d = np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2).min(1)
    return float(np.mean(d <= r)), len(P)


def kept_mask_for(sp_idx, old):
    if old is None:
        return np.ones(len(sp_idx), bool)
    keep = np.zeros(int(max(sp_idx.max() + 1, old.max() + 1)), bool)
    keep[old] = True
    return keep[sp_idx]


def run_defaults():
    print(f"defaults: t={DEFAULT_T} k={DEFAULT_K} n_points={DEFAULT_N_POINTS} "
          f"min_persistence={DEFAULT_MIN_PERSISTENCE} min_separation={DEFAULT_MIN_SEPARATION} "
          f"boundary_margin={DEFAULT_BOUNDARY_MARGIN}")
    table = {}
    for name in NAMES:
        V, F = load(MESHES / f"{name}.ply")
        r = 0.02 * diag(V)
        s0 = salient_points(V, F)
        print(f"\n{name}: {len(V)} vertices, {len(s0.indices)} salient points (lambda2={s0.lambda2:.4g})")
        for i, p, a, q in zip(s0.indices, s0.positions, s0.adf, s0.persistence, strict=True):
            print(f"  v{i:6d}  pos=({p[0]: .4f},{p[1]: .4f},{p[2]: .4f})  adf*A={a:.4f}  pers={q:.3f}")
        row = {}
        for an, fn in ATTACKS.items():
            V2, F2, old = fn(V, F)
            s1 = salient_points(V2, F2)
            km = kept_mask_for(s0.indices, old) if an == "crop" else np.ones(len(s0.indices), bool)
            rep, cnt = repeatability(s0.positions, V, km, s1.positions, r)
            row[an] = (rep, cnt, len(s1.indices))
        table[name] = row
    print("\nrepeatability (found again / reference points; attacked mesh point count):")
    print(f"{'mesh':18s}" + "".join(f"{a:>20s}" for a in ATTACKS))
    for name, row in table.items():
        cells = "".join(f"{row[a][0] * 100:9.0f}% ({round(row[a][0] * row[a][1])}/{row[a][1]};"
                        f" {row[a][2]:2d})" for a in ATTACKS)
        print(f"{name:18s}{cells}")
    print("\ntiming of stiffness + mass + eigenpairs(k) + ADF (best of 3, 1 BLAS thread):")
    for name in NAMES + ["igea"]:
        V, F = load(MESHES / f"{name}.ply")
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            cotan_stiffness(V, F)
            lumped_mass(V, F)
            lam, H = eigenpairs(V, F, DEFAULT_K)
            adf(lam, H, DEFAULT_T)
            best = min(best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        salient_points(V, F)
        full = time.perf_counter() - t0
        print(f"  {name:18s} n={len(V):6d}  spectral stage {best:6.2f} s   "
              f"salient_points() {full:6.2f} s" + ("  (uses 20k proxy)" if len(V) > 20000 else ""))


def run_sweep():
    """Eigenpairs once per (mesh, attack) with k=100, then every selection variant."""
    data = {}
    for name in NAMES:
        V, F = load(MESHES / f"{name}.ply")
        ref = (V, F, eigenpairs(V, F, 100), None)
        att = {}
        for an, fn in ATTACKS.items():
            V2, F2, old = fn(V, F)
            att[an] = (V2, F2, eigenpairs(V2, F2, 100), old)
        for axis, sign in CROP_DIRS[1:]:
            V2, F2, old = attack_crop(V, F, axis=axis, sign=sign)
            att[f"crop{axis}{sign:+.0f}"] = (V2, F2, eigenpairs(V2, F2, 100), old)
        data[name] = (ref, att, 0.02 * diag(V))
        print(f"eigenpairs done for {name}", file=sys.stderr)

    def pts(V, F, eig, t, k, npts, mp, ms, bm):
        lam, H = eig[0][:k], eig[1][:, :k]
        dbl = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
        area = 0.5 * dbl.sum()
        field = adf(lam, H, t) * area
        idx, _ = _select(V, F, field, area, npts, mp, ms, bm)
        return idx

    grid = itertools.product([0.05, 0.1, 0.2, 0.4], [60, 100], [6, 8], [0.02],
                             [0.1, 0.15], [0.0, 0.03, 0.05, 0.1])
    print("t     k  n  minp  sep   bm | per mesh: n0 noise smooth simpl crop(+x) crop(6 dirs)"
          " | mean min (4 attacks) | mean of crop(6 dirs)")
    for t, k, npts, mp, ms, bm in grid:
        if (t < 0.1) != (k == 100):
            continue
        reps, cells, crops = [], [], []
        for name in NAMES:
            (V, F, eig, _), att, r = data[name]
            i0 = pts(V, F, eig, t, k, npts, mp, ms, bm)
            c = [f"{len(i0)}"]
            cr = []
            for an in att:
                V2, F2, eig2, old = att[an]
                i1 = pts(V2, F2, eig2, t, k, npts, mp, ms, bm)
                km = kept_mask_for(i0, old) if old is not None else np.ones(len(i0), bool)
                rep, _ = repeatability(V[i0], V, km, V2[i1], r)
                if an.startswith("crop"):
                    cr.append(rep)
                    crops.append(rep)
                if an in ATTACKS:
                    reps.append(rep)
                    c.append(f"{rep * 100:3.0f}")
            c.append(f"{np.nanmean(cr) * 100:3.0f}")
            cells.append(" ".join(c))
        reps = np.array(reps)
        print(f"{t:<5} {k:3d} {npts} {mp:<5} {ms:<5} {bm:<4} | " + " | ".join(cells)
              + f" | {np.nanmean(reps) * 100:4.0f} {np.nanmin(reps) * 100:4.0f}"
              + f" | {np.nanmean(crops) * 100:4.0f}", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sweep", action="store_true")
    args = ap.parse_args()
    if args.sweep:
        run_sweep()
    else:
        run_defaults()


if __name__ == "__main__":
    main()
