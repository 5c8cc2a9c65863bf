"""PLY, ASCII and binary (either byte order): the loader and the generic writer.

A binary PLY keeps the whole file and the byte offsets of every x, y, z; an ASCII PLY keeps every line
and the token position of x, y, z (see :mod:`meshmark.io` for how they are written back). Colours,
normals, uvs and other scalar vertex properties become :attr:`~meshmark.io.core.Mesh.vertex_attributes`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from meshmark.io.core import Mesh, _fail, _finish, _lines_of, _Source

# PLY scalar types → numpy kind+size (endianness added per file)
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


# --- PLY -------------------------------------------------------------------------------------


@dataclass
class _PlyProp:
    name: str
    dtype: str  # numpy kind+size, e.g. "f8"
    count_dtype: str | None = None  # list properties only

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list[_PlyProp]


def _ply_header(data: bytes, path):
    if not data.startswith(b"ply"):
        raise _fail(path, "not a PLY file (missing 'ply' magic)")
    k = data.find(b"end_header")
    if k < 0:
        raise _fail(path, "PLY header has no end_header (truncated?)")
    j = k + len(b"end_header")
    while j < len(data) and data[j : j + 1] in (b" ", b"\t", b"\r"):
        j += 1
    if data[j : j + 1] == b"\n":
        j += 1
    elif j < len(data):
        raise _fail(path, "malformed PLY end_header line")
    lines = data[:k].decode("latin-1").splitlines()
    fmt = None
    elements: list[_PlyElement] = []
    for line in lines[1:]:
        t = line.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        if t[0] == "format" and len(t) >= 2:
            fmt = t[1]
        elif t[0] == "element" and len(t) == 3:
            try:
                cnt = int(t[2])
            except ValueError:
                raise _fail(path, f"malformed PLY element count {t[2]!r}") from None
            if cnt < 0:
                raise _fail(path, f"negative PLY element count {cnt}")
            elements.append(_PlyElement(t[1], cnt, []))
        elif t[0] == "property" and elements:
            if len(t) == 5 and t[1] == "list" and t[2] in _PLY_TYPES and t[3] in _PLY_TYPES:
                if _PLY_TYPES[t[2]][0] == "f":
                    raise _fail(path, f"PLY list count type {t[2]!r} is not an integer type")
                elements[-1].props.append(_PlyProp(t[4], _PLY_TYPES[t[3]], _PLY_TYPES[t[2]]))
            elif len(t) == 3 and t[1] in _PLY_TYPES:
                elements[-1].props.append(_PlyProp(t[2], _PLY_TYPES[t[1]]))
            else:
                raise _fail(path, f"malformed PLY property line {line.strip()[:60]!r}")
        else:
            raise _fail(path, f"unexpected PLY header line {line.strip()[:60]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _fail(path, f"unknown PLY format {fmt!r}")
    for el in elements:
        if el.count and not el.props:
            raise _fail(path, f"PLY element {el.name!r} has no properties")
    return fmt, elements, j


def _gather(buf: np.ndarray, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Values of ``dtype`` stored at byte ``offsets`` of ``buf`` (uint8)."""
    idx = offsets[:, None] + np.arange(dtype.itemsize)
    return np.ascontiguousarray(buf[idx]).view(dtype).ravel()


