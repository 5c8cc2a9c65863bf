"""Bad input to any command: one ``meshmark: error: …`` line on stderr, exit 2, nothing written.

The contract (the project's standards) for every command and every kind of bad input:

* exit status 2;
* stderr is exactly one line, starting with ``meshmark: error: `` — no Python warning, no traceback
  (argparse's multi-line ``usage: …`` block breaks the contract too: those cases are real failures,
  not a weaker variant of the contract);
* no output file written, the input file byte-identical, a pre-existing output file untouched.

Each case builds its files in a fresh directory of its own (``tmp_path_factory``; small meshes made in
code), runs the real command line in a subprocess (``python -m meshmark.cli``, ``PYTHONWARNINGS``
unset, cwd that directory) so that warnings and tracebacks on the real stderr are seen, and compares a
snapshot of everything in the directory (content hash, symlink target, directory mode) before and
after: a stray
output, a half-written temp file, a changed input or a replaced existing output all show up there.

Mesh-file cases are crossed with the commands that read a mesh (embed, extract, detect, info, salient,
regions, attack): those that stop in the shared loader (load_mesh, the same code for every command) run
on one command each, in rotation; a directory given as input runs on all seven and the degenerate
meshes, which get past the loader, on all but info. glTF/GLB cases are included: load_mesh dispatches
``.glb`` (meshmark.io.gltf). ``test_valid_input_is_accepted`` runs the same commands on the valid sphere:
they succeed there, so a bad-input case is refused for its bad input, not because the mesh is small.

Time: about 150 subprocesses of 0.3–1 s each (numpy/scipy imports) take over a minute one by one; they
run a few at a time (MESHMARK_TEST_JOBS, default up to 3) ahead of the tests that check them (fixture
``outcomes``), each still in its own directory and its own subprocess.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import struct
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pytest

P16 = "0123456789abcdef"  # a valid 64-bit payload
#: embed options with which the small test sphere really embeds (about 1 s): so that a case that
#: gets past the checks does write an output, which the snapshot then sees
EMBED_OK = ("--payload", "abcdef", "--bits", "24", "--method", "global")
#: and the read side of the same (the default 64 bits need more vertices than the sphere has)
READ_OK = ("--bits", "24", "--method", "global")
MESH_COMMANDS = ("info", "salient", "regions", "extract", "detect", "embed", "attack")


# --- meshes and file writers -----------------------------------------------------------------


@cache
def _sphere() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3)  # 642 vertices, 1280 faces
    V = np.asarray(m.vertices, dtype=np.float64)
    # bumps: on a perfect sphere every vertex norm is the same and no histogram mark fits
    V *= (1.0 + 0.15 * np.sin(3 * V[:, 0]) * np.cos(2 * V[:, 1]))[:, None]
    return V, np.asarray(m.faces, dtype=np.int64)


def _sphere_copy():
    V, F = _sphere()
    return V.copy(), F.copy()


def _num(x) -> str:
    return repr(float(x))  # 'nan' / 'inf' for the non-finite ones


def _ply_ascii(V, F, nv=None, nf=None) -> bytes:
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    head = (f"ply\nformat ascii 1.0\nelement vertex {nv}\nproperty double x\nproperty double y\n"
            f"property double z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{_num(x)} {_num(y)} {_num(z)}\n" for x, y, z in V)
    body += "".join("3 " + " ".join(str(int(i)) for i in f) + "\n" for f in F)
    return (head + body).encode("ascii")


def _ply_binary(V, F, nv=None, nf=None) -> bytes:
    """Little-endian binary PLY written by hand, so that its header can lie about the counts."""
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {nv}\nproperty double x\n"
            f"property double y\nproperty double z\nelement face {nf}\n"
            f"property list uchar int vertex_indices\nend_header\n").encode("ascii")
    rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = F
    return head + np.asarray(V, dtype="<f8").tobytes() + rec.tobytes()


def _obj(V, F, *, one_based_faces=None) -> bytes:
    lines = [f"v {_num(x)} {_num(y)} {_num(z)}" for x, y, z in V]
    faces = (np.asarray(F) + 1) if one_based_faces is None else one_based_faces
    lines += ["f " + " ".join(str(int(i)) for i in f) for f in faces]
    return ("\n".join(lines) + "\n").encode("ascii")


def _off(V, F, nv=None, nf=None) -> bytes:
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    lines = ["OFF", f"{nv} {nf} 0"] + [f"{_num(x)} {_num(y)} {_num(z)}" for x, y, z in V]
    lines += ["3 " + " ".join(str(int(i)) for i in f) for f in F]
    return ("\n".join(lines) + "\n").encode("ascii")


def _stl_ascii(V, F) -> bytes:
    out = ["solid test"]
    for f in F:
        out.append("  facet normal 0 0 0\n    outer loop")
        out += [f"      vertex {_num(x)} {_num(y)} {_num(z)}" for x, y, z in V[f]]
        out.append("    endloop\n  endfacet")
    out.append("endsolid test")
    return ("\n".join(out) + "\n").encode("ascii")


def _stl_binary(V, F) -> bytes:
    rec = np.zeros(len(F), dtype=[("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    with np.errstate(invalid="ignore", over="ignore"):
        rec["v"] = np.asarray(V, dtype=np.float64)[np.asarray(F)]
    return b"binary stl written by the bad-input tests".ljust(80, b" ") + struct.pack("<I", len(F)) \
        + rec.tobytes()


def _glb(V, F) -> bytes:
    """A minimal GLB (one mesh, float32 positions, uint32 indices), written by hand so that the
    positions may be NaN and the indices out of range."""
    pos = np.asarray(V, dtype="<f4").tobytes()
    idx = np.asarray(F, dtype=np.int64).astype("<u4").tobytes()
    with np.errstate(invalid="ignore"):
        lo, hi = np.nanmin(V, axis=0), np.nanmax(V, axis=0)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(V), "type": "VEC3",
                          "min": [float(x) for x in lo], "max": [float(x) for x in hi]},
                         {"bufferView": 1, "componentType": 5125, "count": 3 * len(F),
                          "type": "SCALAR"}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                           {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}],
           "buffers": [{"byteLength": len(pos) + len(idx)}]}
    js = json.dumps(doc).encode("utf-8")
    js += b" " * (-len(js) % 4)
    binc = pos + idx
    binc += b"\0" * (-len(binc) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(binc), b"BIN\0") + binc
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _good_ply(tmp: Path, name: str = "good.ply") -> Path:
    """A valid binary PLY of the sphere, written by meshmark itself."""
    from meshmark.mesh import mesh_from_arrays, save_mesh

    V, F = _sphere()
    p = tmp / name
    save_mesh(mesh_from_arrays(V, F), p)
    return p


def _garbage(n: int = 3000, seed: int = 7) -> bytes:
    return np.random.default_rng(seed).integers(0, 256, size=n, dtype=np.uint8).tobytes()


def _half(data: bytes) -> bytes:
    return data[: len(data) // 2]


# --- bad mesh files --------------------------------------------------------------------------
# each: name -> (file name, bytes maker or special, commands to run it on)


def _nan_at(V, value):
    V = V.copy()
    V[5, 1] = value
    return V


def _collinear():
    V, F = _sphere_copy()
    t = np.linspace(0.0, 1.0, len(V))
    return np.stack([t, 2 * t, -t], axis=1), F  # every vertex on one line: every face has zero area


def _identical():
    V, F = _sphere_copy()
    return np.tile([[0.25, -1.0, 3.0]], (len(V), 1)), F  # every vertex at the same point


def _repeated_index():
    V, F = _sphere_copy()
    F[:, 2] = F[:, 1]  # every face names one vertex twice (zero area, no proper triangle)
    return V, F


def _with_face(F, face):
    F = F.copy()
    F[3] = face
    return F


def _file_cases() -> dict[str, tuple[str, Callable[[], bytes]]]:
    V, F = _sphere()
    big = 2**40
    return {
        # empty
        "empty-ply": ("m.ply", lambda: b""),
        "blank-obj": ("m.obj", lambda: b"\n  \n\t\n"),
        "empty-glb": ("m.glb", lambda: b""),
        # truncated: a valid file cut in half
        "truncated-ply-binary": ("m.ply", lambda: _half(_ply_binary(V, F))),
        "truncated-ply-ascii": ("m.ply", lambda: _half(_ply_ascii(V, F))),
        "truncated-obj": ("m.obj", lambda: _half(_obj(V, F))),
        "truncated-off": ("m.off", lambda: _half(_off(V, F))),
        "truncated-stl-binary": ("m.stl", lambda: _half(_stl_binary(V, F))),
        "truncated-stl-ascii": ("m.stl", lambda: _half(_stl_ascii(V, F))),
        "truncated-glb": ("m.glb", lambda: _half(_glb(V, F))),
        # garbage bytes with each suffix
        "garbage-ply": ("m.ply", lambda: _garbage()),
        "garbage-obj": ("m.obj", lambda: _garbage(seed=8)),
        "garbage-stl": ("m.stl", lambda: _garbage(seed=10)),
        "garbage-glb": ("m.glb", lambda: _garbage(seed=11)),
        # one format under another format's suffix
        "stl-binary-as-ply": ("m.ply", lambda: _stl_binary(V, F)),
        "ply-binary-as-obj": ("m.obj", lambda: _ply_binary(V, F)),
        "obj-as-off": ("m.off", lambda: _obj(V, F)),
        "off-as-stl": ("m.stl", lambda: _off(V, F)),
        "ply-binary-as-glb": ("m.glb", lambda: _ply_binary(V, F)),
        "glb-as-ply": ("m.ply", lambda: _glb(V, F)),
        # NaN / inf coordinates
        "nan-ply-ascii": ("m.ply", lambda: _ply_ascii(_nan_at(V, np.nan), F)),
        "nan-ply-binary": ("m.ply", lambda: _ply_binary(_nan_at(V, np.nan), F)),
        "nan-obj": ("m.obj", lambda: _obj(_nan_at(V, np.nan), F)),
        "inf-off": ("m.off", lambda: _off(_nan_at(V, np.inf), F)),
        "inf-stl-binary": ("m.stl", lambda: _stl_binary(_nan_at(V, np.inf), F)),
        "nan-glb": ("m.glb", lambda: _glb(_nan_at(V, np.nan), F)),
        # negative, out-of-range and huge face indices
        "negative-index-ply-binary": ("m.ply", lambda: _ply_binary(V, _with_face(F, [0, -5, 2]))),
        "negative-index-off": ("m.off", lambda: _off(V, _with_face(F, [0, 1, -1]))),
        "negative-index-obj-beyond-start": (
            "m.obj", lambda: _obj(V, F, one_based_faces=_with_face(F + 1, [1, 2, -1000]))),
        "out-of-range-index-obj": ("m.obj", lambda: _obj(V, _with_face(F, [0, 1, 9999]))),
        "out-of-range-index-glb": ("m.glb", lambda: _glb(V, _with_face(F, [0, 1, len(V)]))),
        "huge-index-off": ("m.off", lambda: _off(V, _with_face(F, [0, 1, big]))),
        "huge-index-ply-ascii": ("m.ply", lambda: _ply_ascii(V, _with_face(F, [big, 1, 2]))),
        # (a GLB index is at most uint32: 2**32 - 1 stands in for 2**40 there)
        "huge-index-glb": ("m.glb", lambda: _glb(V, _with_face(F, [0, 2**32 - 1, 2]))),
        # headers whose counts lie
        "ply-ascii-declares-more-vertices": ("m.ply", lambda: _ply_ascii(V, F, nv=len(V) + 10)),
        "ply-ascii-declares-fewer-vertices": ("m.ply", lambda: _ply_ascii(V, F, nv=len(V) - 10)),
        "ply-binary-declares-more-vertices": ("m.ply", lambda: _ply_binary(V, F, nv=len(V) + 10)),
        "ply-binary-declares-fewer-faces": ("m.ply", lambda: _ply_binary(V, F, nf=len(F) - 10)),
        "off-declares-more-vertices": ("m.off", lambda: _off(V, F, nv=len(V) + 10)),
        "off-declares-fewer-vertices": ("m.off", lambda: _off(V, F, nv=len(V) - 10)),
        # zero faces
        "zero-faces-ply": ("m.ply", lambda: _ply_ascii(V, F[:0])),
        "zero-faces-obj": ("m.obj", lambda: _obj(V, F[:0])),
        "zero-faces-stl-binary": ("m.stl", lambda: _stl_binary(V, F[:0])),
        # degenerate (zero-area) meshes: they get past the loader
        "collinear-vertices": ("m.ply", lambda: _ply_binary(*_collinear())),
        "identical-vertices": ("m.ply", lambda: _ply_binary(*_identical())),
        "repeated-index-faces": ("m.off", lambda: _off(*_repeated_index())),
        # not a mesh file name
        "unknown-suffix": ("m.txt", lambda: _ply_binary(V, F)),
    }


#: the commands a file case runs on, when not just one in rotation: a directory given as input on
#: all seven; degenerate meshes (they get past the loader) on all but ``info`` — describing them
#: (degenerate faces, zero area) is info's job, so they are not bad input there
_COMMANDS_FOR = {
    "directory": MESH_COMMANDS,
    "collinear-vertices": tuple(c for c in MESH_COMMANDS if c != "info"),
    "identical-vertices": tuple(c for c in MESH_COMMANDS if c != "info"),
    "repeated-index-faces": ("salient", "extract", "attack"),
}
#: cases that also leave a pre-existing output (out.ply, r.html) that must stay untouched
_EXISTING = {"garbage-ply", "truncated-obj", "nan-obj", "collinear-vertices", "identical-vertices",
             "off-declares-fewer-vertices", "ply-binary-declares-fewer-faces", "glb-as-ply"}


def _mesh_command(cmd: str, inp: Path, tmp: Path) -> list:
    out = tmp / "out.ply"
    return {
        "info": ["info", inp],
        "salient": ["salient", inp],
        "regions": ["regions", inp, "--out", out],
        "extract": ["extract", inp, "--key", "k", *READ_OK],
        "detect": ["detect", inp, "--payload", "abcdef", "--key", "k", *READ_OK, "--report", tmp / "r.html"],
        "embed": ["embed", inp, out, *EMBED_OK],
        "attack": ["attack", inp, out, "--noise", "1"],
    }[cmd]


def _file_case(name: str, cmd: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        if name == "directory":
            inp = tmp / "dir.ply"
            inp.mkdir()
        elif name == "missing":
            inp = tmp / "missing.ply"
        else:
            fname, make = _file_cases()[name]
            inp = tmp / fname
            inp.write_bytes(make())
        if name in _EXISTING:
            (tmp / "out.ply").write_bytes(b"precious existing output\n")
            (tmp / "r.html").write_bytes(b"<p>precious existing report</p>\n")
        return _mesh_command(cmd, inp, tmp)

    return build


# --- bad outputs (valid input) ---------------------------------------------------------------


def _out_case(cmd: str, kind: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        good = _good_ply(tmp)
        if kind == "missing-dir":
            out = tmp / "no-such-dir" / "out.ply"
        elif kind == "is-dir":
            out = tmp / "out.ply"
            out.mkdir()
        elif kind == "is-input":
            out = good
        elif kind == "symlink-to-input":
            out = tmp / "link.ply"
            out.symlink_to(good)
        elif kind == "hardlink-to-input":
            out = tmp / "hard.ply"
            os.link(good, out)
        elif kind == "unwritable-dir":
            d = tmp / "locked"
            d.mkdir()
            d.chmod(0o500)
            out = d / "out.ply"
        else:  # pragma: no cover
            raise AssertionError(kind)
        if cmd == "detect-report":
            report = out.with_suffix(".html") if kind in ("missing-dir", "unwritable-dir") else out
            if kind == "is-dir":
                report = tmp / "out.ply"
            return ["detect", good, "--payload", "abcdef", "--key", "k", *READ_OK, "--report", report]
        if cmd == "regions":
            return ["regions", good, "--out", out]
        if cmd == "embed":
            return ["embed", good, out, *EMBED_OK]
        return ["attack", good, out, "--noise", "1"]

    return build


_OUT_KINDS = {
    "embed": ("missing-dir", "is-dir", "is-input", "symlink-to-input", "unwritable-dir"),
    "attack": ("missing-dir", "is-dir", "is-input", "hardlink-to-input", "unwritable-dir"),
    "regions": ("missing-dir", "is-input", "unwritable-dir"),
    "detect-report": ("missing-dir", "is-dir", "is-input"),
}


def _attack_simplify_onto_input(tmp: Path) -> list:
    good = _good_ply(tmp)
    return ["attack", good, good, "--simplify", "10"]  # an attack that rebuilds the mesh


def _attack_crop_onto_input(tmp: Path) -> list:
    good = _good_ply(tmp)
    return ["attack", good, good, "--crop", "10"]


def _embed_report(where: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        good = _good_ply(tmp)
        (tmp / "rep.json").mkdir()
        report = {"missing-dir": tmp / "no-such-dir" / "r.json", "is-dir": tmp / "rep.json",
                  "is-input": good, "is-output": tmp / "out.ply"}[where]
        return ["embed", good, tmp / "out.ply", *EMBED_OK, "--report", report]

    return build


# --- bad option values (valid input) ---------------------------------------------------------


def _opt_case(cmd: str, *args) -> Callable[[Path], list]:
    """``cmd`` on the valid sphere with extra options; "OUT" / "EXISTING" in args are replaced."""

    def build(tmp: Path) -> list:
        good = _good_ply(tmp)
        existing = tmp / "existing.ply"
        existing.write_bytes(b"precious existing output\n")
        extra = [existing if a == "EXISTING" else a for a in args]
        out = tmp / "out.ply"
        if cmd == "embed":
            return ["embed", good, out, *extra]
        if cmd == "embed-existing":
            return ["embed", good, existing, *extra]
        if cmd == "attack":
            return ["attack", good, out, *extra]
        if cmd == "attack-existing":
            return ["attack", good, existing, *extra]
        if cmd in ("extract", "detect", "salient", "info"):
            return [cmd, good, *extra]
        if cmd == "regions":
            return ["regions", good, "--out", out, *extra]
        if cmd == "batch":
            src = tmp / "src"
            src.mkdir()
            good.rename(src / good.name)
            return ["batch", "embed", src, "--out", tmp / "batch-out", "--payload", P16, *extra]
        if cmd == "bench":
            return ["bench", good, "--out", tmp / "bench-out", "--quick", "--quiet", *extra]
        raise AssertionError(cmd)  # pragma: no cover

    return build


def _embed_opts(**over) -> list:
    o = {"--payload": "abcdef", "--bits": "24", "--method": "global"}
    o.update(over)
    out = []
    for k, v in o.items():
        if v is not None:
            out += [k, v]
    return out


_OPTION_CASES: dict[str, Callable[[Path], list]] = {
    # --bits
    "embed--bits-0": _opt_case("embed", *_embed_opts(**{"--bits": "0"})),
    "embed--bits-2**40": _opt_case("embed", *_embed_opts(**{"--bits": str(2**40)})),
    "embed--bits-non-numeric": _opt_case("embed", *_embed_opts(**{"--bits": "eight"})),
    "extract--bits-inf": _opt_case("extract", "--bits", "inf"),
    "detect--bits-negative": _opt_case("detect", "--payload", P16, "--bits", "-64"),
    # --max-distortion (a percentage, or none)
    "embed--max-distortion-0": _opt_case("embed", *_embed_opts(), "--max-distortion", "0"),
    "embed--max-distortion-negative": _opt_case("embed", *_embed_opts(), "--max-distortion", "-1"),
    "embed--max-distortion-nan": _opt_case("embed", *_embed_opts(), "--max-distortion", "nan"),
    "embed--max-distortion-100": _opt_case("embed", *_embed_opts(), "--max-distortion", "100%"),
    "embed--max-distortion-text": _opt_case("embed", *_embed_opts(), "--max-distortion", "low"),
    # a bound no mark fits in: refused after the work, nothing written
    "embed--max-distortion-too-small": _opt_case("embed", *_embed_opts(), "--max-distortion",
                                                 "0.0001"),
    # --max-rms (a percentage, or none)
    "embed--max-rms-text": _opt_case("embed", *_embed_opts(), "--max-rms", "low"),
    "embed--max-rms-nan": _opt_case("embed", *_embed_opts(), "--max-rms", "nan"),
    "embed--max-rms-negative": _opt_case("embed", *_embed_opts(), "--max-rms", "-0.01"),
    "embed--max-rms-too-small": _opt_case("embed", *_embed_opts(), "--max-rms", "0.000001"),
    # --tangent-cost (in (0, 1])
    "embed--tangent-cost-0": _opt_case("embed", *_embed_opts(), "--tangent-cost", "0"),
    "embed--tangent-cost-above-1": _opt_case("embed", *_embed_opts(), "--tangent-cost", "1.5"),
    "embed--tangent-cost-nan": _opt_case("embed", *_embed_opts(), "--tangent-cost", "nan"),
    "embed--tangent-cost-text": _opt_case("embed", *_embed_opts(), "--tangent-cost", "low"),
    # --strength
    "embed--strength-0": _opt_case("embed", *_embed_opts(), "--strength", "0"),
    "embed--strength-out-of-range": _opt_case("embed", *_embed_opts(), "--strength", "0.5"),
    "embed--strength-inf": _opt_case("embed", *_embed_opts(), "--strength", "inf"),
    "embed--strength-non-numeric": _opt_case("embed", *_embed_opts(), "--strength", "strong"),
    "embed-existing--strength-nan": _opt_case("embed-existing", *_embed_opts(), "--strength", "nan"),
    "extract--regions-0": _opt_case("extract", "--regions", "0"),
    # payloads
    "embed-payload-too-long": _opt_case("embed", *_embed_opts(**{"--payload": "abc"})),
    "embed-existing-payload-non-hex": _opt_case("embed-existing", *_embed_opts(**{"--payload": "0xg1"})),
    "embed-message-too-long": _opt_case(
        "embed", *_embed_opts(**{"--payload": None}), "--message", "far too long"),
    "detect-payload-wrong-length": _opt_case("detect", "--payload", P16[:-1]),
    "detect-payload-non-hex": _opt_case("detect", "--payload", "g" + P16[1:]),
    "detect-payload-for-other-bit-count": _opt_case("detect", "--payload", P16, "--bits", "32"),
    # attack: --noise
    "attack--noise-negative": _opt_case("attack", "--noise", "-1"),
    "attack--noise-non-numeric": _opt_case("attack", "--noise", "loud"),
    "attack-existing--noise-nan": _opt_case("attack-existing", "--noise", "nan"),
    # --smooth and --step
    "attack--smooth-negative": _opt_case("attack", "--smooth", "-1"),
    "attack--smooth-fractional": _opt_case("attack", "--smooth", "1.5"),
    "attack--step-out-of-range": _opt_case("attack", "--smooth", "2", "--step", "1.5"),
    "attack--step-nan": _opt_case("attack", "--smooth", "2", "--step", "nan"),
    "attack--step-non-numeric": _opt_case("attack", "--smooth", "2", "--step", "small"),
    # --quantize
    "attack--quantize-0": _opt_case("attack", "--quantize", "0"),
    "attack--quantize-2**40": _opt_case("attack", "--quantize", str(2**40)),
    "attack--quantize-non-numeric": _opt_case("attack", "--quantize", "8bits"),
    # --simplify
    "attack--simplify-100": _opt_case("attack", "--simplify", "100"),
    "attack--simplify-leaves-too-few-faces": _opt_case("attack", "--simplify", "99.99"),
    "attack-existing--simplify-nan": _opt_case("attack-existing", "--simplify", "nan"),
    "attack--simplify-non-numeric": _opt_case("attack", "--simplify", "half"),
    # --crop and --crop-ball
    "attack--crop-100": _opt_case("attack", "--crop", "100"),
    "attack--crop-nan": _opt_case("attack", "--crop", "nan"),
    "attack--crop-non-numeric": _opt_case("attack", "--crop", "some"),
    "attack--crop-ball-0": _opt_case("attack", "--crop-ball", "0"),
    "attack--crop-ball-inf": _opt_case("attack", "--crop-ball", "inf"),
    "attack--crop-ball-non-numeric": _opt_case("attack", "--crop-ball", "most"),
    # --taubin, --cluster, --flip-edges
    "attack--taubin-negative": _opt_case("attack", "--taubin", "-1"),
    "attack--taubin-too-many": _opt_case("attack", "--taubin", "100001"),
    "attack--taubin-non-numeric": _opt_case("attack", "--taubin", "few"),
    "attack--cluster-0": _opt_case("attack", "--cluster", "0"),
    "attack-existing--cluster-collapses-every-face": _opt_case("attack-existing", "--cluster", "1"),
    "attack--cluster-non-numeric": _opt_case("attack", "--cluster", "fine"),
    "attack--flip-edges-150": _opt_case("attack", "--flip-edges", "150"),
    "attack-existing--flip-edges-nan": _opt_case("attack-existing", "--flip-edges", "nan"),
    "attack--flip-edges-non-numeric": _opt_case("attack", "--flip-edges", "some"),
    # --seed
    "attack--seed-negative": _opt_case("attack", "--noise", "1", "--seed", "-1"),
    "attack--seed-non-numeric": _opt_case("attack", "--noise", "1", "--seed", "abc"),
    # batch --workers
    "batch--workers-0": _opt_case("batch", "--workers", "0"),
    "batch--workers-non-numeric": _opt_case("batch", "--workers", "many"),
    # salient's own numbers
    "salient--n-points-negative": _opt_case("salient", "--n-points", "-1"),
    "salient--t-nan": _opt_case("salient", "--t", "nan"),
    "salient--k-0": _opt_case("salient", "--k", "0"),
    # bench (checked before any work) and embed --min-distance with a registry
    "bench--strength-nan": _opt_case("bench", "--strength", "nan"),
    "embed--min-distance-negative": _opt_case(
        "embed", *_embed_opts(**{"--payload": None}), "--recipient", "bob", "--registry", "reg.db",
        "--min-distance", "-1"),
}


# --- registry, trace, batch, demo, bench: bad files and paths --------------------------------


def _registry_file(kind: str, tmp: Path) -> Path:
    p = tmp / "reg.db"
    if kind == "missing":
        pass
    elif kind == "garbage":
        p.write_bytes(_garbage(seed=21))
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "valid":
        from meshmark.registry import Registry

        Registry(p).close()
        for side in tmp.glob("reg.db-*"):  # WAL side files: checkpointed on close
            side.unlink()
    else:  # pragma: no cover
        raise AssertionError(kind)
    return p


def _trace_case(kind: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        good = _good_ply(tmp)
        return ["trace", good, "--registry", _registry_file(kind, tmp)]

    return build


def _registry_case(kind: str, *args) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        reg = _registry_file(kind, tmp)
        return ["registry", reg, *[reg if a == "REG" else (tmp / a[4:] if a.startswith("TMP/") else a)
                                   for a in args]]

    return build


def _batch_source(kind: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        if kind == "missing":
            src = tmp / "no-such-dir"
        elif kind == "garbage-manifest":
            src = tmp / "tasks.csv"
            src.write_bytes(_garbage(seed=31))
        else:  # pragma: no cover
            raise AssertionError(kind)
        return ["batch", "embed", src, "--out", tmp / "batch-out", "--payload", P16]

    return build


def _demo_out_is_file(tmp: Path) -> list:
    f = tmp / "demo-out"
    f.write_bytes(b"a file, not a directory\n")
    return ["demo", "--out", f, "--quiet"]


def _bench_garbage_mesh(tmp: Path) -> list:
    g = tmp / "garbage.ply"
    g.write_bytes(_garbage(seed=41))
    return ["bench", g, "--out", tmp / "bench-out", "--quick", "--quiet", "--methods", "global"]


_MISC_CASES: dict[str, Callable[[Path], list]] = {
    "trace-registry-missing": _trace_case("missing"),
    "trace-registry-garbage": _trace_case("garbage"),
    "trace-registry-empty-file": _trace_case("empty"),
    "registry-list-empty-file": _registry_case("empty", "list"),
    "registry-show-without-id": _registry_case("valid", "show"),
    "registry-show-id-non-numeric": _registry_case("valid", "show", "first"),
    "registry-export-out-missing-dir": _registry_case("valid", "export", "--out", "TMP/no-such-dir/x.csv"),
    "batch-source-missing": _batch_source("missing"),
    "batch-manifest-garbage": _batch_source("garbage-manifest"),
    "demo-out-is-a-file": _demo_out_is_file,
    "bench-mesh-garbage": _bench_garbage_mesh,
    "attack-simplify-onto-input": _attack_simplify_onto_input,
    "attack-crop-onto-input": _attack_crop_onto_input,
    "embed-report-in-missing-dir": _embed_report("missing-dir"),
    "embed-report-is-a-directory": _embed_report("is-dir"),
    "embed-report-is-the-input": _embed_report("is-input"),
    "embed-report-is-the-output": _embed_report("is-output"),
}


# --- the corpus ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Path], list]  # makes the files under tmp_path; returns argv after "meshmark"


def _corpus() -> list[Case]:
    """The bad-input cases, each with its own test id.

    File cases that stop in the shared loader run on one mesh command each, in rotation (every
    command gets its share; info and attack, the fastest to start, the larger one); the others on
    the commands _COMMANDS_FOR names."""
    cases = []
    names = [*_file_cases(), "directory", "missing"]
    k = 0
    heavy = [c for c in MESH_COMMANDS if c not in ("info", "attack")]
    for name in names:
        cmds = _COMMANDS_FOR.get(name)
        if cmds is None:  # info, attack, then one of the five slower-starting commands, in turn
            cmds = (("info", "attack", heavy[(k // 3) % len(heavy)])[k % 3],)
            k += 1
        cases += [Case(f"{name}/{cmd}", _file_case(name, cmd)) for cmd in cmds]
    for cmd, kinds in _OUT_KINDS.items():
        cases += [Case(f"{cmd}-output-{kind}", _out_case(cmd, kind)) for kind in kinds]
    cases += [Case(i, b) for i, b in _OPTION_CASES.items()]
    cases += [Case(i, b) for i, b in _MISC_CASES.items()]
    return cases


CASES = _corpus()


# --- running and checking --------------------------------------------------------------------


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under root: file content hash, symlink target, or directory mode."""
    snap = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        snap[str(d.relative_to(root)) + "/"] = f"dir {stat.S_IMODE(d.stat().st_mode):o}"
        for name in dirnames + filenames:
            p = d / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                snap[rel] = f"symlink -> {os.readlink(p)}"
            elif p.is_file():
                snap[rel] = "sha256 " + hashlib.sha256(p.read_bytes()).hexdigest()
    return snap


