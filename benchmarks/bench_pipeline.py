"""What asset pipelines do to a mesh, outside the bench grid: is the mark still found?

    python benchmarks/bench_pipeline.py [MESH ...] [--methods joint,global] [--jobs 2]

For each mesh (default: the six rate–distortion meshes of ../shared/meshes and the Duck.glb asset),
each method marks it with one payload and key, then every operation below is applied to the marked
mesh and to the unmarked one, and ``detect`` runs on both. None of these is in ``meshmark bench``'s
grid, and none was used to choose the method's parameters:

* ``taubin N``: N iterations of Taubin's λ|μ smoothing, λ 0.5, μ −0.53 (MeshLab's "Taubin Smooth"
  defaults: 10 iterations there) — far stronger per step than the grid's λ = 0.03 smoothing;
* ``cluster C``: vertex-clustering decimation, C cubes along the longest side;
* ``soup``: every face its own corners (:func:`meshmark.attacks.unweld`);
* ``stl``: written as binary STL (float32, unwelded) and read back;
* ``flips 20 %``: a fifth of the interior edges flipped (re-triangulated, positions unchanged);
* ``pedestal``: a box as wide as the model and a tenth as tall appended under it (other geometry
  merged into the file);
* ``rst+cut+noise``: rotation, translation and scale, then a plane cut removing 30 % of the area,
  then 0.1 % noise;
* ``resample``: midpoint-subdivided, then simplified back by 75 % of the faces.

Printed per operation: the vertex count after it, the RMS and Hausdorff surface distance from the
marked mesh (× its diagonal; Metro-style, both ways — for ``pedestal`` and ``rst+cut+noise`` it
measures the added box and the similarity transform, not the change to the marked surface),
whether the mark is detected, the best correlation, the carriers detected of those read, and
whether the unmarked mesh after the same operation is detected (a false positive; should never be).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_crop import mesh_path  # benchmarks/ is on the path

DEFAULT = ("bunny_12942v", "spot_9511v", "elephant_12471v", "bimba", "casting", "fandisk",
           str(Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "Duck.glb"))


def _stl(V, F):
    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "copy.stl")
        save_mesh(mesh_from_arrays(V, F), path)
        m = load_mesh(path)
        return m.vertices, m.faces


def _pedestal(V, F):
    import trimesh

    from meshmark import attacks

    lo, hi = V.min(axis=0), V.max(axis=0)
    size = hi - lo
    box = trimesh.creation.box(extents=(size[0], 0.1 * size[1], size[2]))
    B, G = np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)
    for _ in range(4):   # vertices across its faces, as a modelled base has
        B, G = attacks.subdivide(B, G)
    B = B + np.array([0.5 * (lo[0] + hi[0]), lo[1] - 0.05 * size[1], 0.5 * (lo[2] + hi[2])])
    return np.vstack([V, B]), np.vstack([F, G + len(V)])


def operations() -> dict:
    from meshmark import attacks

    def combo(V, F):
        W, G = attacks.similarity(V, F, seed=3)
        W, G = attacks.crop_plane(W, G, 0.3, seed=3)
        return attacks.noise(W, G, 0.1, seed=3)

    def resample(V, F):
        W, G = attacks.subdivide(V, F)
        return attacks.simplify(W, G, 0.75)

    return {
        "none": lambda V, F: (V, F),
        "taubin 1": lambda V, F: attacks.taubin(V, F, 1),
        "taubin 3": lambda V, F: attacks.taubin(V, F, 3),
        "taubin 10": lambda V, F: attacks.taubin(V, F, 10),
        "cluster 200": lambda V, F: attacks.cluster(V, F, 200),
        "cluster 100": lambda V, F: attacks.cluster(V, F, 100),
        "soup": lambda V, F: attacks.unweld(V, F),
        "stl": _stl,
        "flips 20 %": lambda V, F: attacks.flip_edges(V, F, 0.2, seed=3),
        "pedestal": _pedestal,
        "rst+cut+noise": combo,
        "resample": resample,
    }


def run(path: str, method: str, suite: str = "bench_pipeline") -> str:
    """Mark the mesh at ``path`` with ``method``, apply every operation of the module ``suite``'s
    ``operations()`` to the marked and the unmarked mesh, detect on both; one line per operation."""
    import importlib

    from meshmark.errors import MeshmarkError
    from meshmark.mesh import load_mesh
    from meshmark.metrics import surface_distances
    from meshmark.params import Params
    from meshmark.payload import parse_hex
    from meshmark.watermark import detect_arrays, embed_arrays

    name = Path(path).stem
    mesh = load_mesh(path)
    V, F = mesh.vertices, mesh.faces
    bits, key, params = parse_hex("9f3a5c7e12b4d608"), "bench-pipeline", Params(method=method)
    t = time.perf_counter()
    try:
        W, rep = embed_arrays(V, F, bits, key=key, params=params)
    except MeshmarkError as exc:
        return f"{name:16} {method:6} not marked: {exc}\n"
    lines = [f"{name:16} {method:6} {len(V)} vertices, {rep.n_marked_regions} carriers marked, "
             f"embed {time.perf_counter() - t:.1f} s"]

    def detected(X, G):
        try:
            return detect_arrays(X, G, bits, key=key, params=params)
        except MeshmarkError:
            return None   # too small to read: not detected

    for op, fn in importlib.import_module(suite).operations().items():
        t = time.perf_counter()
        A, G = fn(W, F)
        B, H = fn(V, F)
        sd = surface_distances(W, F, A, G, n_samples=50_000, seed=1)
        d, u = detected(A, G), detected(B, H)
        found = (f"{'FOUND' if d.detected else 'not found':9} corr {d.max_correlation:5.2f} "
                 f"{d.n_detected_regions:3d}/{d.n_regions:<3d}" if d is not None else
                 f"{'unreadable':9} {'':19}")
        lines.append(f"{name:16} {method:6}   {op:14} {len(A):7d} v  RMS {100 * sd.rms / sd.diagonal:6.3f} % "
                     f"HD {100 * sd.hausdorff / sd.diagonal:6.3f} %  {found}  unmarked "
                     f"{'DETECTED' if u is not None and u.detected else 'not detected'}  "
                     f"{time.perf_counter() - t:4.1f} s")
    return "\n".join(lines) + "\n"


def main(suite: str = "bench_pipeline", description: str = __doc__, note: str = "") -> None:
    """Mark every mesh with every method and run the operations of ``suite`` (a module with an
    ``operations()``, as this one; ``note`` is added to the first printed line)."""
    ap = argparse.ArgumentParser(description=description.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--methods", default="joint,global")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    paths = [mesh_path(m) for m in (args.meshes or DEFAULT)]
    methods = args.methods.split(",")
    print(f"payload 9f3a5c7e12b4d608, key bench-pipeline; methods {', '.join(methods)}{note}",
          flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run, p, m, suite) for p in paths for m in methods]
        for f in futures:
            print(f.result(), end="", flush=True)


if __name__ == "__main__":
    main()
