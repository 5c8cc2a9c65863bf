"""OFF (ASCII; ``ST``, ``C`` and ``N`` prefixes as in ``STCNOFF``): the loader and the generic writer.

Every line is kept; binary OFF and the ``4OFF``/``nOFF`` variants are refused.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from meshmark.io.core import Mesh, _fail, _finish, _float_tokens, _lines_of, _Source

# --- OFF -------------------------------------------------------------------------------------


def _load_off(path: Path, data: bytes) -> Mesh:
    lines = _lines_of(data)
    recs = []  # (line index, tokens) of non-comment, non-blank lines
    for i, line in enumerate(lines):
        t = line.split("#", 1)[0].split()
        if t:
            recs.append((i, t))
    if not recs:
        raise _fail(path, "empty file")
    head = recs[0][1]
    m = re.fullmatch(r"(ST)?(C)?(N)?OFF", head[0])
    if m is None:
        if re.fullmatch(r"(ST)?C?N?4?n?OFF", head[0]):
            raise _fail(path, f"OFF variant {head[0]!r} is not supported")
        raise _fail(path, "not an OFF file (missing OFF header)")
    if len(head) > 1 and head[1].upper() == "BINARY":
        raise _fail(path, "binary OFF is not supported")
    has_st, has_c, has_n = (g is not None for g in m.groups())
    rest = head[1:]
    r = 1
    if len(rest) < 2:
        if len(recs) < 2:
            raise _fail(path, "OFF file has no vertex/face counts")
        rest = recs[1][1]
        r = 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise _fail(path, "malformed OFF counts line") from None
    if nv < 0 or nf < 0:
        raise _fail(path, "negative OFF vertex/face count")
    if len(recs) < r + nv + nf:
        raise _fail(path, f"truncated OFF file: expected {nv} vertices and {nf} faces")
    vrec = recs[r : r + nv]
    frec = recs[r + nv : r + nv + nf]
    if any(len(t) < 3 for _, t in vrec):
        raise _fail(path, "OFF vertex line with fewer than 3 coordinates")
    V = _float_tokens([t[:3] for _, t in vrec], path, "OFF vertex")
    attrs = {}
    if nv:
        extra = [t[3:] for _, t in vrec]
        if has_n and all(len(e) >= 3 for e in extra):
            attrs["normal"] = _float_tokens([e[:3] for e in extra], path, "OFF normal")
            extra = [e[3:] for e in extra]
        if has_st and all(len(e) >= 2 for e in extra):
            attrs["uv"] = _float_tokens([e[-2:] for e in extra], path, "OFF texture coordinate")
            extra = [e[:-2] for e in extra]
        widths = {len(e) for e in extra}
        if has_c and len(widths) == 1 and widths.pop() in (3, 4):
            try:
                col = np.array([[int(x) for x in e] for e in extra], np.int64)
                attrs["color"] = col.astype(np.uint8) if (col.min() >= 0 and col.max() <= 255) \
                    else col
            except ValueError:
                attrs["color"] = _float_tokens(extra, path, "OFF colour")
    counts, flat = [], []
    for i, t in frec:
        try:
            k = int(t[0])
            idx = [int(x) for x in t[1 : 1 + k]]
        except ValueError:
            raise _fail(path, f"line {i + 1}: malformed OFF face") from None
        if k < 0 or len(idx) != k:
            raise _fail(path, f"line {i + 1}: OFF face has fewer indices than its count {k}")
        counts.append(k)
        flat.extend(idx)

    def make(V0, cnt, fl):
        tok = np.tile(np.array([0, 1, 2], np.int64), (len(V0), 1))
        return _Source("off", str(path), V0, cnt, fl, lines=tuple(lines),
                       loc=np.array([i for i, _ in vrec], np.int64), tok=tok)

    return _finish(path, "off", V, counts, flat, attrs, make)


def _write_generic_off(V, polys, col) -> bytes:
    """OFF (``COFF`` with colours) with full-precision text."""
    out = ["COFF" if col is not None else "OFF", f"{len(V)} {len(polys)} 0"]
    for i, p in enumerate(V.tolist()):
        s = f"{p[0]!r} {p[1]!r} {p[2]!r}"
        if col is not None:
            s += " " + " ".join(str(x) for x in col[i].tolist())
        out.append(s)
    out += [f"{len(p)} " + " ".join(map(str, p.tolist())) for p in polys]
    return ("\n".join(out) + "\n").encode("ascii")
