"""Salient-point repeatability under attacks, and the cost of the spectral stage.

Usage::

    python benchmarks/bench_saliency.py            # defaults: points, repeatability table, timings
    python benchmarks/bench_saliency.py --sweep    # parameter sweep used to choose the defaults

Attacks (private to this script; conventions stated here):

* noise   — each coordinate += uniform(-a, a), a = 0.1 % of the bounding-box diagonal, seed 0;
* smooth  — 10 steps of umbrella Laplacian smoothing, v += 0.5 * (mean of 1-ring - v);
* simplify — ``fast_simplification.simplify(V, F, target_reduction=0.3)``;
* ripple  — ``V + n * 0.0015 * diag * sin(2 pi |v - c| / (2 * mean edge))`` along the area-weighted
  vertex normals n, c the centroid (the watermark embedding's perturbation); same vertex order, so
  "ripple exact" is the share of points found again at exactly the same vertex; the exact figure is
  also given over six ripples (three more phases, amplitudes 0.1 % and 0.2 %);
* crop    — a plane normal to an axis removes the 30 % of vertices furthest along +/- that axis (six
  directions; faces touching a removed vertex go too; unreferenced vertices are dropped).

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
    DEFAULT_BOUNDARY,
    DEFAULT_BOUNDARY_MARGIN,
    DEFAULT_K,
    DEFAULT_MIN_PERSISTENCE,
    DEFAULT_MIN_SEPARATION,
    DEFAULT_N_POINTS,
    DEFAULT_SNAP,
    DEFAULT_SNAP_LEVEL,
    DEFAULT_SNAP_RADIUS,
    DEFAULT_T,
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


def vertex_normals(V, F):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    N = np.zeros_like(V)
    for j in range(3):
        np.add.at(N, F[:, j], fn)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def attack_ripple(V, F, amp=0.0015, phase=0.0):
    """Watermark-like perturbation: radial ripple of one-edge scale along the vertex normals."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    mean_edge = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1).mean()
    r = np.linalg.norm(V - V.mean(0), axis=1)
    h = amp * diag(V) * np.sin(2 * np.pi * r / (2 * mean_edge) + phase)
    return V + vertex_normals(V, F) * h[:, None], F, np.arange(len(V))


CROP_DIRS = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]
ATTACKS = {"noise": attack_noise, "smooth": attack_smooth, "simplify": attack_simplify,
           "ripple": attack_ripple}
for _ax, _sg in CROP_DIRS:
    ATTACKS[f"crop{'xyz'[_ax]}{'+' if _sg > 0 else '-'}"] = (
        lambda V, F, _a=_ax, _s=_sg: attack_crop(V, F, axis=_a, sign=_s))
# extra ripples (other phases / amplitudes) for the exact-vertex figure
RIPPLES = [(0.0015, 0.0), (0.0015, np.pi / 2), (0.0015, np.pi), (0.0015, 1.5 * np.pi),
           (0.002, 0.0), (0.001, 0.7)]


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


def _cells(row, names):
    return "".join(f"{row[a][0] * 100:5.0f}%{round(row[a][0] * row[a][1]):2d}/{row[a][1]}"
                   for a in names)


def run_defaults():
    print(f"defaults: t={DEFAULT_T} k={DEFAULT_K} n_points={DEFAULT_N_POINTS} "
          f"min_persistence={DEFAULT_MIN_PERSISTENCE} min_separation={DEFAULT_MIN_SEPARATION} "
          f"boundary_margin={DEFAULT_BOUNDARY_MARGIN} boundary={DEFAULT_BOUNDARY!r} "
          f"snap={DEFAULT_SNAP!r} snap_radius={DEFAULT_SNAP_RADIUS} snap_level={DEFAULT_SNAP_LEVEL}")
    table, exact = {}, {}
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
            km = kept_mask_for(s0.indices, old) if an.startswith("crop") else \
                np.ones(len(s0.indices), bool)
            rep, cnt = repeatability(s0.positions, V, km, s1.positions, r)
            row[an] = (rep, cnt, len(s1.indices))
            if an == "ripple":
                row["ripple exact"] = (float(np.mean(np.isin(s0.indices, s1.indices))),
                                       len(s0.indices), len(s1.indices))
        ex = []
        for amp, ph in RIPPLES:
            s1 = salient_points(attack_ripple(V, F, amp, ph)[0], F)
            ex.append(np.isin(s0.indices, s1.indices))
        exact[name] = np.concatenate(ex)
        table[name] = row
    crops = [a for a in ATTACKS if a.startswith("crop")]
    main_cols = ["noise", "smooth", "simplify", "ripple", "ripple exact"]
    print("\nrepeatability (found again within 2 % of the diagonal / reference points; "
          "ripple exact = same vertex index):")
    print(f"{'mesh':18s}" + "".join(f"{a:>13s}" for a in main_cols) + f"{'crop mean':>11s}")
    for name, row in table.items():
        cm = np.nanmean([row[a][0] for a in crops]) * 100
        print(f"{name:18s}{_cells(row, main_cols).replace('%', '%  ')}{cm:9.1f}%")
    print("\n30 % plane cuts, per direction (found / kept reference points):")
    print(f"{'mesh':18s}" + "".join(f"{a:>10s}" for a in crops))
    for name, row in table.items():
        print(f"{name:18s}{_cells(row, crops)}")
    print(f"\nexact same vertex over {len(RIPPLES)} ripples (amplitude, phase) = "
          + ", ".join(f"({a:g}, {p:.2f})" for a, p in RIPPLES) + ":")
    for name, e in exact.items():
        print(f"  {name:18s} {e.mean() * 100:5.1f}%  ({int(e.sum())}/{e.size})")
    print("\ntiming (best of 3, 1 BLAS thread): spectral = stiffness + mass + eigenpairs(k) + ADF;")
    print("salient_points() on the mesh and on its 30 % +x crop (open: second, Dirichlet solve)")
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
        Vc, Fc, _ = attack_crop(V, F)
        full, crop = np.inf, np.inf
        for _ in range(3 if len(V) < 20000 else 1):
            t0 = time.perf_counter()
            salient_points(V, F)
            full = min(full, time.perf_counter() - t0)
            t0 = time.perf_counter()
            salient_points(Vc, Fc)
            crop = min(crop, time.perf_counter() - t0)
        print(f"  {name:18s} n={len(V):6d}  spectral {best:6.2f} s   salient_points() {full:6.2f} s"
              f"   cropped (n={len(Vc)}) {crop:6.2f} s"
              + ("  (uses 20k proxy)" if len(V) > 20000 else ""))


