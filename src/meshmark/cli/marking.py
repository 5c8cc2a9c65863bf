"""The sub-commands that mark and read: ``embed``, ``extract``, ``detect``, ``demo``."""

from __future__ import annotations

import os
import sys

from meshmark.cli.common import (
    _check_output,
    _params,
    _payload_bits,
    _print_json,
    _progress,
    _save_options,
    _write_json_atomic,
    _write_report,
)
from meshmark.errors import MeshmarkError


def _cmd_embed(args) -> int:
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
            marked, report = embed(mesh, bits, key=args.key, params=params, progress=update,
                                   target=dst)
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
        unpaired = sum(r.paired is False for r in report.regions)
        if unpaired:   # found again by the radius scan alone (docs/crop-carriers.md)
            unit = unit.rstrip(")") + (", " if unit.endswith(")") else " (") + f"{unpaired} unpaired)"
        print(f"marked {report.n_marked_regions}/{report.n_regions} {unit} of {src.name} "
              f"({status}); max displacement {report.max_displacement:.3g} "
              f"({100 * report.max_displacement / report.bbox_diagonal:.3f} % of the diagonal"
              + ("" if report.max_distortion is None else
                 f", bound {100 * report.max_distortion:g} %")
              + ("" if report.rms_distance is None else
                 f"; RMS {100 * report.rms_distance / report.bbox_diagonal:.4f} %, "
                 + ("over the default " if report.rms_distance > report.max_rms
                    * report.bbox_diagonal else "")
                 + f"budget {100 * report.max_rms:g} %, strength {report.strength:.3g}")
              + f") -> {dst}", file=sys.stderr)
        if issued is not None:
            print(f"issued payload {issued.payload} to {issued.recipient!r} for asset "
                  f"{issued.asset!r} (mark {issued.id} in {args.registry})", file=sys.stderr)
    return 0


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
    from meshmark.watermark import decides, extract

    params = _params(args)
    bits = _payload_bits(args, params.n_bits)
    report = _check_output(args.report, args.input) if args.report else None
    mesh = load_mesh(args.input)
    update, close = _progress(args)
    try:
        # the radius scan only where it could decide (its readings never change a positive
        # decision); an evidence report, and --thorough, list every carrier
        thorough = args.thorough or report is not None
        until = None if thorough else decides(bits, params)
        ext = extract(mesh, key=args.key, params=params, progress=update, until=until)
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
                  f"{det.threshold:.3f}{_by_margins(det)}), found in {det.n_detected_regions} of "
                  f"{det.n_regions} {what} read, false-positive probability "
                  f"{det.false_positive_probability:.3g}")
            for r in det.regions:
                if r.detected:
                    kind = ", ".join([r.kind] + ["mirrored"] * r.mirrored
                                     + ["radius scan"] * r.scanned)
                    print(f"carrier {r.id} ({kind}): {r.n_vertices} vertices, correlation "
                          f"{r.correlation:.3f}, {r.erasures} erasures, p {r.p_value:.3g}, detected")
            return 0 if det.detected else 1
        print(f"{verdict}: max correlation {det.max_correlation:.3f} (threshold {det.threshold:.3f}"
              f"{_by_margins(det)}), found in {det.n_detected_regions} of {primary} regions "
              f"({det.n_regions} read, with alternative partitions), false-positive probability "
              f"{det.false_positive_probability:.3g}")
        shown = [r for r in det.regions if r.partition == 0 or r.detected]
        for r in shown:
            print(f"region {r.id}: seed {r.seed_vertex}, {r.n_vertices} vertices, "
                  f"correlation {r.correlation:.3f}, {r.erasures} erasures"
                  f"{', detected' if r.detected else ''}")
    return 0 if det.detected else 1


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


def _by_margins(det) -> str:
    """A note when the mark was found although no correlation reached τ: the margin test did it."""
    if det.detected and det.max_correlation < det.threshold:
        return "; found by the margin test, which weighs each bit by its bin's margin"
    return ""