_SETPRIV = ("setpriv", "--bounding-set=-dac_override,-dac_read_search", "--")


def _refusing_prefix(d: Path) -> tuple[str, ...] | None:
    """A command prefix under which creating a file in ``d`` (mode 0o500) is really refused.

    A normal user is refused outright (no prefix). Root ignores the mode (CAP_DAC_OVERRIDE), so
    chmod alone tests nothing: then the command runs under ``setpriv`` without that capability, if
    that makes the write fail; otherwise (no setpriv, no right to drop capabilities) None: skip.
    """
    probe = ("-c", "import os, sys; open(os.path.join(sys.argv[1], '.probe'), 'w').close()", str(d))
    for prefix in ((), _SETPRIV):
        if prefix and shutil.which(prefix[0]) is None:
            continue
        r = subprocess.run([*prefix, sys.executable, *probe], capture_output=True, timeout=60)
        if r.returncode != 0:
            if not prefix or b"PermissionError" in r.stderr:
                return prefix
            continue  # setpriv itself failed
        (d / ".probe").unlink(missing_ok=True)  # the write went through: not refused
    return None


def _run(argv: list, cwd: Path, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.run([*prefix, sys.executable, "-m", "meshmark.cli", *map(str, argv)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=300)


@dataclass(frozen=True)
class Outcome:
    cmdline: str
    returncode: int
    stderr: str
    before: dict
    after: dict
    skip: str | None = None


def _execute(case: Case, tmp: Path) -> Outcome:
    """Build the case's files under ``tmp``, run it in a subprocess, snapshot ``tmp`` around it."""
    argv = case.build(tmp)
    cmdline = " ".join(["meshmark", *(str(a).replace(str(tmp), "$TMP") for a in argv)])
    locked = tmp / "locked"
    prefix: tuple[str, ...] = ()
    try:
        if locked.is_dir():
            found = _refusing_prefix(locked)
            if found is None:  # root, and no way to drop CAP_DAC_OVERRIDE: chmod 0o500 has no effect
                return Outcome(cmdline, -1, "", {}, {}, skip=(
                    "running as root without a way to drop CAP_DAC_OVERRIDE: a 0o500 directory is "
                    "writable, so the unwritable-output case would test nothing"))
            prefix = found
        before = _snapshot(tmp)
        res = _run(argv, tmp, prefix)
        after = _snapshot(tmp)
    finally:
        if locked.is_dir():
            locked.chmod(0o700)
    return Outcome(cmdline, res.returncode, res.stderr, before, after)


#: subprocesses run this many at a time, ahead of the tests that check them (serially the ~250
#: subprocesses take about two minutes); MESHMARK_TEST_JOBS=1 runs them one by one
_JOBS = int(os.environ.get("MESHMARK_TEST_JOBS", min(3, os.cpu_count() or 1)))


@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory):
    """Futures of the Outcome of every case selected in this session, keyed by case id.

    Each case still gets a fresh directory of its own (like ``tmp_path``), its own subprocess and
    its own test id; only the waiting overlaps. Cases are submitted in test order, so each test
    waits for its own subprocess alone.
    """
    wanted = []
    for item in request.session.items:
        case = getattr(item, "callspec", None) and item.callspec.params.get("case")
        if isinstance(case, Case) and item.module is request.module:
            wanted.append(case)
    pool = ThreadPoolExecutor(max_workers=max(1, _JOBS))
    futures = {}
    try:
        for case in wanted:
            tmp = tmp_path_factory.mktemp(re.sub(r"[^A-Za-z0-9_.-]+", "_", case.id)[:48])
            futures[case.id] = pool.submit(_execute, case, tmp)
        yield futures
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _outcome(outcomes, case: Case) -> Outcome:
    out = outcomes[case.id].result()
    if out.skip:
        pytest.skip(out.skip)
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, outcomes) -> None:
    res = _outcome(outcomes, case)
    problems = []
    if res.returncode != 2:
        problems.append(f"exit status {res.returncode}, expected 2")
    lines = res.stderr.splitlines()
    if len(lines) != 1 or not lines[0].startswith("meshmark: error: "):
        problems.append(f"stderr has {len(lines)} lines, expected one 'meshmark: error: …' line")
    if "Traceback" in res.stderr:
        problems.append("a traceback on stderr")
    if "Warning" in res.stderr:
        problems.append("a Python warning on stderr")
    for path in sorted(set(res.before) | set(res.after)):
        if path not in res.after:
            problems.append(f"{path} was removed")
        elif path not in res.before:
            problems.append(f"{path} was created")
        elif res.before[path] != res.after[path]:
            problems.append(f"{path} was changed ({res.before[path][:20]} -> {res.after[path][:20]})")
    stderr = res.stderr if len(res.stderr) < 3000 else res.stderr[:1500] + "\n…\n" + res.stderr[-1500:]
    assert not problems, f"{res.cmdline}\n  " + "\n  ".join(problems) + "\n--- stderr ---\n" + stderr