def run_sweep():
    """Eigenpairs (Neumann, and Dirichlet for the crops) once per (mesh, attack), then variants."""
    from meshmark.saliency import _boundary_vertices

    K = 100
    data = {}
    for name in NAMES:
        V, F = load(MESHES / f"{name}.ply")
        att = {"ref": (V, F, eigenpairs(V, F, K), None, None)}
        for an, fn in ATTACKS.items():
            V2, F2, old = fn(V, F)
            de = None
            if an.startswith("crop"):
                de = eigenpairs(V2, F2, K, dirichlet=_boundary_vertices(F2))
            att[an] = (V2, F2, eigenpairs(V2, F2, K), de, old)
        for j, (amp, ph) in enumerate(RIPPLES[1:]):
            V2 = attack_ripple(V, F, amp, ph)[0]
            att[f"r{j}"] = (V2, F, eigenpairs(V2, F, K), None, None)
        data[name] = (att, 0.02 * diag(V))
        print(f"eigenpairs done for {name}", file=sys.stderr)

    def pts(a, t, k, bnd, bm, snap):
        V, F, (lam, H), de, _ = a
        de = None if de is None else (de[0][:k], de[1][:, :k])
        return salient_points(V, F, t=t, eig=(lam[:k], H[:, :k]), eig_dirichlet=de,
                              boundary=bnd, boundary_margin=bm, snap=snap).indices

    crops = [a for a in ATTACKS if a.startswith("crop")]
    print("t     k   boundary bm   snap     | per mesh: n0 noise smooth simpl ripple crop-mean "
          "crop-min exact(6 ripples) | crop mean, min; other-attack min; exact")
    grid = list(itertools.product([0.1, 0.14, 0.2], [60], ["neumann", "mixed"], [0.0, 0.05],
                                  ["argmax", "centroid"]))
    grid += [(0.14, k, "mixed", 0.0, "centroid") for k in (30, 40, 100)]
    for t, k, bnd, bm, snap in grid:
        cells, allc, oth, exs = [], [], [], []
        for name in NAMES:
            att, r = data[name]
            V = att["ref"][0]
            i0 = pts(att["ref"], t, k, bnd, bm, snap)
            c, cr, ex = [f"{len(i0)}"], [], []
            for an in list(ATTACKS) + [f"r{j}" for j in range(len(RIPPLES) - 1)]:
                a = att[an]
                i1 = pts(a, t, k, bnd, bm, snap)
                if an == "ripple" or an.startswith("r"):
                    ex.append(np.isin(i0, i1))
                if an.startswith("r") and an != "ripple":
                    continue
                old = a[4]
                km = kept_mask_for(i0, old) if old is not None else np.ones(len(i0), bool)
                rep, _ = repeatability(V[i0], V, km, a[0][i1], r)
                if an in crops:
                    cr.append(rep)
                else:
                    oth.append(rep)
                    c.append(f"{rep * 100:3.0f}")
            allc += cr
            ex = np.concatenate(ex)
            exs.append(ex)
            c += [f"{np.nanmean(cr) * 100:3.0f}", f"{np.nanmin(cr) * 100:3.0f}",
                  f"{ex.mean() * 100:3.0f}"]
            cells.append(" ".join(c))
        print(f"{t:<5} {k:3d} {bnd:8s} {bm:<4} {snap:8s} | " + " | ".join(cells)
              + f" | {np.nanmean(allc) * 100:4.1f} {np.nanmin(allc) * 100:3.0f};"
              + f" {np.nanmin(oth) * 100:3.0f}; {np.concatenate(exs).mean() * 100:4.1f}",
              flush=True)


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