def _ply_binary_element(buf, raw: bytes, off: int, el: _PlyElement, bo: str, path):
    """Parse one binary PLY element at byte ``off``.

    Returns (end offset, per-property byte offsets (n,), per-property values): scalars give an (n,)
    array, lists give (counts, flat items).
    """
    n, props, size = el.count, el.props, len(raw)
    dt = {p.name: np.dtype(bo + p.dtype) for p in props}
    cdt = {p.name: np.dtype(bo + p.count_dtype) for p in props if p.is_list}
    min_rec = sum(cdt[p.name].itemsize if p.is_list else dt[p.name].itemsize for p in props)
    if off + n * min_rec > size:
        raise _fail(path, f"truncated binary PLY: element {el.name!r} needs at least "
                          f"{n * min_rec} bytes, {max(size - off, 0)} left")
    offs: dict[str, np.ndarray] | None = None
    if n:
        # fast path: every record has the list lengths of the first record -> fixed record size
        rel, o, fixed = {}, off, {}
        for p in props:
            rel[p.name] = o - off
            if p.is_list:
                c = int(_gather(buf, np.array([o]), cdt[p.name])[0]) if o + cdt[p.name].itemsize \
                    <= size else -1
                if c < 0:
                    raise _fail(path, f"truncated or corrupt binary PLY element {el.name!r}")
                fixed[p.name] = c
                o += cdt[p.name].itemsize + c * dt[p.name].itemsize
            else:
                o += dt[p.name].itemsize
        rec = o - off
        if off + n * rec <= size:
            starts = off + np.arange(n, dtype=np.int64) * rec
            offs = {p.name: starts + rel[p.name] for p in props}
            for p in props:
                if p.is_list and not np.all(_gather(buf, offs[p.name], cdt[p.name]) == fixed[p.name]):
                    offs = None
                    break
    if offs is None:
        # variable-length lists: walk the records
        arrs = {p.name: np.empty(n, np.int64) for p in props}
        o = off
        for i in range(n):
            for p in props:
                arrs[p.name][i] = o
                if p.is_list:
                    cs = cdt[p.name].itemsize
                    if o + cs > size:
                        raise _fail(path, f"truncated binary PLY: data ends inside element {el.name!r} "
                                          f"record {i}")
                    c = int.from_bytes(raw[o : o + cs], "little" if bo == "<" else "big",
                                       signed=p.count_dtype[0] == "i")
                    if c < 0:
                        raise _fail(path, f"negative list length in PLY element {el.name!r}")
                    o += cs + c * dt[p.name].itemsize
                else:
                    o += dt[p.name].itemsize
            if o > size:
                raise _fail(path, f"truncated binary PLY: data ends inside element {el.name!r} "
                                          f"record {i}")
        offs = arrs
        end = o
    else:
        end = off + n * rec if n else off
    values = {}
    for p in props:
        if p.is_list:
            counts = _gather(buf, offs[p.name], cdt[p.name]).astype(np.int64)
            isz = dt[p.name].itemsize
            first = offs[p.name] + cdt[p.name].itemsize
            tot = int(counts.sum())
            cstart = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            slot = np.arange(tot, dtype=np.int64) - np.repeat(cstart, counts)
            item_off = np.repeat(first, counts) + slot * isz
            values[p.name] = (counts, _gather(buf, item_off, dt[p.name]))
        else:
            values[p.name] = _gather(buf, offs[p.name], dt[p.name])
    return end, offs, values


def _ply_ascii_element(lines, rec_lines, el: _PlyElement, want: bool, path):
    """Parse one ASCII PLY element, one record per line (token positions kept for rewriting)."""
    n = el.count
    if len(rec_lines) < n:
        raise _fail(path, f"truncated ASCII PLY: element {el.name!r} has {len(rec_lines)} of "
                          f"{n} lines")
    if not want:
        return None, None
    props = el.props
    if not any(p.is_list for p in props):
        toks = [lines[j].split() for j in rec_lines]
        if any(len(t) != len(props) for t in toks):
            raise _fail(path, f"ASCII PLY element {el.name!r}: wrong number of values on a line")
        arr = np.array(toks, dtype=object).reshape(n, len(props))
        tokpos = {p.name: np.full(n, k, np.int64) for k, p in enumerate(props)}
        values = {p.name: _ascii_values(arr[:, k], p.dtype, path) for k, p in enumerate(props)}
        return values, tokpos
    cols: dict[str, list] = {p.name: [] for p in props}
    tokpos = {p.name: np.empty(n, np.int64) for p in props}
    for i, j in enumerate(rec_lines):
        t = lines[j].split()
        k = 0
        for p in props:
            tokpos[p.name][i] = k
            if k >= len(t):
                raise _fail(path, f"ASCII PLY element {el.name!r}: too few values on a line")
            if p.is_list:
                try:
                    c = int(t[k])
                except ValueError:
                    raise _fail(path, f"malformed list length {t[k][:20]!r}") from None
                if c < 0 or k + 1 + c > len(t):
                    raise _fail(path, f"ASCII PLY element {el.name!r}: bad list length {c}")
                cols[p.name].append(t[k + 1 : k + 1 + c])
                k += 1 + c
            else:
                cols[p.name].append(t[k])
                k += 1
        if k != len(t):
            raise _fail(path, f"ASCII PLY element {el.name!r}: too many values on a line")
    values = {}
    for p in props:
        if p.is_list:
            counts = np.array([len(c) for c in cols[p.name]], np.int64)
            flat = [x for c in cols[p.name] for x in c]
            values[p.name] = (counts, _ascii_values(np.array(flat, dtype=object), p.dtype, path))
        else:
            values[p.name] = _ascii_values(np.array(cols[p.name], dtype=object), p.dtype, path)
    return values, tokpos


