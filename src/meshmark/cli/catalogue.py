"""An asset owner's catalogue: ``trace``, ``batch``, ``registry``."""

from __future__ import annotations

import json
import os
import sys

from meshmark.cli.common import _check_output, _params, _print_json, _progress, _write_report
from meshmark.errors import MeshmarkError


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
        elif result.collusion is not None and result.collusion.detected:
            c = result.collusion
            print(f"COLLUSION: no single recipient, but the copies of {c.first.recipient!r} and "
                  f"{c.second.recipient!r} were combined: {c.agreement} of the {c.n_common} bits "
                  f"their payloads share read as marked, false-positive probability "
                  f"{c.false_positive_probability:.3g} over every pair of {n} registered payloads")
        else:
            print(f"no recipient identified among {n} registered payloads (best: "
                  f"{b.issued.recipient!r}, correlation {b.correlation:.3f}, false-positive "
                  f"probability {b.false_positive_probability:.3g})")
    named = result.identified or (result.collusion is not None and result.collusion.detected)
    return 0 if named else 1


def task_threads(threads: int | None, workers: int, scheduler, cores: int) -> int | None:
    """Threads each batch task may use: as given; else the cores shared among local ``workers``
    (two workers so limited ran 1.65× one process on 2 cores, docs/bench/batch.txt; unlimited,
    they fought for both cores); else 1 on a
    Dask cluster, whose workers run one task per thread (``nthreads`` = their cores), so more
    would oversubscribe them the same way; else no limit (one process has the machine)."""
    if threads is not None:
        return threads
    if scheduler is not None:
        return 1
    return max(1, cores // workers) if workers > 1 else None


def _cmd_batch(args) -> int:
    from meshmark.batch import Options, read_tasks, run_batch

    if args.workers < 1:
        raise MeshmarkError(f"--workers must be at least 1, not {args.workers}")
    params = {k: v for k, v in (("method", args.method), ("strength", args.strength),
                                ("n_bits", args.bits)) if v is not None}
    if hasattr(args, "max_distortion"):
        params["max_distortion"] = args.max_distortion
    if hasattr(args, "max_rms"):
        params["max_rms"] = args.max_rms
    if args.tangent_cost is not None:
        params["tangent_cost"] = args.tangent_cost
    _params(args)   # the same checks as a single command, before any work
    if args.payload is not None:
        from meshmark.payload import parse_hex

        parse_hex(args.payload, args.bits or 64)
    tasks = read_tasks(args.source, args.action, args.out)
    if args.threads is not None and args.threads < 1:
        raise MeshmarkError(f"--threads must be at least 1, not {args.threads}")
    threads = task_threads(args.threads, args.workers, args.scheduler, os.cpu_count() or 1)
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
