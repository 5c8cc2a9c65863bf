"""Shaped displacements (issue 12, item 3): which displacement field of Cho's whole-mesh carrier buys
the most robustness per unit of RMS distortion?

    python benchmarks/bench_shaping.py [MESH ...] [--strengths 0.02,0.04,0.07,0.1,0.15]
                                       [--payloads 3] [--variants cho,mask:1,aware:0.1:20,...]

Every variant writes the same 64 bins of Cho's global carrier (area-weighted centroid, tail-mean
range, radial moves) with the same damped fixed point — push every bin still short of its target
½ ± α by Cho's in-bin power map (eq. 11), step 0.7 of it, re-measure, until every bin reads with
margin 0.95 — and differs only in where the push goes:

``cho``
    Cho's power map as it is: a vertex's norm change depends only on where it sits in its bin.
``mask:P``
    The power map's move of each vertex scaled by ``|n·u|^P`` (n its normal, u the radial
    direction): more where the surface faces the centroid, where a bin is a wide band on the surface
    (a low-frequency pattern that smoothing keeps), less where the surface runs radially and the
    bins are thin stripes. Masking by local structure, as Rolland-Nevière et al. (ICIP 2014) do.
``laplace:K``
    Least roughness: each step is the field ``x`` closest to Cho's push ``x̂`` (area-weighted) with
    the least cotan-Laplacian energy, ``min Σ m_v |x_v − x̂_v|² + K·h² xᵀ(−Q)x`` (Q the cotan
    stiffness of eq. 3, m the lumped mass, h the mean edge length): ``(M − K h² Q) x = M x̂``, one
    sparse factor per mesh. Issue 12's "weights that penalise the roughness of the displacement
    field"; the fixed point pushes what the smoothed steps leave short.
``aware:K:T``
    Smoothing-aware: each step also pushes the bins of the marked mesh smoothed by T steps of the
    attack's own umbrella operator S (λ 0.03), carried back to the vertices by the adjoint of S^T,
    × K — a smooth displacement field that moves what smoothing leaves of the bins. The step stops
    when the bins read with margin on both.

Measured per mesh, variant, α and payload: Metro's RMS distance (100k samples a side, relative to
the diagonal) and the correlation of eq. 15 read on Cho's carrier after noise 0.3 %, Laplacian
smoothing 10, 30 and 50 steps, 9-bit quantization and 30 % QEM simplification; printed: each
variant's mean correlation interpolated at RMS 0.015 % and 0.03 % of the diagonal (— where its
sweep does not reach the RMS). A prototype of the method's global carrier only — not the joint
embedding — to find what is worth building into it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import bench_rd  # benchmarks/bench_rd.py (the script's directory is on the path)
import numpy as np
import provenance

from meshmark import attacks
from meshmark.carriers import global_carrier
from meshmark.histogram import embed_bits, read_bits
from meshmark.mesh import load_mesh
from meshmark.metrics import surface_distances
from meshmark.spectral import cotan_stiffness, lumped_mass
from meshmark.statistics import correlation
from meshmark.surface import geometry, vertex_areas_normals

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "fandisk", "casting")
N_BITS = 64
STEP = 0.03   # the benchmark's smoothing step (attacks.smooth)
#: the rate–distortion benchmark's attacks, and 50 smoothing steps
ATTACKS = {**bench_rd.ATTACKS, "smoothing 50": lambda V, F: attacks.smooth(V, F, 50)}
TARGETS = (0.00015, 0.0003)


class Shaper:
    """One mesh's data for every variant: normals, the umbrella operator S and its adjoint."""

    def __init__(self, V0, F):
        self.V0, self.F = V0, F
        self.normals = vertex_areas_normals(V0, F)[1]
        W, has = attacks.umbrella_operator(len(V0), F)
        self.W, self.WT = W, W.T.tocsr()
        self.keep = np.where(has, 1.0 - STEP, 1.0)[:, None]
        self._rough: dict = {}

    def least_rough(self, X, k: float):
        """``(M − k h² Q)⁻¹ M X``: the field closest to X (area-weighted) with the least cotan
        energy at weight k (h the mean edge length), its factor computed once per k."""
        if k not in self._rough:
            from scipy.sparse.linalg import factorized

            V0, F = self.V0, self.F
            E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
            h = float(np.linalg.norm(V0[E[:, 0]] - V0[E[:, 1]], axis=1).mean())
            M = lumped_mass(V0, F)
            self._rough[k] = (M, factorized((M - k * h * h * cotan_stiffness(V0, F)).tocsc()))
        M, solve = self._rough[k]
        B = M @ X
        return np.column_stack([solve(np.ascontiguousarray(B[:, j])) for j in range(3)])

    def smooth(self, X, steps, adjoint=False):
        W = self.WT if adjoint else self.W
        for _ in range(steps):
            X = self.keep * X + STEP * (W @ X)
        return X

    def push(self, V, bits, alpha, mask_power=0.0):
        """Cho's push of the global carrier of V towards ½ ± α, per vertex (n, 3), and the worst
        signed margin of its bins."""
        car = global_carrier(geometry(V, self.F))
        rho = car.norms(V)
        new, _ = embed_bits(rho, bits, alpha, rho_range=car.rho_range, weights=car.weights,
                            min_count=3)
        u = (V[car.vertices] - car.origin) / np.where(rho > 0, rho, 1.0)[:, None]
        d = new - rho
        if mask_power:
            d = d * np.abs(np.einsum("ij,ij->i", self.normals[car.vertices], u)) ** mask_power
        out = np.zeros_like(V)
        out[car.vertices] = d[:, None] * u
        r = read_bits(rho, len(bits), rho_range=car.rho_range, weights=car.weights, min_count=5,
                      strength=alpha)
        signed = np.where(r.erased, np.inf, r.margin * (2.0 * bits - 1.0))
        return out, float(signed.min())

    def embed(self, bits, alpha, variant, max_steps=60):
        kind, *args = variant.split(":")
        V = self.V0.copy()
        for _ in range(max_steps):
            if kind == "mask":
                step, worst = self.push(V, bits, alpha, float(args[0]))
            else:
                step, worst = self.push(V, bits, alpha)
            if kind == "laplace":
                step = self.least_rough(step, float(args[0]))
            if kind == "aware":
                k, t = float(args[0]), int(args[1])
                extra, worst_s = self.push(self.smooth(V, t), bits, alpha)
                step = step + k * self.smooth(extra, t, adjoint=True)
                worst = min(worst, worst_s)
            if worst >= 0.95:
                break
            V = V + 0.7 * step
        return V