def _ascii_values(tokens: np.ndarray, kind: str, path) -> np.ndarray:
    try:
        if kind[0] == "f":
            return np.array(tokens.tolist(), dtype=np.float64).astype(kind)
        vals = np.array([int(x) for x in tokens.tolist()], dtype=np.int64)
    except (ValueError, OverflowError):
        raise _fail(path, "malformed number in ASCII PLY data") from None
    info = np.iinfo(kind)
    if len(vals) and (vals.min() < info.min or vals.max() > info.max):
        raise _fail(path, f"ASCII PLY value out of range for type {kind}")
    return vals.astype(kind)


_PLY_ATTRS = {
    "color": [("red", "green", "blue", "alpha"), ("r", "g", "b", "a"),
              ("diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha")],
    "normal": [("nx", "ny", "nz")],
    "uv": [("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t")],
}


def _ply_vertex_attributes(vals: dict) -> dict[str, np.ndarray]:
    attrs, used = {}, {"x", "y", "z"}
    for key, options in _PLY_ATTRS.items():
        for names in options:
            core = names[:3] if key == "color" else names
            if all(nm in vals and not isinstance(vals[nm], tuple) for nm in core):
                if key == "color" and names[3] in vals and not isinstance(vals[names[3]], tuple):
                    core = names
                attrs[key] = np.stack([vals[nm] for nm in core], axis=1)
                used.update(core)
                break
    for nm, v in vals.items():
        if nm not in used and not isinstance(v, tuple) and nm not in attrs:
            attrs[nm] = v
    return attrs


def _load_ply(path: Path, data: bytes) -> Mesh:
    fmt, elements, body = _ply_header(data, path)
    names = [el.name for el in elements]
    if "vertex" not in names:
        raise _fail(path, "PLY file has no vertex element")
    vel = elements[names.index("vertex")]
    vprops = {p.name: p for p in vel.props}
    for c in "xyz":
        if c not in vprops or vprops[c].is_list:
            raise _fail(path, f"PLY vertex element has no scalar property {c!r}")
    fel = next((el for el in elements if el.name in ("face", "faces")), None)
    fprop = None
    if fel is not None:
        lists = [p for p in fel.props if p.is_list]
        fprop = next((p for p in lists if p.name in ("vertex_indices", "vertex_index")),
                     lists[0] if lists else None)
        if fprop is not None and fprop.dtype[0] == "f":
            raise _fail(path, "PLY face indices are not integers")
    vvals = fvals = None
    if fmt == "ascii":
        lines = _lines_of(data[body:])
        rec = [i for i, line in enumerate(lines) if line.strip()]
        pos, vtok = 0, None
        for el in elements:
            vals, tokpos = _ply_ascii_element(lines, rec[pos : pos + el.count], el,
                                              el is vel or el is fel, path)
            if el is vel:
                vvals, vtok = vals, tokpos
                vlines = np.array(rec[pos : pos + el.count], dtype=np.int64)
            elif el is fel:
                fvals = vals
            pos += el.count
        loc, tok = vlines, np.stack([vtok[c] for c in "xyz"], axis=1)
    else:
        bo = "<" if fmt == "binary_little_endian" else ">"
        buf = np.frombuffer(data, dtype=np.uint8)
        off = body
        for el in elements:
            off, offs, vals = _ply_binary_element(buf, data, off, el, bo, path)
            if el is vel:
                vvals = vals
                loc = np.stack([offs[c] for c in "xyz"], axis=1)
            elif el is fel:
                fvals = vals
        # Data after the last element means the header's counts lie (a face count too small,
        # say): refuse rather than silently drop what the header did not announce. A few bytes
        # of padding (a trailing newline, NULs) are tolerated.
        rest = data[off:]
        if len(rest) > 16 or rest.strip(b"\r\n\0 "):
            raise _fail(path, f"{len(rest)} bytes after the last element: the header's element "
                              "counts do not match the data")
        tok = None
    V = np.stack([vvals[c].astype(np.float64) for c in "xyz"], axis=1)
    if fel is None or fprop is None or fel.count == 0:
        counts, flat = np.zeros(0, np.int64), np.zeros(0, np.int64)
    else:
        counts, flat = fvals[fprop.name]
    attrs = _ply_vertex_attributes(vvals)
    ctypes = tuple(vprops[c].dtype for c in "xyz")
    kind = "ply-ascii" if fmt == "ascii" else "ply-binary"
    lines_t = tuple(lines) if fmt == "ascii" else None

    def make(V0, cnt, fl):
        return _Source(kind, str(path), V0, cnt, fl, raw=None if fmt == "ascii" else data,
                       header=data[:body], lines=lines_t, loc=loc, tok=tok, coord_types=ctypes)

    return _finish(path, "ply", V, counts, flat, attrs, make)


