"""Wavefront OBJ: the loader and the generic writer.

Every line is kept (``vt``/``vn``/groups/``mtllib``/comments); per-vertex uv and normal are exposed when
every vertex has exactly one value through the faces (a UV seam keeps its lines, not an attribute).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from meshmark.io.core import Mesh, _fail, _finish, _float_tokens, _lines_of, _Source

# --- OBJ -------------------------------------------------------------------------------------


def _load_obj(path: Path, data: bytes) -> Mesh:
    lines = _lines_of(data)
    vtok, vline, vt, vn = [], [], [], []
    counts, cv, ct, cn = [], [], [], []
    for i, line in enumerate(lines):
        t = line.split("#", 1)[0].split()
        if not t:
            continue
        key = t[0]
        if key == "v":
            if len(t) < 4:
                raise _fail(path, f"line {i + 1}: vertex with fewer than 3 coordinates")
            vtok.append(t[1:])
            vline.append(i)
        elif key == "vt":
            vt.append(t[1:3] if len(t) >= 3 else (t[1:2] + ["0"]))
        elif key == "vn":
            vn.append(t[1:4])
        elif key == "f":
            nv, k = len(vline), 0
            for c in t[1:]:
                parts = c.split("/")
                try:
                    idx = [int(x) if x else 0 for x in parts[:3]] + [0, 0]
                except ValueError:
                    raise _fail(path, f"line {i + 1}: malformed face index {c[:20]!r}") from None
                iv, it, inn = idx[0], idx[1], idx[2]
                if iv == 0:
                    raise _fail(path, f"line {i + 1}: face index 0 (OBJ indices start at 1)")
                cv.append(iv - 1 if iv > 0 else nv + iv)  # negative = relative to vertices so far
                ct.append(it - 1 if it > 0 else (len(vt) + it if it < 0 else -1))
                cn.append(inn - 1 if inn > 0 else (len(vn) + inn if inn < 0 else -1))
                k += 1
            counts.append(k)
    if not vline:
        V = np.zeros((0, 3))
    else:
        V = _float_tokens([t[:3] for t in vtok], path, "OBJ vertex")
    n = len(V)
    attrs = {}
    if n and all(len(t) == 6 for t in vtok):  # 'v x y z r g b' (MeshLab et al.)
        attrs["color"] = _float_tokens([t[3:6] for t in vtok], path, "OBJ vertex colour")
    cv_a = np.array(cv, np.int64)
    for name, table, cidx, width in (("uv", vt, ct, 2), ("normal", vn, cn, 3)):
        per = _obj_per_vertex(table, np.array(cidx, np.int64), cv_a, n, width, path)
        if per is not None:
            attrs[name] = per

    def make(V0, cnt, fl):
        tok = np.tile(np.array([1, 2, 3], np.int64), (len(V0), 1))
        return _Source("obj", str(path), V0, cnt, fl, lines=tuple(lines),
                       loc=np.array(vline, np.int64), tok=tok)

    return _finish(path, "obj", V, counts, cv_a, attrs, make)


def _obj_per_vertex(table, cidx, cv, n, width, path):
    """Per-vertex uv/normal when every vertex has exactly one value through the faces, else None."""
    if not table or len(cidx) == 0 or (cidx < 0).any() or (cidx >= len(table)).any():
        return None
    if any(len(r) != width for r in table) or (cv < 0).any() or (cv >= n).any():
        return None
    tab = _float_tokens(table, path, "OBJ vt/vn")
    vals = tab[cidx]
    uniq, first = np.unique(cv, return_index=True)
    if len(uniq) != n:
        return None  # some vertex has no value
    per = vals[first]
    if not np.array_equal(vals, per[cv]):
        return None  # seams: a vertex has several values; the file keeps them (lines verbatim)
    return per


def _write_generic_obj(V, polys, col, nrm, uv) -> bytes:
    """OBJ with full-precision text (+ colours after ``v``, ``vt``, ``vn`` where the mesh has them)."""
    out = []
    for i, p in enumerate(V.tolist()):
        s = f"v {p[0]!r} {p[1]!r} {p[2]!r}"
        if col is not None:
            s += " " + " ".join(repr(x / 255.0) for x in col[i, :3].tolist())
        out.append(s)
    if uv is not None:
        out += [f"vt {a!r} {b!r}" for a, b in np.asarray(uv, float)[:, :2].tolist()]
    if nrm is not None:
        out += [f"vn {a!r} {b!r} {c!r}" for a, b, c in np.asarray(nrm, float).tolist()]

    def corner(i):
        j = i + 1
        if uv is not None and nrm is not None:
            return f"{j}/{j}/{j}"
        if uv is not None:
            return f"{j}/{j}"
        if nrm is not None:
            return f"{j}//{j}"
        return str(j)

    out += ["f " + " ".join(corner(i) for i in p.tolist()) for p in polys]
    return ("\n".join(out) + "\n").encode("ascii")
