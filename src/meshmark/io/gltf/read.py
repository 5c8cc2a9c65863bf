"""Reading glTF/GLB: buffers and accessors (:class:`_Reader`, Draco included), then the scene's
triangle primitives as one :class:`~meshmark.io.core.Mesh` (:func:`load_gltf`). See
:mod:`meshmark.io.gltf`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from meshmark.errors import MeshmarkError, MeshmarkNote
from meshmark.io.core import Mesh, _fail, _finish, _Source
from meshmark.io.gltf.common import (
    _COMPONENT,
    _DRACO,
    _FAN,
    _INSTANCING,
    _MESHOPT,
    _NCOMP,
    _OTHER_MODES,
    _STRIP,
    _TRIANGLES,
    _data_uri,
    _from_float,
    _is_index,
    _is_relative,
    _local_matrix,
    _parse_container,
    _to_float,
    _triangles,
)

__all__ = ["load_gltf"]


# --- reading accessors -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    acc: dict
    dtype: np.dtype
    nc: int
    count: int
    buffer: int | None  # None: no buffer view (zeros, then sparse)
    offset: int  # absolute byte offset of element 0 in the buffer
    stride: int

    @property
    def esize(self) -> int:
        return self.nc * self.dtype.itemsize

    @property
    def normalized(self) -> bool:
        return bool(self.acc.get("normalized", False))


class _Reader:
    """Buffers and accessors of one parsed file (buffers loaded on first use, then cached)."""

    def __init__(self, path: Path, doc: dict, binc: bytes | None):
        self.path, self.doc, self.bin = path, doc, binc
        self.buffers: dict[int, bytes] = {}
        self.draco: dict[int, np.ndarray] = {}  # accessor → stored values decoded from Draco

    def fail(self, msg: str) -> MeshmarkError:
        return _fail(self.path, msg)

    def item(self, key: str, i, what: str) -> dict:
        arr = self.doc.get(key)
        arr = arr if isinstance(arr, list) else []
        if not _is_index(i) or i >= len(arr):
            raise self.fail(f"{what} refers to {key[:-1]} {i!r}, but the file has {len(arr)} {key}")
        if not isinstance(arr[i], dict):
            raise self.fail(f"{key[:-1]} {i} is not a JSON object")
        return arr[i]

    def int_of(self, d: dict, key: str, what: str, default=None) -> int:
        v = d.get(key, default)
        if not _is_index(v):
            raise self.fail(f"{what}: {key} is {v!r}, expected a non-negative integer")
        return v

    def buffer(self, i) -> bytes:
        if i in self.buffers:
            return self.buffers[i]
        b = self.item("buffers", i, "a buffer view")
        n = self.int_of(b, "byteLength", f"buffer {i}")
        uri = b.get("uri")
        if uri is None:
            if i != 0 or self.bin is None:
                raise self.fail(f"buffer {i} has no uri and there is no GLB binary chunk for it")
            data = self.bin
        elif not isinstance(uri, str):
            raise self.fail(f"buffer {i}: uri is not a string")
        elif uri.startswith("data:"):
            data = _data_uri(uri, self.path, f"buffer {i}")
        elif not _is_relative(uri):
            raise self.fail(f"buffer {i} refers to {uri[:60]!r}: only data: URIs and relative file "
                            "paths are read")
        else:
            f = self.path.parent / unquote(uri)
            try:
                data = f.read_bytes()
            except OSError as exc:
                raise self.fail(f"buffer {i}: cannot read {uri[:60]!r} ({exc.strerror or exc})") from None
        if len(data) < n:
            raise self.fail(f"buffer {i} is truncated: {len(data)} bytes, byteLength says {n}")
        self.buffers[i] = bytes(data[:n])
        return self.buffers[i]

    def view(self, v, what: str) -> tuple[int, int, int, int | None]:
        """(buffer, byteOffset, byteLength, byteStride) of buffer view ``v``, bounds checked."""
        bv = self.item("bufferViews", v, what)
        ext = bv.get("extensions")
        if isinstance(ext, dict) and any(k in ext for k in _MESHOPT):
            raise self.fail(f"buffer view {v} is compressed with EXT_meshopt_compression (not supported)")
        b = self.int_of(bv, "buffer", f"buffer view {v}")
        data = self.buffer(b)
        off = self.int_of(bv, "byteOffset", f"buffer view {v}", 0)
        length = self.int_of(bv, "byteLength", f"buffer view {v}")
        if off + length > len(data):
            raise self.fail(f"buffer view {v} (bytes {off}..{off + length}) overruns buffer {b} "
                            f"({len(data)} bytes)")
        stride = bv.get("byteStride")
        if stride is not None and (not _is_index(stride) or stride == 0):
            raise self.fail(f"buffer view {v}: byteStride is {stride!r}")
        return b, off, length, stride

    def layout(self, a, what: str) -> _Layout:
        acc = self.item("accessors", a, what)
        ct = acc.get("componentType")
        if ct not in _COMPONENT or isinstance(ct, bool):
            raise self.fail(f"accessor {a} has unsupported componentType {ct!r}")
        nc = _NCOMP.get(acc.get("type"))
        if nc is None:
            raise self.fail(f"accessor {a} has unknown type {acc.get('type')!r}")
        dtype = np.dtype(_COMPONENT[ct])
        count = self.int_of(acc, "count", f"accessor {a}")
        esize = nc * dtype.itemsize
        if acc.get("bufferView") is None:
            return _Layout(acc, dtype, nc, count, None, 0, esize)
        b, voff, vlen, stride = self.view(acc["bufferView"], f"accessor {a}")
        stride = esize if stride is None else stride
        if stride < esize:
            raise self.fail(f"accessor {a}: byteStride {stride} is smaller than its element ({esize} bytes)")
        aoff = self.int_of(acc, "byteOffset", f"accessor {a}", 0)
        need = aoff + (count - 1) * stride + esize if count else 0
        if need > vlen:
            raise self.fail(f"accessor {a} overruns buffer view {acc['bufferView']}: needs {need} bytes, "
                            f"the view has {vlen}")
        return _Layout(acc, dtype, nc, count, b, voff + aoff, stride)

    def _packed(self, part: dict, dtype: np.dtype, n: int, what: str) -> np.ndarray:
        b, voff, vlen, _ = self.view(part.get("bufferView"), what)
        off = self.int_of(part, "byteOffset", what, 0)
        if off + n * dtype.itemsize > vlen:
            raise self.fail(f"{what} overruns its buffer view")
        return np.frombuffer(self.buffers[b], dtype=dtype, count=n, offset=voff + off).copy()

    def read(self, a, what: str) -> np.ndarray:
        """Accessor ``a`` as an (count, ncomp) array of its stored type (sparse values applied)."""
        if a in self.draco:
            return self.draco[a]
        L = self.layout(a, what)
        if L.nc > 4 and L.dtype.itemsize < 4:
            raise self.fail(f"accessor {a}: matrices of 1- or 2-byte components are not supported")
        if L.buffer is None or L.count == 0:
            out = np.zeros((L.count, L.nc), L.dtype)
        else:
            out = np.ndarray((L.count, L.nc), L.dtype, buffer=self.buffers[L.buffer], offset=L.offset,
                             strides=(L.stride, L.dtype.itemsize)).copy()
        sp = L.acc.get("sparse")
        if sp is not None:
            w = f"accessor {a} sparse"
            if not isinstance(sp, dict) or not isinstance(sp.get("indices"), dict) \
                    or not isinstance(sp.get("values"), dict):
                raise self.fail(f"{w}: malformed sparse object")
            n = self.int_of(sp, "count", w)
            ict = sp["indices"].get("componentType")
            if ict not in (5121, 5123, 5125):
                raise self.fail(f"{w} indices: componentType {ict!r} is not an unsigned integer type")
            idx = self._packed(sp["indices"], np.dtype(_COMPONENT[ict]), n, f"{w} indices")
            vals = self._packed(sp["values"], L.dtype, n * L.nc, f"{w} values").reshape(n, L.nc)
            if n and int(idx.max()) >= L.count:
                raise self.fail(f"{w}: index {int(idx.max())} out of range (count {L.count})")
            out[idx.astype(np.int64)] = vals
        return out

    def decode_draco(self, m: int, p: int, prim: dict, ext: dict) -> None:
        where = f"mesh {m} primitive {p}"
        try:
            import DracoPy
        except ImportError:
            raise self.fail(f"{where} is Draco-compressed and DracoPy is not installed "
                            "(pip install DracoPy)") from None
        if not isinstance(ext, dict) or not isinstance(ext.get("attributes"), dict):
            raise self.fail(f"{where}: malformed {_DRACO} extension")
        b, off, length, _ = self.view(ext.get("bufferView"), f"{where} {_DRACO}")
        try:
            dm = DracoPy.decode(self.buffers[b][off : off + length])
            faces = np.asarray(dm.faces, dtype=np.int64).reshape(-1, 3)
        except Exception as exc:  # DracoPy raises its own types (and ValueError/RuntimeError)
            raise self.fail(f"{where}: cannot decode its Draco data ({type(exc).__name__}: {exc})") from None
        attrs = prim.get("attributes") or {}
        for sem, uid in ext["attributes"].items():
            a = attrs.get(sem)
            if a is None:
                raise self.fail(f"{where}: Draco attribute {sem} is not among the primitive's attributes")
            L = self.layout(a, f"{where} {sem}")
            att = dm.get_attribute_by_unique_id(uid) if isinstance(uid, int) else None
            if att is None:
                raise self.fail(f"{where}: the Draco data has no attribute with id {uid!r} ({sem})")
            d = np.asarray(att["data"])
            if d.size != L.count * L.nc:
                raise self.fail(f"{where}: Draco {sem} has {d.size} values, accessor {a} needs "
                                f"{L.count} × {L.nc}")
            d = d.reshape(L.count, L.nc)
            if d.dtype == L.dtype:
                self.draco[a] = d.copy()
            elif L.dtype.kind == "f" or d.dtype.kind in "iu":
                self.draco[a] = d.astype(L.dtype)
            else:
                self.draco[a] = _from_float(d, L.dtype, L.normalized, True, self.path, f"{where} {sem}")
        ia = prim.get("indices")
        if ia is None:
            raise self.fail(f"{where}: a Draco primitive must have indices")
        Li = self.layout(ia, f"{where} indices")
        if Li.count != faces.size:
            raise self.fail(f"{where}: Draco data has {faces.size} indices, accessor {ia} says {Li.count}")
        self.draco[ia] = faces.reshape(-1, 1).astype(Li.dtype)


# --- loading -------------------------------------------------------------------------------------------


@dataclass
class _Block:
    """One node's instance of one POSITION accessor: a run of consecutive Mesh vertices."""

    node: int
    mesh: int
    M: np.ndarray  # (4, 4) world transform of the node
    pos: int  # POSITION accessor
    start: int
    count: int
    stored: np.ndarray  # (count, 3) POSITION as stored (accessor type)
    prims: dict[int, np.ndarray] = field(default_factory=dict)  # primitive → local triangles