def _write_generic_ply(V, counts, flat, polys, col, nrm, uv) -> bytes:
    """Binary little-endian PLY with double positions (+ float normals, uchar colours, float uvs)."""
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    props = ["property double x", "property double y", "property double z"]
    if nrm is not None and nrm.shape == V.shape:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        props += ["property float nx", "property float ny", "property float nz"]
    if col is not None:
        names = ["red", "green", "blue", "alpha"][: col.shape[1]]
        fields += [(nm, "u1") for nm in names]
        props += [f"property uchar {nm}" for nm in names]
    if uv is not None and uv.ndim == 2 and uv.shape[1] == 2:
        fields += [("s", "<f4"), ("t", "<f4")]
        props += ["property float s", "property float t"]
    vrec = np.zeros(len(V), dtype=fields)
    vrec["x"], vrec["y"], vrec["z"] = V[:, 0], V[:, 1], V[:, 2]
    if "nx" in vrec.dtype.names:
        vrec["nx"], vrec["ny"], vrec["nz"] = np.asarray(nrm, float).T
    if col is not None:
        for k, nm in enumerate(["red", "green", "blue", "alpha"][: col.shape[1]]):
            vrec[nm] = col[:, k]
    if "s" in vrec.dtype.names:
        vrec["s"], vrec["t"] = np.asarray(uv, float).T
    ctype = ("uchar", "u1") if counts.max() < 256 else ("int", "<i4")
    head = "\n".join(["ply", "format binary_little_endian 1.0", "comment written by meshmark",
                      f"element vertex {len(V)}", *props, f"element face {len(polys)}",
                      f"property list {ctype[0]} int vertex_indices", "end_header"]) + "\n"
    # face records: count then indices, variable length, built without a Python loop
    csz = np.dtype(ctype[1]).itemsize
    rec_len = csz + 4 * counts
    start = np.concatenate([[0], np.cumsum(rec_len)[:-1]]).astype(np.int64)
    fbuf = np.zeros(int(rec_len.sum()), np.uint8)
    cbytes = counts.astype(ctype[1]).view(np.uint8).reshape(-1, csz)
    fbuf[start[:, None] + np.arange(csz)] = cbytes
    cstart = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    slot = np.arange(len(flat)) - np.repeat(cstart, counts)
    ipos = np.repeat(start + csz, counts) + 4 * slot
    fbuf[ipos[:, None] + np.arange(4)] = flat.astype("<i4").view(np.uint8).reshape(-1, 4)
    return head.encode("ascii") + vrec.tobytes() + fbuf.tobytes()
