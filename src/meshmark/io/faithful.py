"""The faithful writer of PLY, OBJ, OFF and STL: the loaded file with only changed coordinates rewritten.

Binary files get the bytes of changed coordinates patched (cast to the declared type), text files the
coordinate tokens of changed vertices; see :mod:`meshmark.io`.
"""

from __future__ import annotations

import re

import numpy as np

from meshmark.io.core import Mesh, _fail

_TOKEN = re.compile(r"\S+")


# --- saving ------------------------------------------------------------------------------------


def _changed(mesh: Mesh) -> np.ndarray:
    return np.flatnonzero(np.any(mesh.vertices != mesh.source.vertices, axis=1))


def _cast_coords(vals: np.ndarray, kind: str, path) -> np.ndarray:
    """New coordinates in the file's declared type (float32 for 'float', exact for integers)."""
    if kind[0] == "f":
        with np.errstate(over="ignore"):
            out = vals.astype(kind)
        if not np.all(np.isfinite(out)):
            raise _fail(path, f"new positions overflow the file's coordinate type {kind}")
        return out
    info = np.iinfo(kind)
    if not np.all(vals == np.round(vals)) or vals.min() < info.min or vals.max() > info.max:
        raise _fail(path, f"file stores integer coordinates ({kind}); new positions are not "
                          "representable")
    return vals.astype(kind)


def _fmt_num(x: float, kind: str) -> str:
    if kind == "f4":
        return str(np.float32(x))  # shortest text that reads back as the same float32
    if kind[0] in "iu":
        return str(int(x))
    return repr(float(x))  # shortest text that reads back as the same float64


def _splice(line: str, tokidx, texts) -> str:
    spans = [mt.span() for mt in _TOKEN.finditer(line)]
    out, last = [], 0
    for k, txt in sorted(zip(tokidx, texts, strict=True)):
        a, b = spans[k]
        out.append(line[last:a])
        out.append(txt)
        last = b
    out.append(line[last:])
    return "".join(out)


def _write_faithful(mesh: Mesh, path) -> bytes:
    src = mesh.source
    idx = _changed(mesh)
    kinds = src.coord_types
    if src.kind in ("ply-binary", "stl-binary"):
        buf = np.frombuffer(bytearray(src.raw), dtype=np.uint8)
        if src.kind == "ply-binary":
            bo = "<" if b"binary_little_endian" in src.header else ">"
            offs = src.loc[idx]
            vals = mesh.vertices[idx]
        else:
            bo = "<"
            sel = np.isin(src.corners, idx)  # facet corners of changed vertices
            rows = np.nonzero(sel)
            offs = src.loc[rows]
            vals = mesh.vertices[src.corners[rows]]
        for a in range(3):
            if len(offs) == 0:
                break
            dt = np.dtype(bo + kinds[a])
            v = _cast_coords(vals[:, a], kinds[a], path).astype(dt)
            pos = (offs[:, a] if src.kind == "ply-binary" else offs + 4 * a)
            buf[pos[:, None] + np.arange(dt.itemsize)] = v.view(np.uint8).reshape(-1, dt.itemsize)
        return buf.tobytes()
    lines = list(src.lines)
    if src.kind == "stl-ascii":
        f, c = np.nonzero(np.isin(src.corners, idx))
        for fi, ci in zip(f.tolist(), c.tolist(), strict=True):
            li = int(src.loc[fi, ci])
            p = mesh.vertices[src.corners[fi, ci]]
            lines[li] = _splice(lines[li], [1, 2, 3], [repr(float(x)) for x in p])
    else:
        kinds = kinds if src.kind == "ply-ascii" else ("f8",) * 3
        for i in idx.tolist():
            li = int(src.loc[i])
            p = mesh.vertices[i]
            if src.kind == "ply-ascii":
                for a in range(3):
                    _cast_coords(p[a : a + 1], kinds[a], path)
            texts = [_fmt_num(p[a], kinds[a]) for a in range(3)]
            lines[li] = _splice(lines[li], src.tok[i].tolist(), texts)
    return src.header + "".join(lines).encode("latin-1")
