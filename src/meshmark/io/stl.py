"""STL, ASCII and binary: the loader and the generic writer.

STL stores three corners per facet, which are merged by exact coordinate equality (first-appearance
order) to obtain connectivity, and written back per facet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from meshmark.io.core import Mesh, _fail, _finish, _float_tokens, _lines_of, _Source

# --- STL -------------------------------------------------------------------------------------

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _merge_corners(P: np.ndarray):
    """Merge facet corners (k,3) by exact coordinate equality; vertices in first-appearance order."""
    key = P + 0.0  # -0.0 == 0.0 as numbers: normalise so they merge
    o = np.lexsort((np.arange(len(P)), key[:, 2], key[:, 1], key[:, 0]))
    ks = key[o]
    new = np.ones(len(P), bool)
    new[1:] = np.any(ks[1:] != ks[:-1], axis=1)
    group = np.cumsum(new) - 1  # group id in sorted order
    first = o[new]  # first corner (in file order) of each group, thanks to the arange tie-break
    inv = np.empty(len(P), np.int64)
    inv[o] = group
    order = np.argsort(first, kind="stable")  # groups in first-appearance order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return P[first[order]], rank[inv]


def _load_stl(path: Path, data: bytes) -> Mesh:
    nfac = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    is_binary = nfac >= 0 and len(data) >= 84 + 50 * nfac
    if is_binary and data.lstrip()[:5].lower() == b"solid" and len(data) != 84 + 50 * nfac:
        is_binary = False  # ascii file whose bytes 80..84 happen to look like a small count
    if is_binary:
        rec = np.frombuffer(data, dtype=_STL_DTYPE, count=nfac, offset=84)
        with np.errstate(invalid="ignore"):  # NaN corners are reported just below
            P = rec["v"].reshape(-1, 3).astype(np.float64)
        loc = 84 + 50 * np.arange(nfac, dtype=np.int64)[:, None] + 12 + 12 * np.arange(3)
        kind, lines = "stl-binary", None
    elif data.lstrip()[:5].lower() == b"solid":
        lines = _lines_of(data)
        pts, cl, nvert_in_facet = [], [], None
        for i, line in enumerate(lines):
            t = line.split()
            if not t:
                continue
            key = t[0].lower()
            if key == "facet":
                nvert_in_facet = 0
            elif key == "vertex":
                if len(t) != 4 or nvert_in_facet is None:
                    raise _fail(path, f"line {i + 1}: malformed STL vertex line")
                pts.append(t[1:4])
                cl.append(i)
                nvert_in_facet += 1
            elif key == "endfacet":
                if nvert_in_facet != 3:
                    raise _fail(path, f"line {i + 1}: STL facet with {nvert_in_facet} vertices")
                nvert_in_facet = None
        if nvert_in_facet is not None:
            raise _fail(path, "truncated ASCII STL (facet without endfacet)")
        P = _float_tokens(pts, path, "STL vertex").reshape(-1, 3)
        nfac = len(P) // 3
        loc = np.array(cl, np.int64).reshape(nfac, 3)
        kind = "stl-ascii"
    else:
        raise _fail(path, f"truncated binary STL: header says {nfac} facets "
                          f"({84 + 50 * max(nfac, 0)} bytes), file has {len(data)} bytes")
    if not np.all(np.isfinite(P)):
        raise _fail(path, "non-finite vertex coordinate (NaN or inf) in STL")
    if nfac == 0:
        raise _fail(path, "no faces (zero facets in STL)")
    V, corner_vertex = _merge_corners(P)
    F = corner_vertex.reshape(nfac, 3)

    def make(V0, cnt, fl):
        return _Source(kind, str(path), V0, cnt, fl, raw=data if lines is None else None,
                       lines=tuple(lines) if lines is not None else None, loc=loc,
                       tok=None if lines is None else np.array([1, 2, 3]),
                       coord_types=("f4",) * 3 if lines is None else ("f8",) * 3,
                       corners=F.copy())

    return _finish(path, "stl", V, np.full(nfac, 3), F.ravel(), {}, make)


def _write_generic_stl(V, faces) -> bytes:
    """Binary STL (float32 corners, unit facet normals)."""
    T = V[faces]
    nrm_f = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    ln = np.linalg.norm(nrm_f, axis=1, keepdims=True)
    nrm_f = np.divide(nrm_f, ln, out=np.zeros_like(nrm_f), where=ln > 0)
    rec = np.zeros(len(T), dtype=_STL_DTYPE)
    rec["normal"], rec["v"] = nrm_f, T
    head = b"binary STL written by meshmark".ljust(80, b" ")
    return head + np.uint32(len(T)).tobytes() + rec.tobytes()