# --- controls: the same commands on the valid sphere succeed ---------------------------------
# (so that a bad-input case fails because of its bad input, not because the command cannot work
# on the test mesh at all)


def _control(cmd: str) -> Callable[[Path], list]:
    def build(tmp: Path) -> list:
        return _mesh_command(cmd, _good_ply(tmp), tmp)

    return build


CONTROLS = [Case(f"control/{cmd}", _control(cmd)) for cmd in MESH_COMMANDS if cmd not in ("info", "salient")]


@pytest.mark.parametrize("case", CONTROLS, ids=[c.id for c in CONTROLS])
def test_valid_input_is_accepted(case: Case, outcomes) -> None:
    res = _outcome(outcomes, case)
    ok = (0, 1) if case.id == "control/detect" else (0,)  # detect: 1 is "not detected"
    assert res.returncode in ok, f"{res.cmdline}: exit {res.returncode}\n{res.stderr}"
    assert "Traceback" not in res.stderr and "Warning" not in res.stderr, res.stderr
    assert "meshmark: error" not in res.stderr, res.stderr


# --- fuzzing the command line ------------------------------------------------------------------

_NASTY = ("nan", "-nan", "inf", "-inf", "-1", "0", "-0.0", "1e309", "99999999999999999999", "",
          " ", "abc", "0x10", "1,5", "%", "50%", "none", "--", "-", "\x00", "é", "0.5", "2", "64",
          "1e-300", "/", "/nonexistent/x.ply", "../../etc/passwd")


