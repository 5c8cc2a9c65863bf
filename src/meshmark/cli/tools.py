"""The researcher's tools: ``attack``, ``bench``."""

from __future__ import annotations

import sys

from meshmark.cli.common import _check_output, _params, _print_json, _require_area
from meshmark.errors import MeshmarkError


def _cmd_attack(args) -> int:
    import numpy as np

    from meshmark import attacks
    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh

    def percent(x, flag):
        if not 0.0 <= x < 100.0:
            raise MeshmarkError(f"{flag} takes a percentage in [0, 100), got {x:g}")
        return x / 100.0

    _check_output(args.output, args.input)
    if args.seed < 0:
        raise MeshmarkError(f"--seed must be a non-negative integer, not {args.seed}")
    if args.smooth is not None and not 0 <= args.smooth <= 100_000:
        raise MeshmarkError(f"--smooth takes 0..100000 iterations, not {args.smooth}")
    if args.taubin is not None and not 0 <= args.taubin <= 100_000:
        raise MeshmarkError(f"--taubin takes 0..100000 iterations, not {args.taubin}")
    mesh = load_mesh(args.input)
    V, F, seed = mesh.vertices, mesh.faces, args.seed
    _require_area(V, F, args.input)
    vmap = None  # for attacks that renumber vertices: carry the vertex attributes along
    if args.noise is not None:
        name = f"noise {args.noise:g}% ({args.noise_dist})"
        V2, F2 = attacks.noise(V, F, args.noise, distribution=args.noise_dist, seed=seed)
    elif args.smooth is not None:
        name = f"smooth {args.smooth} iterations (step {args.step:g})"
        V2, F2 = attacks.smooth(V, F, args.smooth, step=args.step)
    elif args.quantize is not None:
        name = f"quantize {args.quantize} bits"
        V2, F2 = attacks.quantize(V, F, args.quantize)
    elif args.rst:
        name = "rst (random rotation, translation, uniform scale)"
        V2, F2 = attacks.similarity(V, F, seed=seed)
    elif args.simplify is not None:
        name = f"simplify {args.simplify:g}% of faces ({args.simplify_method})"
        V2, F2 = attacks.simplify(V, F, percent(args.simplify, "--simplify"),
                                  method=args.simplify_method, seed=seed)
    elif args.subdivide is not None:
        name = f"subdivide ({args.subdivide})"
        V2, F2 = attacks.subdivide(V, F, scheme=args.subdivide)
    elif args.crop is not None:
        name = f"crop {args.crop:g}% of the area with a plane"
        V2, F2, vmap = attacks.crop_plane(V, F, percent(args.crop, "--crop"), seed=seed,
                                          return_map=True)
    elif args.crop_ball is not None:
        name = f"crop: keep a geodesic ball of {args.crop_ball:g}% of the area"
        if args.crop_ball <= 0:
            raise MeshmarkError(f"--crop-ball takes a percentage in (0, 100), got {args.crop_ball:g}")
        V2, F2, vmap = attacks.crop_ball(V, F, percent(args.crop_ball, "--crop-ball"), seed=seed,
                                         return_map=True)
    elif args.mirror is not None:
        name = f"mirror in the plane {args.mirror} = 0 (faces kept)"
        V2, F2 = attacks.mirror(V, F, axis="xyz".index(args.mirror))
    elif args.stretch is not None:
        name = f"stretch x by {args.stretch:g} %"
        V2, F2 = attacks.stretch(V, F, args.stretch)
    elif args.taubin is not None:
        name = f"Taubin smoothing, {args.taubin} iterations (lambda 0.5, mu -0.53)"
        V2, F2 = attacks.taubin(V, F, args.taubin)
    elif args.cluster is not None:
        name = f"vertex clustering, {args.cluster} cells along the longest side"
        V2, F2 = attacks.cluster(V, F, args.cluster)   # new vertices: no attributes to carry
    elif args.unweld:
        name = "unweld: every face its own corners"
        V2, F2, vmap = attacks.unweld(V, F, return_map=True)
    elif args.flip_edges is not None:
        name = f"flip {args.flip_edges:g}% of the interior edges"
        if not 0.0 <= args.flip_edges <= 100.0:
            raise MeshmarkError(f"--flip-edges takes a percentage in [0, 100], got {args.flip_edges:g}")
        V2, F2 = attacks.flip_edges(V, F, args.flip_edges / 100.0, seed=seed)
        vmap = np.arange(len(V))  # the same vertices: their attributes carried along
    elif args.flip_faces:
        name = "flip every face's orientation"
        V2, F2 = attacks.flip_faces(V, F)
        vmap = np.arange(len(V))  # the vertices as they were: their attributes carried along
    else:  # args.reorder (the group is required)
        name = "reorder vertices and faces"
        V2, F2, vmap = attacks.reorder(V, F, seed=seed, return_map=True)

    if (args.noise is not None or args.smooth is not None or args.quantize is not None or args.rst
            or args.mirror is not None or args.stretch is not None or args.taubin is not None):
        out = mesh.with_vertices(V2)  # only positions moved: keep the file's attributes/structure
    else:
        attrs = ({k: a[vmap] for k, a in mesh.vertex_attributes.items()} if vmap is not None
                 else None)
        out = mesh_from_arrays(V2, F2, vertex_attributes=attrs)
    save_mesh(out, args.output)
    summary = {"attack": name, "seed": seed, "input": str(args.input), "output": str(args.output),
               "n_vertices": [mesh.n_vertices, out.n_vertices],
               "n_faces": [mesh.n_faces, out.n_faces]}
    if args.json:
        _print_json(summary)
    elif not args.quiet:
        print(f"{name}: {mesh.n_vertices} V, {mesh.n_faces} F -> "
              f"{out.n_vertices} V, {out.n_faces} F; wrote {args.output}")
    return 0


def _cmd_bench(args) -> int:
    from pathlib import Path

    from meshmark.bench import default_meshes, run_bench

    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise MeshmarkError('the bench needs matplotlib: pip install "meshmark[bench]"') from exc
    meshes = [Path(m) for m in args.meshes] or default_meshes()
    for m in meshes:
        if not m.is_file():
            raise MeshmarkError(f"{m}: no such mesh file")
    out = Path(args.out)
    bar = None
    update = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=None, file=sys.stderr, bar_format="{desc} [{elapsed}]", mininterval=0.5)

        def update(stage: str) -> None:
            bar.set_description_str(f"meshmark bench: {stage}")
            bar.update(0)

    from meshmark.params import METHODS

    methods = tuple(args.methods.split(",")) if args.methods else METHODS
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise MeshmarkError(f"--methods takes a comma-separated subset of {','.join(METHODS)}, "
                            f"not {args.methods!r}")
    command = "meshmark bench " + " ".join(
        ([str(m) for m in args.meshes]) + ["--out", str(args.out)] + (["--quick"] if args.quick else [])
        + ([] if args.strength is None else ["--strength", str(args.strength)])
        + ([] if not args.methods else ["--methods", args.methods]))
    try:
        params = None if args.strength is None else _params(args)
        results = run_bench(meshes, out, quick=args.quick, seed=args.seed, command=command,
                            progress=update, params=params, methods=methods)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        print(f"bench done in {results['total_seconds']:.0f} s: {out / 'RESULTS.md'}", file=sys.stderr)
    return 0