@dataclass(frozen=True, eq=False)
class _GltfSource(_Source):
    """What :func:`write_gltf` needs to write the asset back (private)."""

    container: str = "glb"
    doc: dict | None = None  # the JSON as parsed (never modified)
    reader: _Reader | None = None
    blocks: tuple[_Block, ...] = ()
    chunks: tuple = ()  # GLB chunks other than JSON and BIN, written back as they were
    pretty: bool = False
    notes: tuple[str, ...] = ()


def _scene_instances(R: _Reader) -> tuple[list[tuple[int, int, np.ndarray]], list[str]]:
    doc, notes = R.doc, []
    nodes = doc.get("nodes") if isinstance(doc.get("nodes"), list) else []
    scenes = doc.get("scenes") if isinstance(doc.get("scenes"), list) else []
    if doc.get("scene") is not None:
        roots = R.item("scenes", doc["scene"], "the default scene").get("nodes", [])
    elif scenes:
        roots = []
        for k in range(len(scenes)):
            roots += [r for r in R.item("scenes", k, "scenes").get("nodes", []) if r not in roots]
    else:
        kids = {c for nd in nodes if isinstance(nd, dict) for c in (nd.get("children") or [])
                if isinstance(c, int)}
        roots = [i for i in range(len(nodes)) if i not in kids]
    if not isinstance(roots, list):
        raise R.fail("scene nodes is not a list")
    out, seen = [], set()
    stack = [(r, np.eye(4), "a scene") for r in reversed(roots)]
    while stack:
        n, parent, what = stack.pop()
        node = R.item("nodes", n, what)
        if n in seen:
            raise R.fail(f"node {n} is reached twice (the node hierarchy must be a tree)")
        seen.add(n)
        M = parent @ _local_matrix(node, n, R.path)
        ext = node.get("extensions")
        if isinstance(ext, dict) and _INSTANCING in ext:
            raise R.fail(f"node {n} uses {_INSTANCING} (one node drawn many times): not supported")
        if node.get("mesh") is not None:
            R.item("meshes", node["mesh"], f"node {n}")
            if not np.linalg.cond(M[:3, :3]) < 1e12:
                notes.append(f"node {n} has a singular (e.g. zero-scale) transform: its mesh is ignored")
            else:
                out.append((n, node["mesh"], M))
            if node.get("skin") is not None:
                notes.append(f"node {n} is skinned: its rest pose (node transforms, no skinning) is read")
        kids = node.get("children") or []
        if not isinstance(kids, list):
            raise R.fail(f"node {n}: children is not a list")
        stack += [(c, M, f"node {n}") for c in reversed(kids)]
    return out, notes