def read(V, F, bits) -> float:
    car = global_carrier(geometry(V, F))
    r = read_bits(car.norms(V), len(bits), rho_range=car.rho_range, weights=car.weights,
                  min_count=5)
    return correlation(bits, r.bits)   # erased bins read 0, as the detector's


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--strengths", default="0.02,0.04,0.07,0.1,0.15")
    ap.add_argument("--payloads", type=int, default=3)
    ap.add_argument("--variants", default="cho,mask:1,aware:0.1:20,aware:0.3:10")
    args = ap.parse_args()
    print(f"# {provenance.header()}")
    alphas = [float(a) for a in args.strengths.split(",")]
    variants = args.variants.split(",")
    print(f"{args.payloads} payloads, α {alphas}; per variant the mean correlation at RMS "
          + " and ".join(f"{100 * t:g} %" for t in TARGETS) + " of the diagonal")
    for name in args.meshes or DEFAULT:
        m = load_mesh(SHARED / f"{name}.ply")
        V0, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
        shaper = Shaper(V0, F)
        diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
        for variant in variants:
            rows = []   # one per α, as bench_rd.at_rms reads them
            for alpha in alphas:
                rms, corr = [], {a: [] for a in ATTACKS}
                for s in range(args.payloads):
                    bits = np.random.default_rng(s).integers(0, 2, N_BITS)
                    if bits.min() == bits.max():
                        bits[0] = 1 - bits[0]
                    V = shaper.embed(bits, alpha, variant)
                    rms.append(surface_distances(V0, F, V, F, n_samples=100_000).rms / diag)
                    for a, attack in ATTACKS.items():
                        corr[a].append(read(*attack(V, F), bits))
                rows.append({"rms": float(np.mean(rms)),
                             "attacks": {a: (float(np.mean(corr[a])),) for a in ATTACKS}})
            for t in TARGETS:
                cells = []
                for a in ATTACKS:
                    v = bench_rd.at_rms(rows, a, t)
                    cells.append(f"{a} {'—' if v is None else f'{v:.2f}'}")
                print(f"{name:16s} {variant:14s} RMS {100 * t:g} %: " + ", ".join(cells), flush=True)
            sweep = ", ".join(f"α {a:g}: {100 * r['rms']:.4f} %" for a, r in
                              zip(alphas, rows, strict=True))
            print(f"{name:16s} {variant:14s} RMS per α: {sweep}", flush=True)


if __name__ == "__main__":
    main()
