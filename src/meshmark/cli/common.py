"""Helpers shared by the sub-commands: parameters from arguments, progress, outputs."""

from __future__ import annotations

import argparse
import json
import os
import sys

from meshmark.errors import MeshmarkError


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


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
    if hasattr(args, "max_rms"):
        changes["max_rms"] = args.max_rms
    if getattr(args, "tangent_cost", None) is not None:
        changes["tangent_cost"] = args.tangent_cost
    if getattr(args, "no_radius_scan", False):
        changes["radius_scan"] = False
    changes.update(extra)
    return Params(**changes)


def _percent_or_none(text: str):
    """``--max-distortion``, ``--max-rms``: a percentage of the diagonal ("0.3" or "0.3%") as a
    fraction, or "none" for no bound."""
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


def _tangent_cost(text: str) -> float:
    """``--tangent-cost``: a number in (0, 1]."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= 1):
        raise argparse.ArgumentTypeError(f"must lie in (0, 1], not {text!r}")
    return value


def _payload_bits(args, n_bits):
    from meshmark.payload import parse_hex, parse_message

    if getattr(args, "message", None) is not None:
        return parse_message(args.message, n_bits)
    return parse_hex(args.payload, n_bits)


def _save_options(args) -> dict:
    return {"recompute_normals": False} if getattr(args, "keep_normals", False) else {}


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


def _add_distortion_option(p) -> None:

    from meshmark.params import DEFAULT_MAX_DISTORTION, DEFAULT_MAX_RMS

    # SUPPRESS: the attribute exists only when given ("none" parses to None, no bound)
    p.add_argument("--max-distortion", type=_percent_or_none, default=argparse.SUPPRESS,
                   metavar="PERCENT",
                   help="no vertex moves further than this percentage of the bounding-box diagonal, "
                        "so neither does the Hausdorff distance (default "
                        f"{100 * DEFAULT_MAX_DISTORTION:g}; none: no bound); exit 2 if the payload "
                        "cannot be carried within it")
    p.add_argument("--max-rms", type=_percent_or_none, default=argparse.SUPPRESS,
                   metavar="PERCENT",
                   help="RMS distortion budget, percent of the diagonal (Metro's RMS surface "
                        "distance): the strength is lowered until the mark fits it; exit 2 if "
                        "it cannot (default: a target of "
                        f"{100 * DEFAULT_MAX_RMS['joint']:g} for the default method, kept where "
                        "a lower strength can meet it; none for the others; none: no budget)")
    p.add_argument("--tangent-cost", type=_tangent_cost, default=None, metavar="T",
                   help="cost of moving a vertex along the surface relative to across it, in "
                        "(0, 1], for Cho's global carrier and the salient method's regions: 1 is "
                        "Cho's radial move; lower slides vertices along the surface, which changes "
                        "the shape less for the same mark (the local carriers always move "
                        "radially; default 0.1 for --method joint, 1 for the others)")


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