def _subcommands():
    from meshmark.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    # not fuzzed: --workers (spawns processes) and --scheduler (a plausible address waits for a
    # connection; its bad values have their own case below)
    skip = {"help", "workers", "scheduler"}
    return {name: [a for a in p._actions if a.option_strings and a.dest not in skip]
            for name, p in sub.choices.items() if name not in ("bench", "demo")}


@cache
def _fuzz_dir() -> Path:
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="meshmark-fuzz-"))
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    (d / "tet.ply").write_bytes(_ply_ascii(V, F))
    return d


def _fuzz_argv():
    from hypothesis import strategies as st

    commands = _subcommands()
    values = st.one_of(st.sampled_from(_NASTY), st.text(max_size=8),
                       st.floats(allow_nan=True, allow_infinity=True).map(repr),
                       st.integers(-(2**70), 2**70).map(str))

    @st.composite
    def argv(draw):
        cmd = draw(st.sampled_from(sorted(commands)))
        out = [cmd]
        if cmd in ("registry",):
            out += [draw(st.sampled_from(["reg.db", "tet.ply", "missing.db"])),
                    draw(st.sampled_from(["list", "show", "export", "drop"]))]
        elif cmd == "batch":
            out += [draw(st.sampled_from(["embed", "detect", "trace", "x"])), "."]
        else:
            out.append(draw(st.sampled_from(["tet.ply", "missing.ply", "."])))
            if cmd in ("embed", "attack", "regions"):
                out.append(draw(st.sampled_from(["out.ply", "tet.ply", "out.xyz", "sub/out.ply"])))
        # usually the required options with good values, so that the others get past parsing
        base = {"embed": ["--payload", P16], "detect": ["--payload", P16],
                "trace": ["--registry", "missing.db"], "batch": ["--out", "batch-out"],
                "attack": ["--noise", "0.1"]}.get(cmd, [])
        if draw(st.booleans()) or draw(st.booleans()):
            out += base
        for action in draw(st.lists(st.sampled_from(commands[cmd]), max_size=4, unique=True)):
            out.append(action.option_strings[-1])
            if action.nargs != 0:
                out.append(draw(values))
        return out

    return argv()


