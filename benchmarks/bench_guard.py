"""How wide should the guard band at the bin edges be? The joint embedding at several ``bin_guard``.

    python benchmarks/bench_guard.py [MESH ...] [--guards 0,0.02,0.05,0.1] [--jobs 2]
                                     [--set FIELD=VALUE ...]

For each mesh (default: the crop benchmark's seven) and each guard width (``Params.bin_guard``, a
fraction of the bin width; 0 is Cho's map) the mesh is marked with the crop benchmark's payload and
key (``bench_crop.run``'s, seed 0), and printed: the local carriers marked, whether the global
carrier is reported marked (every bin read back), the joint solve's steps (``EmbedReport.passes``)
and the distortion (Metro RMS and Hausdorff distance over the diagonal). Embedding only — what the
guard buys on crops is ``bench_crop.py --set bin_guard=G``. ``--set`` fixes other Params fields for
every run (e.g. ``local_reach=1``, the default before session 17).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_crop import DEFAULT, SHARED, mesh_path, parse_sets


def run(path: str, guards: tuple[float, ...], extra: dict) -> str:
    from meshmark.errors import MeshmarkError
    from meshmark.mesh import load_mesh
    from meshmark.metrics import surface_distances
    from meshmark.params import Params
    from meshmark.watermark import embed_arrays

    mesh = load_mesh(path)
    V, F = mesh.vertices, mesh.faces
    bits = np.random.default_rng(0).integers(0, 2, 64)   # bench_crop.run's payload and key
    lines = []
    name = Path(path).stem
    for g in guards:
        params = Params(**{**extra, "bin_guard": g})
        try:
            W, rep = embed_arrays(V, F, bits, key="bench-crop-0", params=params)
        except MeshmarkError as exc:
            lines.append(f"{name:16} guard {g:<5g} not marked: {exc}")
            continue
        sd = surface_distances(V, F, W, F, n_samples=100_000)
        local = sum(r.marked for r in rep.regions if r.kind == "local")
        glob = [r for r in rep.regions if r.kind == "global"]
        held = "yes" if glob and glob[0].marked else "no"
        lines.append(f"{name:16} guard {g:<5g} local carriers {local}, global marked {held:3}, "
                     f"steps {rep.passes:3d}, RMS {100 * sd.rms / sd.diagonal:.4f} %, "
                     f"HD {100 * sd.hausdorff / sd.diagonal:.3f} %")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--guards", default="0,0.02,0.05,0.1")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a Params field for every run, e.g. local_reach=1")
    args = ap.parse_args()
    guards = tuple(float(g) for g in args.guards.split(","))
    extra = parse_sets(args.set)
    paths = [mesh_path(m) for m in args.meshes] or [str(SHARED / f"{n}.ply") for n in DEFAULT]
    print(f"bin_guard {', '.join(f'{g:g}' for g in guards)}"
          f"{'; ' + ', '.join(args.set) if args.set else ''}", flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for out in pool.map(run, paths, [guards] * len(paths), [extra] * len(paths)):
            print(out, end="", flush=True)


if __name__ == "__main__":
    main()
