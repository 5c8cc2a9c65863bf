"""Shapes no shared mesh is like: primitives, lathes and extrusions made in code — marked, or told why not?

    python benchmarks/bench_shapes.py [--remesh] [--jobs 2]

CAD exports, game props and procedural models are often tessellated in rings: a cylinder's
sections, a torus's grid, a subdivided cube's rows. Their vertices sit on few distinct distances
from the centre, which is what the norm histogram of Cho's carrier writes into. Each shape below
is made with trimesh, marked with the default method (payload 9f3a5c7e12b4d608, key
bench-shapes), and — when ``embed`` marks it — detected unattacked and after 0.1 % noise, 10
smoothing steps, 30 % simplification and a 30 % plane cut; when it refuses, its one-line reason is
printed. The global carrier's bins are described first: how many of the 64 hold no vertex, and how
many one or two distinct norms (:func:`meshmark.regional.whole_norms_per_bin`).

``--remesh`` adds each ring shape re-meshed by MeshLab's isotropic remeshing (pymeshlab, the
``bench`` extra; target edge 1 % of the diagonal): the same surface, irregular vertices.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import provenance

PAYLOAD, KEY = "9f3a5c7e12b4d608", "bench-shapes"


def _subdivided(m, times):
    for _ in range(times):
        m = m.subdivide()
    return m


def _terrain(n=90):
    import trimesh

    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    z = 0.08 * np.sin(6 * x) * np.cos(5 * y) + 0.03 * np.sin(17 * x + 3 * y)
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    F = np.r_[np.c_[i, i + 1, i + n], np.c_[i + 1, i + n + 1, i + n]]
    return trimesh.Trimesh(np.c_[x.ravel(), y.ravel(), z.ravel()], F, process=False)


def _bumpy():
    import trimesh

    m = trimesh.creation.icosphere(5)
    V = m.vertices
    m.vertices = V * (1 + 0.05 * np.sin(5 * V[:, [0]]) * np.cos(4 * V[:, [1]]))
    return m


def shapes() -> dict:
    """name -> (V, F): rings first, then irregular surfaces for comparison."""
    import trimesh

    c = trimesh.creation
    made = {
        "cube, 5× subdivided": _subdivided(c.box(), 5),
        "cylinder, 64 sections, 3× subdivided": _subdivided(c.cylinder(1, 3, sections=64), 3),
        "cone, 64 sections, 3× subdivided": _subdivided(c.cone(1, 2, sections=64), 3),
        "capsule 64 × 64": c.capsule(height=2, radius=0.5, count=[64, 64]),
        "torus 120 × 48": c.torus(1.0, 0.3, major_sections=120, minor_sections=48),
        "torus 48 × 160": c.torus(1.0, 0.35, major_sections=48, minor_sections=160),
        "icosphere, 10k vertices": c.icosphere(5),
        "terrain height field": _terrain(),
        "bumpy sphere": _bumpy(),
    }
    return {k: (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))
            for k, m in made.items()}


def _remeshed(V, F):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F.astype(np.int32)))
    ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PercentageValue(1.0))
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)


def run(name: str, V, F) -> str:
    from meshmark import attacks
    from meshmark.errors import MeshmarkError
    from meshmark.params import Params
    from meshmark.payload import parse_hex
    from meshmark.regional import whole_norms_per_bin
    from meshmark.watermark import detect_arrays, embed_arrays

    params = Params()
    per_bin = whole_norms_per_bin(V, F, params)
    if per_bin is None:   # no spread at all: every bin empty
        per_bin = np.zeros(params.n_bits, np.int64)
    head = (f"{name:40} {len(V):6d} v  bins empty {int((per_bin == 0).sum()):2d}, with 1–2 norms "
            f"{int(((per_bin > 0) & (per_bin <= 2)).sum()):2d}  ")
    bits = parse_hex(PAYLOAD)
    t = time.perf_counter()
    try:
        W, rep = embed_arrays(V, F, bits, key=KEY, params=params)
    except MeshmarkError as exc:
        return head + f"not marked ({time.perf_counter() - t:.0f} s): {exc}\n"
    kinds = [r.kind for r in rep.regions]
    out = [head + f"marked ({time.perf_counter() - t:.0f} s): global {kinds.count('global')}, "
           f"local {kinds.count('local')}; detected"]
    for label, attack in (("unattacked", None),
                          ("noise 0.1 %", lambda V, F: attacks.noise(V, F, 0.1, seed=1)),
                          ("smoothing 10", lambda V, F: attacks.smooth(V, F, 10)),
                          ("simplification 30 %", lambda V, F: attacks.simplify(V, F, 0.3)),
                          ("cut 30 %", lambda V, F: attacks.crop_plane(V, F, 0.3, seed=1))):
        A, G = (W, F) if attack is None else attack(W, F)
        d = detect_arrays(A, G, bits, key=KEY, params=params)
        out.append(f"{label} {'yes' if d.detected else 'NO'} {d.max_correlation:.2f}")
    return out[0] + " " + ", ".join(out[1:]) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--remesh", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    print(f"# {provenance.header()}")
    print(f"default method, payload {PAYLOAD}, key {KEY}", flush=True)
    cases = shapes()
    if args.remesh:
        for name in [k for k in cases if k.split(",")[0].split(" ")[0] in
                     ("cube", "cylinder", "cone", "capsule", "torus")]:
            cases[f"{name}, re-meshed"] = _remeshed(*cases[name])
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for line in pool.map(run, *zip(*[(k, V, F) for k, (V, F) in cases.items()], strict=True)):
            print(line, end="", flush=True)


if __name__ == "__main__":
    main()
