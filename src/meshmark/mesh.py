"""Mesh I/O (PLY, OBJ, OFF, STL) that keeps the file as it is, and a topological check of a mesh.

Watermarking changes only vertex positions, so a ``load → with_vertices → save → load`` round trip must
keep vertex count and order, the original polygons and every other byte of the file.  The loaders
therefore keep the *source structure* next to the arrays used for computation:

* binary PLY and binary STL keep the whole file; saving patches only the bytes of coordinates that
  changed (cast to the type the file declares: ``float`` → float32, ``double`` → float64);
* ASCII PLY, OBJ, OFF and ASCII STL keep every line; saving rewrites only the coordinate tokens of
  vertices that changed (shortest round-trip text of the float64 value, or of the float32 value when an
  ASCII PLY declares ``float``), everything else (``vt``/``vn``/groups/``mtllib``/comments/colours,
  face lines, whitespace of untouched lines) is written back verbatim.

Unchanged meshes are therefore written back byte-identical.  STL is the one documented exception to
"vertices exactly as in the file": it stores three corners per facet, which are merged by exact
coordinate equality (first-appearance order) to obtain connectivity, and written back per facet.
Polygon faces are fan-triangulated into :attr:`Mesh.faces` for computation only.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from meshmark.errors import MeshmarkError

__all__ = [
    "Mesh",
    "MeshReport",
    "check_arrays",
    "check_mesh",
    "load_mesh",
    "mesh_from_arrays",
    "save_mesh",
]

_SUFFIX_FORMAT = {".ply": "ply", ".obj": "obj", ".off": "off", ".stl": "stl", ".gltf": "gltf", ".glb": "glb"}

# PLY scalar types → numpy kind+size (endianness added per file)
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip

_TOKEN = re.compile(r"\S+")


# --- data types ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Source:
    """What a faithful writer needs besides the arrays (private).

    ``kind`` is one of ``ply-binary``, ``ply-ascii``, ``obj``, ``off``, ``stl-binary``, ``stl-ascii``.
    ``vertices`` are the positions as loaded (to find the vertices that changed). ``poly_counts`` /
    ``poly_flat`` are the original polygons. Binary kinds keep ``raw`` (whole file) and ``loc`` (n,3)
    absolute byte offsets of x,y,z (STL: (m,3) offsets of the facet corners). Text kinds keep ``lines``,
    ``loc`` (line index per vertex, STL: per corner) and ``tok`` (token index of x,y,z in that line).
    """

    kind: str
    path: str | None
    vertices: np.ndarray
    poly_counts: np.ndarray
    poly_flat: np.ndarray
    raw: bytes | None = None
    header: bytes = b""
    lines: tuple[str, ...] | None = None
    loc: np.ndarray | None = None
    tok: np.ndarray | None = None
    coord_types: tuple[str, str, str] = ("f8", "f8", "f8")
    corners: np.ndarray | None = None  # STL: (m,3) vertex index of each facet corner


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh as loaded from a file (or made in code).

    Attributes
    ----------
    vertices : (n, 3) float64 positions, in file order.
    faces : (m, 3) int64 triangles for computation (polygons fan-triangulated).
    vertex_attributes : per-vertex arrays in the file's own dtype, e.g. ``"color"`` (n,3|4),
        ``"normal"`` (n,3), ``"uv"`` (n,2); PLY also exposes other scalar vertex properties by name.
    format : ``"ply" | "obj" | "off" | "stl" | "gltf" | "glb"`` (glTF: see :mod:`meshmark.gltf`).
    source : private; what :func:`save_mesh` needs to write the same family back faithfully.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_attributes: dict[str, np.ndarray] = field(default_factory=dict)
    format: str = "ply"
    source: _Source | None = field(default=None, repr=False)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def polygons(self) -> list[np.ndarray]:
        """The original faces (polygons) as a list of index arrays."""
        counts, flat = self._polygon_arrays()
        return np.split(flat, np.cumsum(counts)[:-1]) if len(counts) else []

    def _polygon_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self.source is not None:
            return self.source.poly_counts, self.source.poly_flat
        return np.full(len(self.faces), 3, np.int64), self.faces.ravel()

    def with_vertices(self, V) -> Mesh:
        """Same mesh (faces, attributes, file structure) with new vertex positions ``V`` (n, 3)."""
        V = np.array(V, dtype=np.float64, copy=True)
        if V.shape != self.vertices.shape:
            raise MeshmarkError(
                f"new vertex array has shape {V.shape}, expected {self.vertices.shape}")
        if not np.all(np.isfinite(V)):
            raise MeshmarkError("new vertex positions contain NaN or inf")
        return replace(self, vertices=V)


@dataclass(frozen=True)
class MeshReport:
    """Result of :func:`check_mesh`; ``to_dict()`` is JSON-able (no NaN)."""

    n_vertices: int
    n_faces: int
    n_edges: int
    n_components: int
    n_boundary_edges: int
    n_boundary_loops: int
    n_nonmanifold_edges: int
    n_nonmanifold_vertices: int
    n_unreferenced_vertices: int
    n_degenerate_faces: int
    euler_characteristic: int
    genus: int | None
    is_closed: bool
    is_manifold: bool
    is_oriented: bool
    bbox_diagonal: float

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


# --- small helpers ---------------------------------------------------------------------------


def _fail(path, msg: str) -> MeshmarkError:
    msg = " ".join(str(msg).split())  # one line, always
    return MeshmarkError(f"{path}: {msg}" if path is not None else msg)


def _format_of(path: Path) -> str:
    fmt = _SUFFIX_FORMAT.get(path.suffix.lower())
    if fmt is None:
        raise _fail(path, f"unknown mesh file extension {path.suffix or '(none)'!r} "
                          "(expected .ply, .obj, .off, .stl, .gltf or .glb)")
    return fmt


def _fan(counts: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given as (counts, flat indices): triangles (p0, p_i, p_i+1)."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    ntri = counts - 2
    poly = np.repeat(np.arange(len(counts)), ntri)
    first = np.concatenate([[0], np.cumsum(ntri)[:-1]]).astype(np.int64)
    i = np.arange(len(poly)) - first[poly] + 1
    s = starts[poly]
    return np.stack([flat[s], flat[s + i], flat[s + i + 1]], axis=1).astype(np.int64)


def _finish(path, fmt, V, counts, flat, attrs, make_source) -> Mesh:
    """Validate what a loader parsed and build the Mesh (shared by all loaders)."""
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    n = len(V)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise _fail(path, f"non-finite vertex coordinate (NaN or inf) at vertex {int(np.argmax(bad))}")
    if n < 3:
        raise _fail(path, f"only {n} vertices (a mesh needs at least 3)")
    counts = np.asarray(counts, dtype=np.int64)
    flat = np.asarray(flat, dtype=np.int64)
    if len(counts) == 0:
        raise _fail(path, "no faces (zero faces in file)")
    if (counts < 3).any():
        j = int(np.argmax(counts < 3))
        raise _fail(path, f"face {j} has {int(counts[j])} vertices (need at least 3)")
    oob = (flat < 0) | (flat >= n)
    if oob.any():
        k = int(np.argmax(oob))
        j = int(np.searchsorted(np.cumsum(counts), k, side="right"))
        raise _fail(path, f"face index out of range: face {j} refers to vertex {int(flat[k])} "
                          f"(0-based), but there are {n} vertices")
    F = _fan(counts, flat)
    src = make_source(V.copy(), counts, flat)
    return Mesh(vertices=V, faces=F, vertex_attributes=attrs, format=fmt, source=src)


def _read(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except IsADirectoryError:
        raise _fail(path, "is a directory, not a mesh file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read file ({exc.strerror or exc})") from None
    if not data.strip():
        raise _fail(path, "empty file")
    return data


def _lines_of(data: bytes) -> list[str]:
    # latin-1 maps every byte to one character, so text files are written back byte-exact
    return data.decode("latin-1").splitlines(keepends=True)


def _float_tokens(tokens, path, what) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        raise _fail(path, f"malformed number in {what}") from None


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


# --- public loading ----------------------------------------------------------------------------

def _load_gltf(path: Path, data: bytes) -> Mesh:
    from meshmark.gltf import load_gltf  # imported here: meshmark.gltf imports this module

    return load_gltf(path, data)


_LOADERS = {"ply": _load_ply, "obj": _load_obj, "off": _load_off, "stl": _load_stl,
            "gltf": _load_gltf, "glb": _load_gltf}


def load_mesh(path) -> Mesh:
    """Load a PLY (ascii/binary), OBJ, OFF, STL or glTF/GLB mesh, keeping vertex order, faces and attributes.

    Raises
    ------
    MeshmarkError
        one line naming the file and the problem: missing/empty file, unknown extension, truncated
        data, NaN/inf coordinates, face index out of range, zero faces, fewer than 3 vertices,
        faces with fewer than 3 vertices, malformed numbers.
    """
    path = Path(path)
    fmt = _format_of(path)
    data = _read(path)
    try:
        return _LOADERS[fmt](path, data)
    except MeshmarkError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, MemoryError) as exc:
        # safety net for corrupt bytes the explicit checks did not anticipate
        raise _fail(path, f"malformed {fmt.upper()} file ({type(exc).__name__}: {exc})") from None


def mesh_from_arrays(V, F, vertex_attributes: dict | None = None, format: str = "ply") -> Mesh:
    """A Mesh made in code from (n,3) positions and (m,3) triangles (validated like a file)."""
    V, F = _check_arrays(V, F)
    if format not in _LOADERS:
        raise MeshmarkError(f"unknown mesh format {format!r}")
    attrs = {}
    for k, a in (vertex_attributes or {}).items():
        a = np.asarray(a)
        if a.shape[:1] != (len(V),):
            raise MeshmarkError(f"vertex attribute {k!r} has {a.shape[:1]} rows, expected {len(V)}")
        attrs[k] = a
    if len(V) < 3:
        raise MeshmarkError(f"only {len(V)} vertices (a mesh needs at least 3)")
    if len(F) == 0:
        raise MeshmarkError("no faces")
    return Mesh(vertices=V, faces=F, vertex_attributes=attrs, format=format, source=None)


def _check_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    V = np.array(V, dtype=np.float64, copy=True)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshmarkError(f"vertices must have shape (n, 3), got {V.shape}")
    if not np.all(np.isfinite(V)):
        raise MeshmarkError("vertices contain NaN or inf")
    F = np.asarray(F)
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise MeshmarkError(f"faces must be an (m, 3) integer array, got {F.shape} {F.dtype}")
    F = F.astype(np.int64)
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise MeshmarkError(f"face index out of range (0..{len(V) - 1})")
    return V, F


def check_arrays(
    V, F, *, name: str | None = None, allow_no_faces: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Validate the computation arrays of a triangle mesh (the check every algorithm module shares).

    Parameters
    ----------
    V : (n, 3) array-like — vertex positions, n ≥ 1, all finite.
    F : (m, 3) array-like of integers — vertex indices in ``[0, n)``; m ≥ 1 unless ``allow_no_faces``.
    name : str, optional — prefixed to the error messages (``"mesh 1: faces must …"``).
    allow_no_faces : bool — accept m = 0 (then the dtype of ``F`` is not checked).

    Returns
    -------
    V : (n, 3) float64, C-contiguous; F : (m, 3) int64, C-contiguous. The inputs themselves when
    they already are so (no copy): callers must not write to them.

    Raises
    ------
    MeshmarkError
        One line naming the problem: shape, dtype, NaN / inf coordinates, index out of range.
    """
    pre = f"{name}: " if name else ""
    try:
        V = np.asarray(V, dtype=np.float64)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{pre}vertices must be a numeric (n, 3) array") from None
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise MeshmarkError(f"{pre}vertices must be a non-empty (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.shape[0] == 0 and not allow_no_faces):
        what = "an" if allow_no_faces else "a non-empty"
        raise MeshmarkError(f"{pre}faces must be {what} (m, 3) array, got shape {F.shape}")
    if F.size and not np.issubdtype(F.dtype, np.integer):
        raise MeshmarkError(f"{pre}faces must be integer vertex indices, got dtype {F.dtype}")
    if not np.all(np.isfinite(V)):
        raise MeshmarkError(f"{pre}vertices contain NaN or infinite coordinates")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise MeshmarkError(f"{pre}face index out of range [0, {V.shape[0]})")
    return np.ascontiguousarray(V), F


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


def _colors_u8(mesh: Mesh):
    c = mesh.vertex_attributes.get("color")
    if c is None or c.ndim != 2 or c.shape[1] not in (3, 4):
        return None
    if np.issubdtype(c.dtype, np.integer):
        return np.clip(c, 0, 255).astype(np.uint8)
    c = np.asarray(c, np.float64)
    scale = 255.0 if c.max(initial=0) <= 1.0 else 1.0
    return np.clip(np.round(c * scale), 0, 255).astype(np.uint8)


def _write_generic(mesh: Mesh, fmt: str) -> bytes:
    """Positions + original polygons (+ colours, normals, uvs where simple) in a fresh file."""
    V = mesh.vertices
    counts, flat = mesh._polygon_arrays()
    polys = np.split(flat, np.cumsum(counts)[:-1])
    col = _colors_u8(mesh)
    nrm = mesh.vertex_attributes.get("normal")
    uv = mesh.vertex_attributes.get("uv")
    if fmt == "stl":
        T = V[mesh.faces]
        nrm_f = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        ln = np.linalg.norm(nrm_f, axis=1, keepdims=True)
        nrm_f = np.divide(nrm_f, ln, out=np.zeros_like(nrm_f), where=ln > 0)
        rec = np.zeros(len(T), dtype=_STL_DTYPE)
        rec["normal"], rec["v"] = nrm_f, T
        head = b"binary STL written by meshmark".ljust(80, b" ")
        return head + np.uint32(len(T)).tobytes() + rec.tobytes()
    if fmt == "obj":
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
    if fmt == "off":
        out = ["COFF" if col is not None else "OFF", f"{len(V)} {len(polys)} 0"]
        for i, p in enumerate(V.tolist()):
            s = f"{p[0]!r} {p[1]!r} {p[2]!r}"
            if col is not None:
                s += " " + " ".join(str(x) for x in col[i].tolist())
            out.append(s)
        out += [f"{len(p)} " + " ".join(map(str, p.tolist())) for p in polys]
        return ("\n".join(out) + "\n").encode("ascii")
    # PLY, binary little endian, double positions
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


def atomic_write(path, data: bytes | str) -> None:
    """Write ``data`` to a temp file in the target directory, fsync, then rename over ``path``
    (keeping an existing file's permissions, else the umask's). Nothing is left on failure."""
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    d = path.parent
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=d)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            mode = path.stat().st_mode & 0o777
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def save_mesh(mesh: Mesh, path, *, recompute_normals: bool = True) -> None:
    """Write ``mesh`` to ``path`` atomically (temp file in the same directory + rename).

    The format comes from the suffix. If it is the family the mesh was loaded from, the file is written
    back faithfully (only changed coordinates differ; see the module docstring). Otherwise (or for a
    mesh made in code) positions, original polygons and colours (PLY/OBJ also normals, uvs) are written
    generically: binary little-endian PLY with double positions, OBJ/OFF with full-precision text,
    binary STL (float32). Refuses to overwrite the file the mesh was loaded from.

    ``.gltf``/``.glb`` go through :func:`meshmark.gltf.write_gltf`: a glTF-loaded mesh is written back
    into its own asset, recomputing the NORMAL of moved vertices unless ``recompute_normals=False``
    (the keyword only matters for glTF; other formats ignore it).
    """
    path = Path(path)
    fmt = _format_of(path)
    if not isinstance(mesh, Mesh):
        raise MeshmarkError(f"save_mesh needs a Mesh, got {type(mesh).__name__}")
    src = mesh.source
    if src is not None and src.path is not None:
        with contextlib.suppress(OSError):
            if path.exists() and os.path.samefile(path, src.path):
                raise _fail(path, "refusing to overwrite the input mesh file")
    if not path.parent.is_dir():
        raise _fail(path, "output directory does not exist")
    if path.is_dir():
        raise _fail(path, "output path is a directory")
    V = mesh.vertices
    if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
        raise _fail(path, "mesh vertices must be a finite (n, 3) array")
    if fmt in ("gltf", "glb"):
        from meshmark.gltf import write_gltf

        data = write_gltf(mesh, path, fmt, recompute_normals=recompute_normals)
    elif src is not None and src.kind.split("-")[0] == fmt and V.shape == src.vertices.shape:
        data = _write_faithful(mesh, path)
    else:
        data = _write_generic(mesh, fmt)
    try:
        atomic_write(path, data)
    except OSError as exc:
        raise _fail(path, f"cannot write file ({exc.strerror or exc})") from None