def _blocks(R: _Reader, instances) -> tuple[list[_Block], list[str]]:
    blocks: dict[tuple, _Block] = {}
    notes, start, decoded = [], 0, set()
    for n, m, M in instances:
        prims = R.doc["meshes"][m].get("primitives")
        if not isinstance(prims, list):
            raise R.fail(f"mesh {m} has no primitives list")
        for p, prim in enumerate(prims):
            where = f"mesh {m} primitive {p}"
            if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
                raise R.fail(f"{where} is malformed (no attributes object)")
            mode = prim.get("mode", _TRIANGLES)
            if mode in _OTHER_MODES:
                notes.append(f"{where} ({_OTHER_MODES[mode]}) ignored: only triangles are read")
                continue
            if mode not in (_TRIANGLES, _STRIP, _FAN) or isinstance(mode, bool):
                raise R.fail(f"{where}: unknown primitive mode {mode!r}")
            pa = prim["attributes"].get("POSITION")
            if pa is None:
                notes.append(f"{where} has no POSITION and is ignored")
                continue
            ext = prim.get("extensions")
            draco = ext.get(_DRACO) if isinstance(ext, dict) else None
            if draco is not None and (m, p) not in decoded:
                R.decode_draco(m, p, prim, draco)
                decoded.add((m, p))
            key = (n, "draco", m, p) if draco is not None else (n, pa)
            blk = blocks.get(key)
            if blk is None:
                L = R.layout(pa, f"{where} POSITION")
                if L.nc != 3:
                    raise R.fail(f"{where}: POSITION accessor {pa} is {L.acc.get('type')}, not VEC3")
                blk = _Block(n, m, M, pa, start, L.count, R.read(pa, f"{where} POSITION"))
                blocks[key] = blk
                start += L.count
            ia = prim.get("indices")
            if ia is None:
                idx = np.arange(blk.count, dtype=np.int64)
            else:
                Li = R.layout(ia, f"{where} indices")
                if Li.nc != 1 or Li.dtype.kind != "u":
                    raise R.fail(f"{where}: indices accessor {ia} is not unsigned integer SCALAR")
                idx = R.read(ia, f"{where} indices").ravel().astype(np.int64)
            tris = _triangles(idx, mode, R.path, where)
            if tris.size and int(tris.max()) >= blk.count:
                raise R.fail(f"{where}: index {int(tris.max())} out of range (POSITION accessor {pa} has "
                             f"{blk.count} vertices)")
            blk.prims[p] = tris
    return list(blocks.values()), notes


