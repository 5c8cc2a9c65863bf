"""Does the mark survive cropping? Detection after random plane cuts and ball crops, marked and unmarked.

    python benchmarks/bench_crop.py [MESH ...] [--cuts 20] [--method joint] [--strength A]
                                    [--jobs 2] [--seed 0] [--set FIELD=VALUE ...]
                                    [--then noise:0.1|smooth:10|simplify:30|quantize:10]

For each mesh (default: bunny_12942v, spot_9511v, elephant_12471v, bimba, casting, fandisk, dragon
from ../shared/meshes) the mesh is marked with a random payload and key (``--method``), then for
``--cuts`` random crops of each kind — plane cuts removing 10 / 30 / 50 % of the area, and a ball
keeping 50 % around a random vertex — ``detect`` runs on the crop of the marked mesh and on the same
crop of the unmarked mesh. Printed per mesh: the carriers marked, the distortion (Metro RMS and
Hausdorff distance over the diagonal), embed and detect times; per kind: crops of the marked mesh
detected, and crops of the unmarked mesh detected (false positives; should be 0) — and, in
brackets, the same two counts decided by eq. 15's correlation alone on the same readings (the
detector adds the margin test, :func:`meshmark.detection.margin_tail`). Meshes run in
``--jobs`` processes. ``--then`` applies a second attack to every crop (marked and unmarked) before
detection — what a copy that was cut *and* re-processed (noise, smoothing, decimation,
quantization) still shows.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "casting", "fandisk", "dragon")
KINDS = (("plane", 0.10), ("plane", 0.30), ("plane", 0.50), ("ball", 0.50))


#: ``--then`` attacks: name -> (function of (V, F, value, seed), label)
THEN = {
    "noise": (lambda V, F, a, s: _attacks().noise(V, F, a, seed=s), "noise {:g} %"),
    "smooth": (lambda V, F, a, s: _attacks().smooth(V, F, int(a)), "{:g} smoothing steps"),
    "simplify": (lambda V, F, a, s: _attacks().simplify(V, F, a / 100, seed=s),
                 "simplification {:g} %"),
    "quantize": (lambda V, F, a, s: _attacks().quantize(V, F, int(a)), "quantization {:g} bits"),
}


def _attacks():
    from meshmark import attacks

    return attacks


def then_attack(spec: str | None):
    """``"noise:0.1"`` -> ``((V, F, seed) -> (V, F), label)``; None -> (None, "")."""
    if not spec:
        return None, ""
    name, _, value = spec.partition(":")
    if name not in THEN or not value:
        raise SystemExit(f"--then must be one of {', '.join(k + ':VALUE' for k in THEN)}, "
                         f"not {spec!r}")
    f, label = THEN[name]
    a = float(value)
    return (lambda V, F, s: f(V, F, a, s)), label.format(a)


def run(path: str, cuts: int, method: str, strength: float | None, seed: int,
        extra: dict | None = None, then: str | None = None) -> str:
    from meshmark import attacks
    from meshmark.errors import MeshmarkError
    from meshmark.mesh import load_mesh
    from meshmark.metrics import surface_distances
    from meshmark.params import Params
    from meshmark.watermark import detect_arrays, embed_arrays

    name = Path(path).stem
    mesh = load_mesh(path)
    V, F = mesh.vertices, mesh.faces
    params = Params(method=method, strength=strength, **(extra or {}))
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2, 64)
    key = f"bench-crop-{seed}"
    t0 = time.perf_counter()
    try:
        W, rep = embed_arrays(V, F, bits, key=key, params=params)
    except MeshmarkError as exc:
        return f"{name:16} not marked: {exc}\n"
    t_embed = time.perf_counter() - t0
    sd = surface_distances(V, F, W, F, n_samples=100_000)
    t0 = time.perf_counter()
    whole = detect_arrays(W, F, bits, key=key, params=params)
    t_detect = time.perf_counter() - t0
    lines = [f"{name:16} {rep.n_marked_regions} carriers marked, RMS {100 * sd.rms / sd.diagonal:.4f} %,"
             f" HD {100 * sd.hausdorff / sd.diagonal:.3f} % of the diagonal; embed {t_embed:.1f} s,"
             f" detect {t_detect:.1f} s ({whole.n_regions} readings, uncut "
             f"{'detected' if whole.detected else 'NOT detected'})"]
    second, then_label = then_attack(then)
    for kind, frac in KINDS:
        hit = fp = hit_corr = fp_corr = 0
        for k in range(cuts):
            s = seed + 1000 * k + int(100 * frac)
            crop = attacks.crop_plane if kind == "plane" else attacks.crop_ball
            W2, F2 = crop(W, F, frac, seed=s)
            V2, G2 = crop(V, F, frac, seed=s)
            if second is not None:
                W2, F2 = second(W2, F2, s + 1)
                V2, G2 = second(V2, G2, s + 1)
            d, d_corr = _detected(W2, F2, bits, key, params)
            u, u_corr = _detected(V2, G2, bits, key, params)
            hit, hit_corr, fp, fp_corr = hit + d, hit_corr + d_corr, fp + u, fp_corr + u_corr
        label = f"{kind} {int(frac * 100)}%" + (" kept" if kind == "ball" else " cut")
        if then_label:
            label += f", then {then_label}"
        lines.append(f"{name:16}   {label:13} detected {hit:3d}/{cuts:<3d} unmarked detected "
                     f"{fp}/{cuts}   (eq. 15 alone: {hit_corr}/{cuts}, unmarked {fp_corr}/{cuts})")
    return "\n".join(lines) + "\n"


def _detected(V, F, bits, key, params) -> tuple[bool, bool]:
    """detect, with a crop too small to read counted as not detected: (the detector's decision,
    the decision of eq. 15's correlation alone, without the margin test, on the same readings)."""
    from meshmark.errors import MeshmarkError
    from meshmark.statistics import familywise
    from meshmark.watermark import detect_arrays

    try:
        det = detect_arrays(V, F, bits, key=key, params=params)
    except MeshmarkError:
        return False, False
    n = max(det.n_regions, 1)
    alone = any(familywise(r.p_correlation, n) <= params.false_positive_rate for r in det.regions)
    return det.detected, alone


def parse_sets(items) -> dict:
    """``--set FIELD=VALUE`` items -> Params keyword arguments: a number, a tuple of numbers
    (``local_band=0.08,0.2``) or a string."""
    extra = {}
    for item in items:
        k, v = item.split("=", 1)
        try:
            extra[k] = tuple(float(x) for x in v.split(",")) if "," in v else float(v)
        except ValueError:
            extra[k] = v
    return extra


def mesh_path(name: str) -> str:
    """A mesh file, or the name of one in ../shared/meshes (``bunny_12942v``); one-line exit if
    neither exists."""
    if Path(name).is_file():
        return name
    if (SHARED / f"{name}.ply").is_file():
        return str(SHARED / f"{name}.ply")
    raise SystemExit(f"no mesh file {name!r} (nor {name}.ply in {SHARED})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--cuts", type=int, default=20)
    ap.add_argument("--method", default="joint",
                    help="joint (the default method), local, salient or global")
    ap.add_argument("--strength", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--then", default=None, metavar="ATTACK:VALUE",
                    help="a second attack on every crop: noise:0.1, smooth:10, simplify:30 or "
                         "quantize:10")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a Params field, e.g. local_separation=0.8 or local_band=0.08,0.2")
    args = ap.parse_args()
    then_attack(args.then)  # a bad --then fails here, before any mesh is marked
    extra = parse_sets(args.set)
    paths = [mesh_path(m) for m in args.meshes] or [str(SHARED / f"{n}.ply") for n in DEFAULT]
    print(f"method {args.method}, strength {args.strength or 'default'}, {args.cuts} crops per kind"
          f"{', ' + ', '.join(args.set) if args.set else ''}"
          f"{', then ' + then_attack(args.then)[1] if args.then else ''}", flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run, p, args.cuts, args.method, args.strength, args.seed, extra,
                               args.then) for p in paths]
        for f in futures:
            print(f.result(), end="", flush=True)


if __name__ == "__main__":
    main()