@pytest.mark.parametrize("address", ["nan", "tcp://host-without-port", "::::"])
def test_a_bad_scheduler_address_is_one_line(address, capsys):
    from meshmark.cli import main

    d = _fuzz_dir() / "one-mesh"
    d.mkdir(exist_ok=True)
    shutil.copy(_fuzz_dir() / "tet.ply", d / "tet.ply")
    rc = main(["batch", "embed", str(d), "--out", str(d.parent / "sched-out"),
               "--payload", P16, "--scheduler", address])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("meshmark: error: scheduler"), err


def test_a_scheduler_client_that_fails_oddly_is_one_line(capsys, monkeypatch):
    # distributed's IO loop failing to start in time (a loaded machine) raises a bare
    # AssertionError from Client(); that too is one line, not a traceback
    import distributed

    from meshmark.cli import main

    def broken(*args, **kwargs):
        raise AssertionError

    monkeypatch.setattr(distributed, "Client", broken)
    d = _fuzz_dir() / "one-mesh"
    d.mkdir(exist_ok=True)
    shutil.copy(_fuzz_dir() / "tet.ply", d / "tet.ply")
    rc = main(["batch", "embed", str(d), "--out", str(d.parent / "sched-out-2"),
               "--payload", P16, "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert err.startswith("meshmark: error: scheduler") and "AssertionError" in err, err


def test_fuzzed_command_lines_fail_in_one_line():
    """Random options and values on every command (a tiny valid mesh, missing files): the exit
    status is 0, 1 or 2, an error is one ``meshmark: error:`` line, nothing escapes as a traceback,
    and the input is never changed."""
    import contextlib
    import io

    from hypothesis import HealthCheck, given, settings

    from meshmark.cli import main

    d = _fuzz_dir()
    before = (d / "tet.ply").read_bytes()

    @settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow], deadline=None)
    @given(_fuzz_argv())
    def check(argv):
        err, out = io.StringIO(), io.StringIO()
        cwd = os.getcwd()
        os.chdir(d)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                rc = main(argv)
        finally:
            os.chdir(cwd)
        text = err.getvalue()
        assert rc in (0, 1, 2), (argv, rc, text)
        assert "Traceback" not in text and "Warning" not in text, (argv, text)
        if rc == 2:
            lines = [x for x in text.splitlines() if x.strip() and not x.startswith("meshmark: note:")]
            assert len(lines) == 1 and lines[0].startswith("meshmark: error: "), (argv, text)
        assert (d / "tet.ply").read_bytes() == before

    check()
