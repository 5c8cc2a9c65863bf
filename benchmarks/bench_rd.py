"""Rate–distortion: what robustness each method buys per unit of distortion (issue 12).

    python benchmarks/bench_rd.py [MESH ...] [--strengths 0.04,0.08,0.12,0.2]
                                  [--methods joint,salient,global] [--out docs/RD.md]

A method may set Params fields after a colon (``global:tangent_cost=0.1``), to compare variants.

For each mesh (default: the three paper meshes and bimba, fandisk, casting), method and strength α,
a random 64-bit payload is embedded (default parameters otherwise, the default distortion bound
included) and measured: Metro's RMS and Hausdorff distance (relative to the diagonal, 100k samples a
side), a visibility proxy (the angle change of the face normals: mean and 95th percentile, degrees),
and after each attack (noise 0.3 %, Laplacian smoothing 10 and 30 steps, 9-bit quantization, 30 %
QEM simplification) the detector's best correlation and that carrier's bit error rate. Writes a
Markdown report (tables per mesh, and each method's correlation interpolated at RMS 0.01 %,
0.015 % and 0.02 % of the diagonal) and a plot beside it (correlation against RMS, one panel per
attack, one line per method and mesh).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import provenance  # benchmarks/provenance.py (the script's directory is on the path)

from meshmark import attacks
from meshmark.errors import MeshmarkError
from meshmark.mesh import atomic_write, load_mesh
from meshmark.metrics import surface_distances
from meshmark.params import Params
from meshmark.payload import parse_hex
from meshmark.watermark import detect_arrays, embed_arrays

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "fandisk", "casting")
ATTACKS = {
    "noise 0.3 %": lambda V, F: attacks.noise(V, F, 0.3, seed=1),
    "smoothing 10": lambda V, F: attacks.smooth(V, F, 10),
    "smoothing 30": lambda V, F: attacks.smooth(V, F, 30),
    "quantization 9 bits": lambda V, F: attacks.quantize(V, F, 9),
    "simplification 30 %": lambda V, F: attacks.simplify(V, F, 0.3),
}
#: RMS / diagonal at which the correlations are interpolated (0.015 %: issue 12's targets)
TARGETS = (0.0001, 0.00015, 0.0002)


def normal_change(V, F, W) -> tuple[float, float, int]:
    """Mean and 95th percentile of the angle (degrees) between each face's normal before and
    after, and how many faces turned by more than 90° (flipped)."""
    def normals(X):
        n = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
        length = np.linalg.norm(n, axis=1)
        return n / np.where(length > 0, length, 1.0)[:, None], length > 0
    a, ok_a = normals(V)
    b, ok_b = normals(W)
    ok = ok_a & ok_b
    ang = np.degrees(np.arccos(np.clip(np.sum(a[ok] * b[ok], axis=1), -1.0, 1.0)))
    return float(ang.mean()), float(np.percentile(ang, 95)), int((ang > 90.0).sum())


def ber(det, bits) -> float:
    """Bit error rate of the best-correlated reading (erased bits count as half an error)."""
    best = max(det.regions, key=lambda r: r.correlation, default=None)
    if best is None:
        return 0.5
    read = parse_hex(best.bits, bits.size)
    wrong = int((read != bits).sum())
    return min(1.0, (wrong + 0.5 * best.erasures) / bits.size)


def method_params(spec: str, strength: float) -> Params:
    """``"joint"`` or ``"joint:tangent_cost=1"`` (a method and Params fields, ``:``-separated) at
    strength α."""
    method, *sets = spec.split(":")
    changes = {}
    for item in sets:
        name, value = item.split("=", 1)
        changes[name] = float(value)
    return Params(method=method, strength=strength, **changes)


def run(V, F, method, strength, bits) -> dict | None:
    params = method_params(method, strength)
    try:
        W, _ = embed_arrays(V, F, bits, key="rd", params=params)
    except MeshmarkError as exc:
        return {"failed": str(exc)}
    d = surface_distances(V, F, W, F, n_samples=100_000)
    mean_deg, p95_deg, flipped = normal_change(V, F, W)
    row = {"rms": d.rms_relative, "hd": d.hausdorff_relative, "normal_mean": mean_deg,
           "normal_p95": p95_deg, "flipped": flipped, "attacks": {}}
    for name, attack in ATTACKS.items():
        Va, Fa = attack(W, F)
        det = detect_arrays(Va, Fa, bits, key="rd", params=params)
        row["attacks"][name] = (det.max_correlation, ber(det, bits), det.detected)
    return row


def at_rms(rows, attack, target) -> float | None:
    """The correlation after ``attack`` interpolated (linearly in RMS) at RMS ``target``; None when
    the sweep does not reach that low or high."""
    pts = sorted((r["rms"], r["attacks"][attack][0]) for r in rows if "rms" in r)
    if len(pts) < 2 or not pts[0][0] <= target <= pts[-1][0]:
        return None
    x, y = zip(*pts, strict=True)
    return float(np.interp(target, x, y))


def markdown(results, args, header) -> str:
    attack_names = list(ATTACKS)
    L = ["# Rate–distortion: robustness at equal distortion", "",
         f"Generated by `python benchmarks/bench_rd.py --strengths {args.strengths} --methods"
         f" {args.methods}` ({header}). 64-bit payload, default parameters (the distortion bound"
         " included) but the strength α. RMS and HD: Metro's, % of the diagonal; normals: angle"
         " change of the face normals in degrees (mean / 95th percentile), and in brackets the faces"
         " turned by more than 90°; each attack: the best"
         " carrier's correlation (BER). Plot: [rd.png](rd.png).", "",
         "## Correlation at equal RMS distortion (interpolated; — where the sweep does not reach"
         " it)", ""]
    for target in TARGETS:
        L += [f"### RMS = {100 * target:g} % of the diagonal", "",
              "| mesh | method | " + " | ".join(attack_names) + " |",
              "|---|---|" + "---|" * len(attack_names)]
        for mesh, by_method in results.items():
            for method, rows in by_method.items():
                cells = [at_rms(rows, a, target) for a in attack_names]
                L.append(f"| {mesh} | {method} | "
                         + " | ".join("—" if c is None else f"{c:.2f}" for c in cells) + " |")
        L.append("")
    L += ["## Every point of the sweep", ""]
    for mesh, by_method in results.items():
        L += [f"### {mesh}", "",
              "| method | α | RMS | HD | normals | " + " | ".join(attack_names) + " |",
              "|---|---|---|---|---|" + "---|" * len(attack_names)]
        for method, rows in by_method.items():
            for r in rows:
                if "failed" in r:
                    L.append(f"| {method} | {r['strength']:g} | embedding failed: {r['failed']}"
                             + " |" * (3 + len(attack_names)))
                    continue
                cells = [f"{c:.2f} ({b:.2f})" for c, b, _ in r["attacks"].values()]
                L.append(f"| {method} | {r['strength']:g} | {100 * r['rms']:.4f} |"
                         f" {100 * r['hd']:.3f} | {r['normal_mean']:.2f} / {r['normal_p95']:.2f}"
                         f" ({r['flipped']}) | "
                         + " | ".join(cells) + " |")
        L.append("")
    return "\n".join(L) + "\n"


def plot(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(ATTACKS)
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.6), sharey=True)
    colours = {"joint": "tab:red", "salient": "tab:blue", "global": "tab:green", "local": "tab:purple"}
    for ax, attack in zip(axes, names, strict=True):
        for by_method in results.values():
            for method, rows in by_method.items():
                pts = sorted((100 * r["rms"], r["attacks"][attack][0]) for r in rows if "rms" in r)
                if pts:
                    x, y = zip(*pts, strict=True)
                    base = method.split(":")[0]
                    ax.plot(x, y, "-o" if base == method else "--s", ms=3, lw=1, alpha=0.7,
                            color=colours.get(base, "k"))
        ax.set_title(attack)
        ax.set_xlabel("RMS distance, % of diagonal")
        ax.axvline(0.015, color="0.6", ls=":", lw=1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("best correlation")
    handles = [plt.Line2D([], [], color=c, marker="o", label=m) for m, c in colours.items()
               if any(m in bm for bm in results.values())]
    fig.legend(handles=handles, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--strengths", default="0.04,0.08,0.12,0.2")
    ap.add_argument("--methods", default="joint,salient,global",
                    help="comma-separated; a method may set Params fields: joint:tangent_cost=1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/RD.md")
    args = ap.parse_args()
    strengths = [float(s) for s in args.strengths.split(",")]
    methods = args.methods.split(",")
    header = provenance.header()
    results: dict = {}
    for name in args.meshes or DEFAULT:
        mesh = load_mesh(Path(name) if name.endswith(".ply") else SHARED / f"{name}.ply")
        V, F = mesh.vertices, mesh.faces
        bits = np.random.default_rng(args.seed).integers(0, 2, 64)
        stem = Path(name).stem
        results[stem] = {}
        for method in methods:
            rows = []
            for s in strengths:
                row = run(V, F, method, s, bits)
                row["strength"] = s
                rows.append(row)
                print(stem, method, s, {k: v for k, v in row.items() if k != "attacks"},
                      row.get("attacks"), flush=True)
            results[stem][method] = rows
    out = Path(args.out)
    atomic_write(out, markdown(results, args, header))
    plot(results, out.with_name("rd.png"))
    print(out.read_text())


if __name__ == "__main__":
    main()