def _world(blk: _Block, L: _Layout) -> np.ndarray:
    local = _to_float(blk.stored, L.dtype, L.normalized)
    return local @ blk.M[:3, :3].T + blk.M[:3, 3]


def _prim_attr(R: _Reader, blk: _Block, sem: str):
    accs = {R.doc["meshes"][blk.mesh]["primitives"][p]["attributes"].get(sem) for p in blk.prims}
    return accs.pop() if len(accs) == 1 else None


def _vertex_attributes(R: _Reader, blocks: list[_Block]) -> dict[str, np.ndarray]:
    out = {}
    for sem, name in (("NORMAL", "normal"), ("TEXCOORD_0", "uv"), ("COLOR_0", "color")):
        parts = []
        for blk in blocks:
            a = _prim_attr(R, blk, sem)
            if a is None:
                break
            L = R.layout(a, f"mesh {blk.mesh} {sem}")
            if L.count != blk.count or L.nc > 4:
                break
            x = _to_float(R.read(a, f"mesh {blk.mesh} {sem}"), L.dtype, L.normalized)
            if sem == "NORMAL":
                if L.nc != 3:
                    break
                x = x @ np.linalg.inv(blk.M[:3, :3])  # inverse transpose, row vectors
                ln = np.linalg.norm(x, axis=1, keepdims=True)
                x = np.divide(x, ln, out=np.zeros_like(x), where=ln > 0)
            elif sem == "TEXCOORD_0":
                if L.nc != 2:
                    break
                x = np.stack([x[:, 0], 1.0 - x[:, 1]], axis=1)
            elif L.nc not in (3, 4):
                break
            elif L.nc == 3:
                x = np.concatenate([x, np.ones((len(x), 1))], axis=1)
            parts.append(x)
        else:
            if parts:
                arr = np.concatenate(parts)
                if name == "color" and np.all(arr[:, 3] == 1.0):
                    arr = arr[:, :3]
                out[name] = arr
    return out