# --- checking ----------------------------------------------------------------------------------


def _components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)


def check_mesh(V, F) -> MeshReport:
    """Topological and geometric summary of a triangle mesh (V (n,3) float64, F (m,3) int64).

    * components: connected components of the vertices referenced by faces;
    * edges: unique undirected edges of faces without a repeated index; an edge in one face is a
      boundary edge, in more than two a non-manifold edge;
    * boundary loops: cycle rank E_b − V_b + C_b of the boundary-edge graph, which counts two loops
      touching at a vertex as two;
    * non-manifold vertices: referenced vertices whose incident faces form more than one edge-connected
      fan (a bow-tie); vertices only on non-manifold edges are counted by the edge count instead;
    * degenerate faces: a repeated vertex index or (near-)zero area, |e1 × e2| ≤ 1e-12·(longest edge)²;
      faces with a repeated index are left out of the edge / Euler analysis;
    * genus: per component χ = V − E + F = 2 − 2g − b, summed over components. It is ``None`` when the
      mesh has non-manifold edges or vertices, or 2 − χ − b is odd or negative for a component (e.g. a
      Möbius strip). The formula assumes an orientable surface; ``is_oriented`` says whether every
      interior edge is used once in each direction.
    """
    V, F = _check_arrays(V, F)
    n, m = len(V), len(F)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if n else 0.0
    referenced = np.zeros(n, bool)
    referenced[F.ravel()] = True
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    T = V[F]
    e = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]], axis=1)
    longest2 = (e**2).sum(axis=2).max(axis=1)
    area2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
    degenerate = rep | (area2 <= 1e-12 * longest2)

    Fg = F[~rep]
    mg = len(Fg)
    he = np.concatenate([Fg[:, [0, 1]], Fg[:, [1, 2]], Fg[:, [2, 0]]])  # directed half-edges
    und = np.sort(he, axis=1)
    if mg:
        # 1-D integer keys: much faster than np.unique(axis=0)
        ukey, ecount = np.unique(und[:, 0] * n + und[:, 1], return_counts=True)
        uedges = np.stack([ukey // n, ukey % n], axis=1)
        _, dcount = np.unique(he[:, 0] * n + he[:, 1], return_counts=True)
    else:
        uedges = np.zeros((0, 2), np.int64)
        ecount = dcount = np.zeros(0, np.int64)
    boundary = ecount == 1
    n_nm_edges = int((ecount > 2).sum())
    is_oriented = bool((dcount <= 1).all())

    # components over all faces (a repeated-index face still connects its vertices)
    _, labels = _components(n, np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1],
                                                                                  F[:, 2]]))
    comp_ids, comp = np.unique(labels[referenced], return_inverse=True)
    n_comp = len(comp_ids)
    comp_of = np.full(n, -1, np.int64)
    comp_of[referenced] = comp.ravel()

    # non-manifold vertices: count edge-connected fans of corners around each vertex
    n_nm_verts = 0
    if mg:
        cv = Fg.ravel()  # corner c = 3*f + k has vertex Fg[f, k]
        nxt = Fg[:, [1, 2, 0]].ravel()
        prv = Fg[:, [2, 0, 1]].ravel()
        corner = np.arange(3 * mg)
        key = np.concatenate([cv * n + nxt, cv * n + prv])
        cid = np.concatenate([corner, corner])
        o = np.argsort(key, kind="stable")
        key, cid = key[o], cid[o]
        same = key[1:] == key[:-1]
        _, clab = _components(3 * mg, cid[:-1][same], cid[1:][same])
        fans = np.unique(cv * (3 * mg) + clab)  # distinct (vertex, fan) pairs
        nfan = np.bincount(fans // (3 * mg), minlength=n)
        n_nm_verts = int((nfan > 1).sum())

    # Euler characteristic and boundary loops per component
    refg = np.zeros(n, bool)
    refg[Fg.ravel()] = True
    Vc = np.bincount(comp_of[refg], minlength=n_comp)
    Ec = np.bincount(comp_of[uedges[:, 0]], minlength=n_comp)
    Fc = np.bincount(comp_of[Fg[:, 0]], minlength=n_comp)
    chi_c = Vc - Ec + Fc
    bed = uedges[boundary]
    if len(bed):
        bverts = np.unique(bed)
        _, blab = _components(n, bed[:, 0], bed[:, 1])
        Eb = np.bincount(comp_of[bed[:, 0]], minlength=n_comp)
        Vb = np.bincount(comp_of[bverts], minlength=n_comp)
        _, first = np.unique(blab[bverts], return_index=True)  # one vertex per boundary graph part
        Cb = np.bincount(comp_of[bverts[first]], minlength=n_comp)
        b_c = Eb - Vb + Cb
    else:
        b_c = np.zeros(n_comp, np.int64)
    genus = None
    if n_nm_edges == 0 and n_nm_verts == 0:
        g2 = 2 - chi_c - b_c
        has_faces = Fc > 0
        if np.all(g2[has_faces] >= 0) and np.all(g2[has_faces] % 2 == 0):
            genus = int(g2[has_faces].sum() // 2)
    return MeshReport(
        n_vertices=n,
        n_faces=m,
        n_edges=len(uedges),
        n_components=n_comp,
        n_boundary_edges=int(boundary.sum()),
        n_boundary_loops=int(b_c.sum()),
        n_nonmanifold_edges=n_nm_edges,
        n_nonmanifold_vertices=n_nm_verts,
        n_unreferenced_vertices=int((~referenced).sum()),
        n_degenerate_faces=int(degenerate.sum()),
        euler_characteristic=int(chi_c.sum()),
        genus=genus,
        is_closed=bool(len(bed) == 0 and n_nm_edges == 0),
        is_manifold=bool(n_nm_edges == 0 and n_nm_verts == 0),
        is_oriented=is_oriented,
        bbox_diagonal=diag,
    )
