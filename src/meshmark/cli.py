"""The ``meshmark`` command line: a thin layer over the library.

Every sub-command is one ``_cmd_*`` function taking the parsed arguments and returning the exit status.
Bad input raises :class:`~meshmark.errors.MeshmarkError` somewhere below; :func:`main` turns it into a
single ``meshmark: error: …`` line on stderr and exit status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from meshmark.errors import MeshmarkError, MeshmarkNote


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


# --- sub-commands ----------------------------------------------------------------------------
# (each helper adds its _cmd_* function here and registers it in build_parser below)



def _progress(args):
    """A tqdm spinner on stderr naming the current stage (None with --quiet)."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=None, desc="meshmark", file=sys.stderr, leave=False,
               bar_format="{desc} [{elapsed}]", mininterval=0.5)

    def update(stage: str) -> None:
        bar.set_description_str(f"meshmark: {stage}")
        bar.update(0)

    return update, bar.close


def _params(args, **extra):
    from meshmark.params import Params

    changes = {}
    if getattr(args, "bits", None) is not None:
        changes["n_bits"] = args.bits
    if getattr(args, "strength", None) is not None:
        changes["strength"] = args.strength
    if getattr(args, "method", None) is not None:
        changes["method"] = args.method
    if getattr(args, "regions", None) is not None:
        changes["n_regions"] = args.regions
    if hasattr(args, "max_distortion"):
        changes["max_distortion"] = args.max_distortion
    if getattr(args, "max_rms", None) is not None:
        changes["max_rms"] = args.max_rms
    changes.update(extra)
    return Params(**changes)