def load_gltf(path, data: bytes) -> Mesh:
    """Load a ``.gltf``/``.glb`` file's scene as one triangle mesh (see :mod:`meshmark.io.gltf`)."""
    path = Path(path)
    try:
        return _load(path, data)
    except MeshmarkError:
        raise
    except Exception as exc:  # safety net: corrupt JSON of a shape the checks did not anticipate
        raise _fail(path, f"malformed glTF file ({type(exc).__name__}: {exc})") from None


def _load(path: Path, data: bytes) -> Mesh:
    container, doc, binc, extra, pretty = _parse_container(path, data)
    R = _Reader(path, doc, binc)
    instances, notes = _scene_instances(R)
    blocks, notes2 = _blocks(R, instances)
    notes += notes2
    if not blocks or not any(len(t) for b in blocks for t in b.prims.values()):
        why = f" ({notes[0]}{' …' if len(notes) > 1 else ''})" if notes else ""
        raise _fail(path, f"no triangles in the scene{why}")
    V = np.concatenate([_world(b, R.layout(b.pos, "POSITION")) for b in blocks])
    F = np.concatenate([t + b.start for b in blocks for t in b.prims.values()])
    attrs = _vertex_attributes(R, blocks)
    if notes:
        more = f" (and {len(notes) - 3} more)" if len(notes) > 3 else ""
        warnings.warn(f"{path}: {'; '.join(notes[:3])}{more}", MeshmarkNote, stacklevel=5)

    def make(V0, counts, flat):
        return _GltfSource(f"gltf-{container}", str(path), V0, counts, flat, raw=data, container=container,
                           doc=doc, reader=R, blocks=tuple(blocks), chunks=extra, pretty=pretty,
                           notes=tuple(notes))

    return _finish(path, container, V, np.full(len(F), 3), F.ravel(), attrs, make)
