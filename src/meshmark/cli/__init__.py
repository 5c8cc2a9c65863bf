"""The ``meshmark`` command line: a thin layer over the library.

Every sub-command is one ``_cmd_*`` function taking the parsed arguments and returning the exit
status, in the module of its concern (``marking``, ``catalogue``, ``inspection``, ``tools``); this
module holds the parser and :func:`main`.
Bad input raises :class:`~meshmark.errors.MeshmarkError` somewhere below; :func:`main` turns it into a
single ``meshmark: error: …`` line on stderr and exit status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from meshmark.cli.catalogue import _cmd_batch, _cmd_registry, _cmd_trace
from meshmark.cli.common import _add_distortion_option, _add_mark_options
from meshmark.cli.inspection import _cmd_info, _cmd_regions, _cmd_salient
from meshmark.cli.marking import _cmd_demo, _cmd_detect, _cmd_embed, _cmd_extract
from meshmark.cli.tools import _cmd_attack, _cmd_bench
from meshmark.errors import MeshmarkError, MeshmarkNote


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
                   help="threads per task (default: the cores shared among --workers; 1 on a "
                        "--scheduler cluster, whose workers run a task per thread)")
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
    p.add_argument("--no-radius-scan", action="store_true",
                   help="skip the radius scan for carriers whose partner a crop cut (faster on "
                        "unmarked meshes; see Params.radius_scan)")
    p.set_defaults(func=_cmd_extract)

    p = sub.add_parser("detect", help="is this payload in the mesh? exit 0 yes, 1 no, 2 error")
    p.add_argument("input", metavar="IN")
    p.add_argument("--report", metavar="REPORT.html",
                   help="also write a self-contained HTML evidence report (3D view, renders, table)")
    _add_mark_options(p, payload=True)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--no-radius-scan", action="store_true",
                   help="skip the radius scan for carriers whose partner a crop cut (faster on "
                        "unmarked meshes; see Params.radius_scan)")
    p.add_argument("--thorough", action="store_true",
                   help="run the radius scan even when the other carriers already found the mark "
                        "(lists every carrier; slower on large meshes; --report implies it)")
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
    g.add_argument("--mirror", choices=["x", "y", "z"],
                   help="reflect in the plane normal to this axis (faces kept: winding reversed)")
    g.add_argument("--flip-faces", action="store_true",
                   help="reverse every face's orientation (positions unchanged)")
    g.add_argument("--stretch", type=float, metavar="P",
                   help="scale x by 1 + P/100, y and z unchanged (non-uniform scaling)")
    g.add_argument("--taubin", type=int, metavar="N",
                   help="N iterations of Taubin smoothing, lambda 0.5 / mu -0.53 (MeshLab's defaults)")
    g.add_argument("--cluster", type=int, metavar="CELLS",
                   help="vertex-clustering decimation, CELLS cubes along the longest side")
    g.add_argument("--unweld", action="store_true",
                   help="every face its own three vertices (a triangle soup, as STL stores it)")
    g.add_argument("--flip-edges", type=float, metavar="P",
                   help="flip P %% of the interior edges at random (the faces re-triangulated)")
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