def _percent_or_none(text: str):
    """``--max-distortion``: a percentage of the diagonal ("0.3" or "0.3%") as a fraction, or
    "none" for no bound."""
    import argparse
    import math

    if text.strip().lower() == "none":
        return None
    try:
        value = float(text.strip().removesuffix("%"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a percentage: {text!r}") from None
    if not (math.isfinite(value) and 0 < value < 100):
        raise argparse.ArgumentTypeError(f"must be a percentage in (0, 100) or none, not {text!r}")
    return value / 100


def _percent(text: str) -> float:
    """A percentage (``--max-rms``), "none" not allowed."""
    import argparse

    value = _percent_or_none(text)
    if value is None:
        raise argparse.ArgumentTypeError("must be a percentage in (0, 100)")
    return value


def _payload_bits(args, n_bits):
    from meshmark.payload import parse_hex, parse_message

    if getattr(args, "message", None) is not None:
        return parse_message(args.message, n_bits)
    return parse_hex(args.payload, n_bits)


def _cmd_embed(args) -> int:
    import os
    from pathlib import Path

    from meshmark.mesh import file_sha256, load_mesh, save_mesh
    from meshmark.watermark import embed

    src, dst = Path(args.input), Path(args.output)
    if dst.exists() and os.path.samefile(src, dst) or src.resolve() == dst.resolve():
        raise MeshmarkError(f"output {dst} is the input file: refusing to overwrite it")
    if not dst.parent.resolve().is_dir():
        raise MeshmarkError(f"output directory {dst.parent} does not exist")
    if not os.access(dst.parent.resolve(), os.W_OK):
        raise MeshmarkError(f"output directory {dst.parent} is not writable")
    if args.report:
        _check_output(args.report, args.input, args.output)
        if Path(args.report).resolve() == dst.resolve():
            raise MeshmarkError(f"--report {args.report} is the output mesh")
    if args.min_distance is not None and not 0 <= args.min_distance <= (args.bits or 64):
        raise MeshmarkError(f"--min-distance must lie in 0..{args.bits or 64} bits, "
                            f"not {args.min_distance}")
    if (args.recipient is None) != (args.registry is None):
        raise MeshmarkError("--recipient and --registry go together: the registry records who "
                            "got which payload")
    params = _params(args)
    mesh = load_mesh(src)
    registry = issued = None
    if args.recipient is not None:
        from meshmark.payload import parse_hex
        from meshmark.registry import Registry

        registry = Registry(args.registry)
        issued = registry.reserve(asset=args.asset or src.name, recipient=args.recipient,
                                  key=args.key, params=params, input_sha256=file_sha256(src),
                                  min_distance=args.min_distance)
        bits = parse_hex(issued.payload, params.n_bits)
    else:
        bits = _payload_bits(args, params.n_bits)
    update, close = _progress(args)
    try:
        try:
            marked, report = embed(mesh, bits, key=args.key, params=params, progress=update)
        finally:
            close()
        save_mesh(marked, dst, **_save_options(args))
        if registry is not None:
            issued = registry.confirm(issued.id, output_name=dst.name,
                                      output_sha256=file_sha256(dst))
    except BaseException:
        if registry is not None:
            registry.cancel(issued.id)
        raise
    finally:
        if registry is not None:
            registry.close()
    if args.report:
        info = report.to_dict()
        if issued is not None:
            info["registry"] = {"mark_id": issued.id, "recipient": issued.recipient,
                                "asset": issued.asset, "path": str(args.registry)}
        _write_json_atomic(args.report, info)
    if not args.quiet:
        status = "all bits read back" if report.all_bits_read_back else "SOME BITS NOT READ BACK"
        unit = {"local": "local carriers", "joint": "carriers (global and local)"}.get(
            report.method, "regions")
        print(f"marked {report.n_marked_regions}/{report.n_regions} {unit} of {src.name} "
              f"({status}); max displacement {report.max_displacement:.3g} "
              f"({100 * report.max_displacement / report.bbox_diagonal:.3f} % of the diagonal"
              + ("" if report.max_distortion is None else
                 f", bound {100 * report.max_distortion:g} %")
              + ("" if report.rms_distance is None else
                 f"; RMS {100 * report.rms_distance / report.bbox_diagonal:.4f} %, budget "
                 f"{100 * report.max_rms:g} %, strength {report.strength:.3g}")
              + f") -> {dst}", file=sys.stderr)
        if issued is not None:
            print(f"issued payload {issued.payload} to {issued.recipient!r} for asset "
                  f"{issued.asset!r} (mark {issued.id} in {args.registry})", file=sys.stderr)
    return 0


def _save_options(args) -> dict:
    return {"recompute_normals": False} if getattr(args, "keep_normals", False) else {}


def _cmd_trace(args) -> int:
    from meshmark.mesh import load_mesh
    from meshmark.payload import parse_hex
    from meshmark.registry import Registry
    from meshmark.trace import trace_suspect

    report_path = _check_output(args.report, args.input, args.registry) if args.report else None
    with Registry(args.registry, create=False) as reg:
        rows = reg.issued(key=args.key, asset=args.asset)
    if not rows:
        raise MeshmarkError(f"{args.registry}: no marks issued under this key"
                            + (f" for asset {args.asset!r}" if args.asset else ""))
    mesh = load_mesh(args.input)
    update, close = _progress(args)
    try:
        result, extractions = trace_suspect(mesh.vertices, mesh.faces, rows, key=args.key,
                                            progress=update)
    finally:
        close()
    n = result.n_registered
    if report_path is not None:
        b = result.best
        ext, params = extractions[(b.issued.method, b.issued.n_bits)]
        _write_report(report_path, mesh, ext, parse_hex(b.issued.payload, b.issued.n_bits), args,
                      params, traced={
            "recipient": b.issued.recipient, "asset": b.issued.asset, "mark_id": b.issued.id,
            "n_registered": n, "trace_fpp": b.false_positive_probability})
    if args.json:
        _print_json(result.to_dict())
    else:
        b = result.best
        if result.identified:
            print(f"IDENTIFIED: {b.issued.recipient!r} (asset {b.issued.asset!r}, payload "
                  f"{b.issued.payload}, mark {b.issued.id}): correlation {b.correlation:.3f}, "
                  f"false-positive probability {b.false_positive_probability:.3g} over {n} "
                  "registered payloads")
            also = [c.issued.recipient for c in result.candidates[1:] if c.detected]
            if also:
                print(f"also detected (several copies combined?): {', '.join(map(repr, also))}")
        else:
            print(f"no recipient identified among {n} registered payloads (best: "
                  f"{b.issued.recipient!r}, correlation {b.correlation:.3f}, false-positive "
                  f"probability {b.false_positive_probability:.3g})")
    return 0 if result.identified else 1


def _cmd_batch(args) -> int:
    from meshmark.batch import Options, read_tasks, run_batch

    if args.workers < 1:
        raise MeshmarkError(f"--workers must be at least 1, not {args.workers}")
    params = {k: v for k, v in (("method", args.method), ("strength", args.strength),
                                ("n_bits", args.bits)) if v is not None}
    if hasattr(args, "max_distortion"):
        params["max_distortion"] = args.max_distortion
    if args.max_rms is not None:
        params["max_rms"] = args.max_rms
    _params(args)   # the same checks as a single command, before any work
    if args.payload is not None:
        from meshmark.payload import parse_hex

        parse_hex(args.payload, args.bits or 64)
    tasks = read_tasks(args.source, args.action, args.out)
    if args.threads is not None and args.threads < 1:
        raise MeshmarkError(f"--threads must be at least 1, not {args.threads}")
    threads = args.threads
    if threads is None and args.scheduler is None and args.workers > 1:
        threads = max(1, (os.cpu_count() or 1) // args.workers)   # share the cores, don't fight
    options = Options(key=args.key, payload=args.payload, recipient=args.recipient,
                      registry=args.registry, params=params, min_distance=args.min_distance,
                      threads=threads)
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=f"meshmark batch {args.action}", file=sys.stderr,
                   unit="mesh")

    def progress(done, total, record):
        if bar is not None:
            bar.n = done
            bar.set_postfix_str(f"{record['status']}: {os.path.basename(record['input'])}")
            bar.refresh()

    try:
        summary = run_batch(tasks, options, args.out, workers=args.workers,
                            scheduler=args.scheduler, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        _print_json({"ran": summary.ran, "done": len(summary.done), "failed": len(summary.failed),
                     "records": list(summary.records)})
    else:
        print(f"batch {args.action}: {len(summary.done)} done ({summary.ran} run now, "
              f"{len(tasks) - summary.ran} done before), {len(summary.failed)} failed; summary in "
              f"{os.path.join(args.out, 'summary.csv')}")
        for r in summary.failed:
            print(f"failed: {r['input']}: {r['error']}")
    return 1 if summary.failed else 0


def _cmd_registry(args) -> int:
    import csv
    import io

    from meshmark.registry import Registry

    with Registry(args.registry, create=False) as reg:
        if args.action == "show":
            if args.id is None:
                raise MeshmarkError("registry show needs a mark id")
            _print_json(reg.get(args.id).to_dict())
            return 0
        rows = reg.issued(include_pending=args.all)
    if args.action == "export":
        if args.json:
            text = json.dumps([r.to_dict() for r in rows], indent=2) + "\n"
        else:
            buf = io.StringIO()
            fields = [f for f in rows[0].to_dict() if f != "params"] if rows else ["id"]
            w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
            w.writeheader()
            for r in rows:
                w.writerow(r.to_dict())
            text = buf.getvalue()
        if args.out:
            from meshmark.mesh import atomic_write

            atomic_write(_check_output(args.out, args.registry), text)
        else:
            sys.stdout.write(text)
        return 0
    if args.json:
        _print_json([r.to_dict() for r in rows])
        return 0
    print(f"{'id':>4}  {'asset':24} {'recipient':24} {'payload':16}  {'method':7} created")
    for r in rows:
        print(f"{r.id:4d}  {r.asset[:24]:24} {r.recipient[:24]:24} {r.payload:16}  {r.method:7} "
              f"{r.created}{'' if r.status == 'issued' else ' (pending)'}")
    return 0


def _write_json_atomic(path, obj) -> None:
    from meshmark.mesh import atomic_write

    atomic_write(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def _require_area(V, F, path) -> None:
    import numpy as np

    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    if not np.linalg.norm(np.cross(e1, e2), axis=1).sum() > 0:
        raise MeshmarkError(f"{path}: mesh has zero surface area (all faces degenerate)")


def _check_output(path, *inputs):
    """An output path that can be written and is none of the inputs (checked before any work)."""
    from pathlib import Path

    out = Path(path)
    if out.is_dir():
        raise MeshmarkError(f"{out}: is a directory")
    if not out.parent.is_dir():
        raise MeshmarkError(f"{out}: directory {out.parent} does not exist")
    if any(out.exists() and Path(i).exists() and out.samefile(i) for i in inputs):
        raise MeshmarkError(f"{out}: refusing to overwrite the input")
    return out


def _write_report(path, mesh, ext, bits, args, params, traced=None) -> None:
    from meshmark.mesh import atomic_write, file_sha256
    from meshmark.report import evidence_report

    digest = file_sha256(args.input)
    atomic_write(path, evidence_report(
        mesh.vertices, mesh.faces, ext, bits, key=args.key, params=params,
        source_name=os.path.basename(args.input), source_sha256=digest, traced=traced))


def _cmd_demo(args) -> int:
    from pathlib import Path

    from meshmark.demo import KEY, PAYLOAD, run_demo

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise MeshmarkError(f"{out}: exists and is not a directory")
    update, close = _progress(args)
    try:
        rows, summary = run_demo(out, params=_params(args), progress=update)
    finally:
        close()
    if args.json:
        _print_json({"summary": summary, "attacks": [r.__dict__ for r in rows]})
        return 0 if all(r.detected for r in rows) else 1
    print(f"demo mesh: {summary['n_vertices']} vertices, marked in {summary['embed_seconds']:.1f} s "
          f"with payload {PAYLOAD} and key \"{KEY}\": {summary['carriers_marked']} carriers "
          f"(1 global), Hausdorff distance {100 * summary['hausdorff_relative']:.2f} % of the diagonal")
    print(f"{'attack':16} {'vertices':>8} {'mark':>9} {'best corr':>9} {'found in':>9} "
          f"{'false-positive p':>16}  file")
    for r in rows:
        print(f"{r.attack:16} {r.n_vertices:8d} {'FOUND' if r.detected else 'not found':>9} "
              f"{r.max_correlation:9.3f} {f'{r.n_found}/{r.n_read}':>9} "
              f"{r.false_positive_probability:16.3g}  {out / r.file}")
    print(f"evidence report of the cut copy: {out / summary['report']}")
    print(f"try: meshmark detect {out / 'cut.ply'} --payload {PAYLOAD} --key \"{KEY}\" "
          f"--report cut-report.html")
    return 0 if all(r.detected for r in rows) else 1


def _cmd_extract(args) -> int:
    from meshmark.mesh import load_mesh
    from meshmark.payload import to_hex
    from meshmark.watermark import extract

    params = _params(args)
    mesh = load_mesh(args.input)
    update, close = _progress(args)
    try:
        ext = extract(mesh, key=args.key, params=params, progress=update)
    finally:
        close()
    if args.json:
        _print_json(ext.to_dict())
        return 0
    print(ext.consensus_hex)
    if params.method in ("local", "joint"):
        what = "local carriers" if params.method == "local" else "carriers (1 global)"
        print(f"{len(ext.regions)} {what} read; the consensus is voted by those that read "
              f"like marked ones")
        return 0
    for r in (r for r in ext.regions if r.partition == 0):
        print(f"region {r.id}: seed {r.seed_vertex}, {r.n_vertices} vertices, bits {to_hex(r.bits)}"
              f", {r.erasures} erasures")
    return 0


def _cmd_detect(args) -> int:
    from meshmark.detection import detect_from
    from meshmark.mesh import load_mesh
    from meshmark.watermark import extract

    params = _params(args)
    bits = _payload_bits(args, params.n_bits)
    report = _check_output(args.report, args.input) if args.report else None
    mesh = load_mesh(args.input)
    update, close = _progress(args)
    try:
        ext = extract(mesh, key=args.key, params=params, progress=update)
        det = detect_from(ext, bits, params)
        if report is not None:
            if update:
                update("writing the evidence report")
            _write_report(report, mesh, ext, bits, args, params)
    finally:
        close()
    if args.json:
        _print_json(det.to_dict())
    else:
        verdict = "DETECTED" if det.detected else "not detected"
        primary = sum(r.partition == 0 for r in det.regions)
        if params.method in ("local", "joint"):
            what = "local carriers" if params.method == "local" else "carriers (1 global)"
            print(f"{verdict}: max correlation {det.max_correlation:.3f} (threshold "
                  f"{det.threshold:.3f}), found in {det.n_detected_regions} of {det.n_regions} "
                  f"{what} read, false-positive probability {det.false_positive_probability:.3g}")
            for r in det.regions:
                if r.detected:
                    print(f"carrier {r.id} ({r.kind}): {r.n_vertices} vertices, correlation "
                          f"{r.correlation:.3f}, {r.erasures} erasures, detected")
            return 0 if det.detected else 1
        print(f"{verdict}: max correlation {det.max_correlation:.3f} (threshold {det.threshold:.3f}),"
              f" found in {det.n_detected_regions} of {primary} regions ({det.n_regions} read, with"
              f" alternative partitions), false-positive probability "
              f"{det.false_positive_probability:.3g}")
        shown = [r for r in det.regions if r.partition == 0 or r.detected]
        for r in shown:
            print(f"region {r.id}: seed {r.seed_vertex}, {r.n_vertices} vertices, "
                  f"correlation {r.correlation:.3f}, {r.erasures} erasures"
                  f"{', detected' if r.detected else ''}")
    return 0 if det.detected else 1


def _cmd_info(args) -> int:
    from meshmark.mesh import TINY_PART, check_mesh, load_mesh, surface_diagonal
    from meshmark.seams import weld

    mesh = load_mesh(args.mesh)
    info = {"path": str(args.mesh), "format": mesh.format,
            "n_file_faces": len(mesh._polygon_arrays()[0])}
    info.update(check_mesh(mesh.vertices, mesh.faces).to_dict())
    welded = weld(mesh.vertices, mesh.faces)
    surface = check_mesh(welded.vertices, welded.faces) if not welded.identity else None
    info["n_coincident_vertices"] = welded.n_merged
    info["watermark_surface"] = {
        "n_vertices": int(welded.vertices.shape[0]),
        "n_components": surface.n_components if surface else info["n_components"],
        "n_boundary_loops": surface.n_boundary_loops if surface else info["n_boundary_loops"],
        "n_nonmanifold_edges": (surface.n_nonmanifold_edges if surface
                                else info["n_nonmanifold_edges"]),
        "n_duplicate_faces_dropped": welded.n_duplicate_faces,
        "diagonal": surface_diagonal(welded.vertices, welded.faces),
    }
    if args.json:
        _print_json(info)
        return 0
    g = "n/a (non-manifold or non-orientable)" if info["genus"] is None else info["genus"]
    attrs = ", ".join(f"{k} {tuple(v.shape[1:]) or ''}".strip()
                      for k, v in mesh.vertex_attributes.items()) or "none"
    print(f"{info['path']} ({info['format']})\n"
          f"  vertices            {info['n_vertices']}\n"
          f"  faces               {info['n_faces']} triangles"
          f" ({info['n_file_faces']} faces in the file)\n"
          f"  edges               {info['n_edges']}\n"
          f"  components          {info['n_components']}\n"
          f"  boundary loops      {info['n_boundary_loops']} ({info['n_boundary_edges']} edges)\n"
          f"  non-manifold        {info['n_nonmanifold_edges']} edges, "
          f"{info['n_nonmanifold_vertices']} vertices\n"
          f"  unreferenced verts  {info['n_unreferenced_vertices']}\n"
          f"  degenerate faces    {info['n_degenerate_faces']}\n"
          f"  Euler char., genus  {info['euler_characteristic']}, {g}\n"
          f"  closed / oriented   {info['is_closed']} / {info['is_oriented']}\n"
          f"  bbox diagonal       {info['bbox_diagonal']:.6g}\n"
          f"  vertex attributes   {attrs}")
    ws = info["watermark_surface"]
    print("  for the watermark:\n"
          f"    coincident vertices welded (seams): {info['n_coincident_vertices']} -> "
          f"{ws['n_vertices']} vertices, {ws['n_components']} components, "
          f"{ws['n_boundary_loops']} boundary loops; copies move identically\n"
          f"    repeated faces dropped: {ws['n_duplicate_faces_dropped']} (their area would count "
          f"twice)\n"
          f"    unreferenced vertices are not moved; degenerate faces carry no area\n"
          f"    non-manifold edges ({ws['n_nonmanifold_edges']}): the cotan Laplacian sums every "
          f"face on an edge (well-posed); carriers are balls of surface, not charts\n"
          f"    components: the global carrier spans them all, local carriers are balls of "
          f"surface (any component); parts under {100 * TINY_PART:g} % of the area do not "
          f"count for the size (diagonal {ws['diagonal']:.6g})")
    return 0


def _cmd_salient(args) -> int:
    from meshmark.mesh import load_mesh
    from meshmark.saliency import salient_points

    mesh = load_mesh(args.mesh)
    kw = {"n_points": args.n_points}
    if args.t is not None:
        kw["t"] = args.t
    if args.k is not None:
        kw["k"] = args.k
    sp = salient_points(mesh.vertices, mesh.faces, **kw)
    if args.json:
        _print_json({"path": str(args.mesh), **sp.to_dict()})
        return 0
    print(f"{args.mesh}: {len(sp.indices)} salient points (t = {sp.t:g} / lambda2, "
          f"lambda2 = {sp.lambda2:.6g})")
    for i, p, a, q in zip(sp.indices, sp.positions, sp.adf, sp.persistence, strict=True):
        print(f"  vertex {i:7d}  ({p[0]:.6g}, {p[1]:.6g}, {p[2]:.6g})  adf {a:.6g}  "
              f"persistence {q:.3f}")
    return 0


def _region_colours(label):
    """Distinct RGB (uint8) per region id: golden-ratio hues; unreachable (-1) grey."""
    import colorsys

    import numpy as np

    p = int(label.max(initial=-1)) + 1
    pal = np.array([colorsys.hsv_to_rgb((0.61803398875 * r) % 1.0, 0.75, 0.95) for r in range(p)]
                   + [(0.5, 0.5, 0.5)]).reshape(-1, 3)
    return np.round(pal[np.where(label >= 0, label, p)] * 255).astype(np.uint8)


def _cmd_regions(args) -> int:
    import numpy as np

    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh
    from meshmark.regions import voronoi_regions
    from meshmark.saliency import salient_points

    if args.out:
        _check_output(args.out, args.mesh)
    mesh = load_mesh(args.mesh)
    V, F = mesh.vertices, mesh.faces
    sp = salient_points(V, F)
    if len(sp.indices) == 0:
        raise MeshmarkError(f"no salient points found on {args.mesh}")
    reg = voronoi_regions(V, F, sp.indices)
    if args.out:
        save_mesh(mesh_from_arrays(V, F, vertex_attributes={"color": _region_colours(reg.label)}),
                  args.out)
    rows = []
    for r in range(reg.n_regions):
        d = reg.distance[reg.vertices[r]]
        rows.append({"region": r, "seed": int(reg.seeds[r]), "n_vertices": int(len(reg.vertices[r])),
                     "n_faces": int(len(reg.faces[r])),
                     "max_distance": float(d.max()) if d.size else 0.0,
                     "neighbours": [int(x) for x in reg.neighbours[r]]})
    n_unreached = int(np.sum(reg.label < 0))
    if args.json:
        _print_json({"path": str(args.mesh), "n_vertices": int(len(V)), "n_faces": int(len(F)),
                     "n_regions": reg.n_regions, "n_unreached_vertices": n_unreached,
                     "regions": rows, "out": str(args.out) if args.out else None})
        return 0
    print(f"{args.mesh}: {reg.n_regions} geodesic Voronoi regions around the salient points"
          + (f", {n_unreached} vertices unreached" if n_unreached else ""))
    for row in rows:
        print(f"  region {row['region']:2d}  seed {row['seed']:7d}  {row['n_vertices']:7d} vertices"
              f"  {row['n_faces']:7d} faces  radius {row['max_distance']:.6g}"
              f"  neighbours {row['neighbours']}")
    if args.out:
        print(f"wrote {args.out} (per-vertex region colours)")
    return 0


def _cmd_attack(args) -> int:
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
    else:  # args.reorder (the group is required)
        name = "reorder vertices and faces"
        V2, F2, vmap = attacks.reorder(V, F, seed=seed, return_map=True)

    if args.noise is not None or args.smooth is not None or args.quantize is not None or args.rst:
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


def _add_distortion_option(p) -> None:
    import argparse

    from meshmark.params import DEFAULT_MAX_DISTORTION

    # SUPPRESS: the attribute exists only when given ("none" parses to None, no bound)
    p.add_argument("--max-distortion", type=_percent_or_none, default=argparse.SUPPRESS,
                   metavar="PERCENT",
                   help="no vertex moves further than this percentage of the bounding-box diagonal, "
                        "so neither does the Hausdorff distance (default "
                        f"{100 * DEFAULT_MAX_DISTORTION:g}; none: no bound); exit 2 if the payload "
                        "cannot be carried within it")
    p.add_argument("--max-rms", type=_percent, default=None, metavar="PERCENT",
                   help="RMS distortion budget, percent of the diagonal (Metro's RMS surface "
                        "distance): the strength is lowered until the mark fits it; exit 2 if "
                        "it cannot (default: no budget)")


def _add_mark_options(p, *, payload: bool) -> None:
    from meshmark.params import METHODS

    if payload:
        g = p.add_mutually_exclusive_group(required=True)
        g.add_argument("--payload", metavar="HEX", help="payload as hex (bits/4 digits)")
        g.add_argument("--message", metavar="TEXT", help="payload as a short UTF-8 message")
        if payload == "or-recipient":
            g.add_argument("--recipient", metavar="NAME",
                           help="issue a fresh payload to NAME and record it in --registry")
    p.add_argument("--key", help="secret key (any string); none: the paper's plain method")
    p.add_argument("--bits", type=int, default=None, help="payload length in bits (default 64)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="joint (default: Cho's global carrier and crop-resilient local "
                        "carriers, embedded together), salient (the paper's regions), global "
                        "(Cho 2007) or local (the local carriers alone)")
    p.add_argument("--regions", type=int, default=None, help="number of salient regions")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")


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


# --- parser ----------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line ``meshmark: error: …`` and exit 2, like every other
    error (argparse prints a usage block; ``--help`` still shows it)."""

    def error(self, message: str):
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        print(f"meshmark: error: {command}{message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="meshmark",
        description="Robust blind watermarking of 3D triangle meshes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # registrations: one block per sub-command
    p = sub.add_parser("bench", help="reproduce the paper's Tables I-III and the benchmark grid")
    p.add_argument("meshes", nargs="*", metavar="MESH", help="default: the paper meshes in ../shared/meshes")
    p.add_argument("--out", default="bench-out", help="output directory (default bench-out)")
    p.add_argument("--quick", action="store_true", help="two strengths per attack family, fewer samples")
    p.add_argument("--seed", type=int, default=0, help="payload and attack seed")
    p.add_argument("--methods", default=None, metavar="M1,M2",
                   help="methods to bench (default: all, joint,salient,global,local)")
    p.add_argument("--strength", type=float, default=None,
                   help="alpha of eq. 11 (default 0.2, the local carriers of joint 0.1; 0.1 for "
                        "--method local)")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("demo", help="mark a built-in mesh, attack it, detect each copy (no file needed)")
    p.add_argument("--out", default="meshmark-demo", metavar="DIR",
                   help="where the meshes and the evidence report go (default meshmark-demo)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("embed", help="watermark a mesh")
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    _add_mark_options(p, payload="or-recipient")
    p.add_argument("--strength", type=float, default=None,
                   help="alpha of eq. 11 (default 0.2, the local carriers of joint 0.1; 0.1 for "
                        "--method local)")
    _add_distortion_option(p)
    p.add_argument("--report", metavar="REPORT.json", help="write an embedding report")
    p.add_argument("--registry", metavar="DB", help="SQLite registry of issued marks (with --recipient)")
    p.add_argument("--asset", metavar="NAME", help="asset name in the registry (default: IN's file name)")
    p.add_argument("--min-distance", type=int, default=None, metavar="D",
                   help="issued payloads differ in at least D bits (default: a quarter of the bits)")
    p.add_argument("--keep-normals", action="store_true",
                   help="glTF: keep the file's vertex normals (default: recompute those of moved vertices)")
    p.set_defaults(func=_cmd_embed)

    p = sub.add_parser("trace", help="whose copy is this? rank the payloads a registry issued")
    p.add_argument("input", metavar="SUSPECT")
    p.add_argument("--registry", metavar="DB", required=True)
    p.add_argument("--key", help="the key the copies were marked with")
    p.add_argument("--asset", metavar="NAME", help="only payloads issued for this asset")
    p.add_argument("--report", metavar="REPORT.html",
                   help="also write the HTML evidence report of the best match, naming its recipient")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    p.set_defaults(func=_cmd_trace)

    p = sub.add_parser("batch", help="embed, detect or trace over a directory or CSV manifest")
    p.add_argument("action", choices=["embed", "detect", "trace"])
    p.add_argument("source", metavar="MANIFEST.csv|DIR",
                   help="a directory of meshes, or a CSV with columns input[,output,recipient,payload,asset]")
    p.add_argument("--out", required=True, metavar="DIR", help="outputs and summary.csv/json go here")
    p.add_argument("--registry", metavar="DB", help="registry of issued marks (embed with recipients; trace)")
    p.add_argument("--key", help="secret key")
    p.add_argument("--payload", metavar="HEX", help="payload for every row without one")
    p.add_argument("--recipient", metavar="NAME", help="recipient for every row without one")
    p.add_argument("--min-distance", type=int, default=None, metavar="D")
    p.add_argument("--method", choices=("joint", "salient", "global", "local"), default=None)
    p.add_argument("--strength", type=float, default=None)
    _add_distortion_option(p)
    p.add_argument("--bits", type=int, default=None)
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--threads", type=int, default=None, metavar="T",
                   help="threads per task (default: the cores shared among --workers)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster, e.g. tcp://host:8786 (needs dask[distributed])")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser("registry", help="inspect a registry of issued marks: list, show ID, export")
    p.add_argument("registry", metavar="DB")
    p.add_argument("action", choices=["list", "show", "export"])
    p.add_argument("id", nargs="?", type=int, help="mark id (show)")
    p.add_argument("--json", action="store_true", help="JSON instead of a table (list) or CSV (export)")
    p.add_argument("--out", metavar="FILE", help="export: write to FILE (atomically) instead of stdout")
    p.add_argument("--all", action="store_true", help="include pending reservations")
    p.add_argument("--quiet", action="store_true", help="(no progress output; accepted everywhere)")
    p.set_defaults(func=_cmd_registry)

    p = sub.add_parser("extract", help="read the payload from a mesh (blind)")
    p.add_argument("input", metavar="IN")
    _add_mark_options(p, payload=False)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_cmd_extract)

    p = sub.add_parser("detect", help="is this payload in the mesh? exit 0 yes, 1 no, 2 error")
    p.add_argument("input", metavar="IN")
    p.add_argument("--report", metavar="REPORT.html",
                   help="also write a self-contained HTML evidence report (3D view, renders, table)")
    _add_mark_options(p, payload=True)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser("info", help="mesh statistics: counts, components, boundaries, genus")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quiet", action="store_true",
                   help="accepted by every command; info writes nothing on stderr anyway")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("attack", help="apply one benchmark attack to a mesh (for robustness tests)")
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--noise", type=float, metavar="A",
                   help="additive noise, A %% of the mean vertex distance to the centroid")
    g.add_argument("--smooth", type=int, metavar="N", help="N iterations of Laplacian smoothing")
    g.add_argument("--quantize", type=int, metavar="R", help="quantize coordinates to R bits")
    g.add_argument("--simplify", type=float, metavar="P", help="remove P %% of faces (QEM)")
    g.add_argument("--subdivide", choices=["midpoint", "loop"], help="one 1-to-4 subdivision")
    g.add_argument("--crop", type=float, metavar="P", help="cut P %% of the area with a plane")
    g.add_argument("--crop-ball", type=float, metavar="P",
                   help="keep one geodesic ball holding P %% of the area")
    g.add_argument("--rst", action="store_true", help="random rotation, translation and scale")
    g.add_argument("--reorder", action="store_true", help="random vertex and face order")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--noise-dist", choices=["uniform", "gaussian"], default="uniform",
                   help="noise distribution (default uniform, the benchmark's)")
    p.add_argument("--step", type=float, default=0.03, help="smoothing step lambda (default 0.03)")
    p.add_argument("--simplify-method", choices=["fast", "qslim"], default="fast",
                   help="fast-simplification (default) or libigl qslim (slower, closer)")
    p.add_argument("--json", action="store_true", help="one JSON summary object on stdout")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=_cmd_attack)

    p = sub.add_parser("salient", help="salient points: persistent maxima of the ADF (eq. 5)")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("--quiet", action="store_true",
                   help="accepted by every command; salient writes nothing on stderr anyway")
    p.add_argument("--n-points", type=int, default=6, help="maximum number of points (default 6)")
    p.add_argument("--t", type=float, default=None,
                   help="diffusion time in units of 1/lambda2 (default: saliency.DEFAULT_T)")
    p.add_argument("--k", type=int, default=None,
                   help="number of eigenpairs (default: saliency.DEFAULT_K)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object; its 'points' is a list of {index, position, adf}")
    p.set_defaults(func=_cmd_salient)

    p = sub.add_parser("regions", help="geodesic Voronoi regions around the salient points")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("--quiet", action="store_true",
                   help="accepted by every command; regions writes nothing on stderr anyway")
    p.add_argument("--json", action="store_true", help="one JSON summary object on stdout")
    p.add_argument("--out", metavar="COLOURED.ply", default=None,
                   help="write a copy with per-vertex region colours")
    p.set_defaults(func=_cmd_regions)
    return parser




def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # _Parser printed its one-line error (or --help its text)
        return 2 if exc.code not in (0, None) else 0
    try:
        with warnings.catch_warnings(record=True) as notes:
            warnings.simplefilter("always", MeshmarkNote)
            try:
                return int(args.func(args) or 0)
            finally:
                for n in notes:
                    if issubclass(n.category, MeshmarkNote):
                        if not getattr(args, "quiet", False):
                            print(f"meshmark: note: {n.message}", file=sys.stderr)
                    else:  # anything else keeps Python's own report
                        warnings.showwarning(n.message, n.category, n.filename, n.lineno)
    except MeshmarkError as exc:
        print(f"meshmark: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `meshmark … --json | head`: the reader left, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (keep interpreter shutdown quiet)
        except OSError:
            pass
        return 0
    except OSError as exc:
        print(f"meshmark: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
    except Exception as exc:  # sqlite3.Error from a locked or corrupt registry, and the like
        if type(exc).__module__.split(".")[0] not in ("sqlite3",):
            raise
        print(f"meshmark: error: registry: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
