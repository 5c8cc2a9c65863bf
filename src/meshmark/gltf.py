"""glTF 2.0 (``.gltf``) and GLB (``.glb``) mesh I/O that writes the same asset back with new positions.

Read
----
The surface is the triangle primitives of the scene: the default scene (``scene``), else the roots of
every scene, else every node without a parent. Node transforms (``matrix`` or TRS, static values: no
animation, skinning or morph weights are evaluated) are composed down the hierarchy. Every *primitive
instance* contributes its whole POSITION accessor in world coordinates (float64) to
:attr:`~meshmark.mesh.Mesh.vertices`, in scene order; faces are its indices offset into that
concatenation (non-indexed primitives: consecutive triples; strips and fans are converted to
triangles). Vertices are not welded: a UV seam stays several vertices. Primitives of one node that
share one POSITION accessor share one vertex block. A mesh used by several nodes gives one block per
node (the Cesium milk truck's two wheels are 2 × 586 vertices). ``vertex_attributes`` holds
``"normal"`` (world frame, unit), ``"uv"`` (TEXCOORD_0 with v flipped to 1 − v, the OBJ/PLY
convention, so the generic writers write usable texture coordinates) and ``"color"`` (COLOR_0 as
floats in [0, 1]) when every block has exactly one accessor for it.

Accessors are read as the spec says: byteStride of interleaved buffer views, accessor byteOffset,
sparse substitution, every component type and ``normalized`` (so KHR_mesh_quantization files read
correctly), GLB binary chunks, ``data:`` URIs and relative files beside a ``.gltf``.
KHR_draco_mesh_compression primitives are decoded with DracoPy.

Refused (one-line :class:`~meshmark.errors.MeshmarkError` naming the file): bytes that are not glTF
2.0 JSON or GLB, truncated GLB chunks or buffers, indices out of range (JSON or index data), buffer
views or accessors that overrun their buffer, unknown component types, non-local URIs (``http:`` …),
EXT_meshopt_compression (compressed buffer views we cannot decode) and EXT_mesh_gpu_instancing on a
node (one node would be many surfaces), a scene without triangles. Points and lines primitives, and
meshes under a singular (zero-scale, i.e. hidden) transform, are ignored with a warning.

Written back
------------
:func:`write_gltf` with a mesh loaded from glTF keeps the JSON as parsed and every buffer byte, and
changes only what the new positions require:

* each moved vertex's POSITION is mapped back to its primitive's local frame (inverse of the node's
  world transform), cast to the accessor's component type (float32; quantized integer types are
  rounded, refused when out of range) and patched into the buffer at its element's bytes (byteStride
  respected: interleaved neighbours keep their bytes); unmoved vertices keep their exact bytes; the
  accessor's min/max are updated;
* NORMAL of moved vertices is updated by default: the file's own (authored) normal is turned by
  the rotation taking the area-weighted normal of the original surface there to that of the moved
  one (copies of one point with the same original normal, e.g. a UV seam, share one sum; hard edges
  keep their split), so smoothing groups and hand-edited normals survive and a tilted surface
  tilts its normals with it; ``recompute_normals=False`` keeps the stored normals. Tangents are kept;
* an accessor that cannot be patched in place keeps its old bytes and is pointed at a new buffer view
  holding its full data: a sparse accessor (written dense), one without a buffer view, one whose
  bytes are also used by another accessor or buffer view;
* when a POSITION (or NORMAL) accessor is used by instances whose new local positions differ (a mesh
  instanced by two nodes and marked differently, or used by a primitive that is not read, such as
  lines or a node outside the scene), the first instance keeps the accessor and each other variant
  gets a new accessor; nodes that need other accessors get a copy of their mesh (same primitives,
  materials, attributes), so every instance shows exactly its marked positions and everything that
  was not read keeps its meaning;
* a Draco-compressed primitive whose positions change is written back uncompressed: its decoded
  attributes and indices go to new plain buffer views and the extension is dropped from it (and
  from ``extensionsUsed``/``extensionsRequired`` when no primitive uses it any more). The old
  compressed buffer view stays, unreferenced;
* GLB in → GLB out, ``.gltf`` in → ``.gltf`` out (the other container also works). New bytes go at
  the end of the GLB binary chunk (buffer 0); in a ``.gltf`` every changed buffer and the new data
  are embedded as ``data:`` URIs, so the input's ``.bin`` is never touched. Unchanged relative URIs
  (buffers, images) are rewritten relative to the output's folder. Unknown GLB chunks, extensions,
  extras, animations, skins, cameras, materials, textures and images are kept as they are.

An unchanged mesh is written back byte-identical (same container, and the same folder when the file
refers to relative URIs). A mesh that did not come from glTF is written as a minimal valid glTF/GLB:
one node, one triangle primitive with float32 POSITION, uint32 indices and, where the mesh has them,
NORMAL and COLOR_0 (no material: UVs without a texture are left out); float64 positions are rounded
to float32.
"""

from __future__ import annotations

import base64
import copy
import json
import os
import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote, unquote, unquote_to_bytes

import numpy as np

from meshmark.errors import MeshmarkError, MeshmarkNote
from meshmark.mesh import Mesh, _colors_u8, _fail, _finish, _Source

__all__ = ["load_gltf", "write_gltf"]

_MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942
_COMPONENT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_OTHER_MODES = {0: "points", 1: "lines", 2: "line loop", 3: "line strip"}
_DRACO = "KHR_draco_mesh_compression"
_MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
_INSTANCING = "EXT_mesh_gpu_instancing"
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]+:")  # two letters at least: "C:" is a drive


# --- container and helpers -------------------------------------------------------------------------


def _is_index(i) -> bool:
    return isinstance(i, int) and not isinstance(i, bool) and i >= 0


def _obj(x) -> dict:
    return x if isinstance(x, dict) else {}


def _arr(x) -> list:
    return x if isinstance(x, list) else []


def _parse_container(path, data: bytes):
    """(container, JSON dict, BIN chunk or None, other chunks, pretty-printed?)."""
    if data[:4] == _MAGIC:
        if len(data) < 12:
            raise _fail(path, f"truncated GLB: {len(data)} bytes, the header alone is 12")
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2:
            raise _fail(path, f"GLB version {version} is not supported (only glTF 2.0)")
        if length > len(data):
            raise _fail(path, f"truncated GLB: header says {length} bytes, file has {len(data)}")
        chunks, off = [], 12
        while off < length:
            if off + 8 > length:
                raise _fail(path, f"truncated GLB: chunk header at byte {off} is cut off")
            clen, ctype = struct.unpack_from("<II", data, off)
            if off + 8 + clen > length:
                raise _fail(path, f"truncated GLB: chunk {len(chunks)} needs {clen} bytes at byte "
                                  f"{off + 8}, the file ends at {length}")
            chunks.append((ctype, data[off + 8 : off + 8 + clen]))
            off += 8 + clen
        if not chunks or chunks[0][0] != _JSON_CHUNK:
            raise _fail(path, "malformed GLB: the first chunk is not the JSON chunk")
        text, container = chunks[0][1], "glb"
        binc = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _BIN_CHUNK else None
        extra = tuple(c for k, c in enumerate(chunks) if k and not (k == 1 and binc is not None))
    else:
        if data.lstrip()[:1] not in (b"{", b"\xef"):
            raise _fail(path, "not a glTF or GLB file (neither the 'glTF' magic nor a JSON object)")
        text, container, binc, extra = data, "gltf", None, ()
    try:
        doc = json.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise _fail(path, "malformed glTF: the JSON is not UTF-8 text") from None
    except ValueError as exc:
        raise _fail(path, f"malformed glTF JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise _fail(path, "not a glTF file (the JSON is not an object)")
    asset = doc.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str):
        raise _fail(path, "not a glTF file (no asset.version in the JSON)")
    if not version.startswith("2."):
        raise _fail(path, f"glTF version {version!r} is not supported (only 2.x)")
    pretty = b"\n" in text.strip()
    return container, doc, binc, extra, pretty


def _glb_bytes(doc: dict, binc: bytes | None, extra=()) -> bytes:
    j = json.dumps(doc, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    j += b" " * (-len(j) % 4)
    parts = [struct.pack("<II", len(j), _JSON_CHUNK), j]
    if binc is not None:
        b = bytes(binc) + b"\0" * (-len(binc) % 4)
        parts += [struct.pack("<II", len(b), _BIN_CHUNK), b]
    for ctype, c in extra:
        parts += [struct.pack("<II", len(c), ctype), c]
    body = b"".join(parts)
    return _MAGIC + struct.pack("<II", 2, 12 + len(body)) + body


def _json_bytes(doc: dict, pretty: bool) -> bytes:
    if pretty:
        return (json.dumps(doc, ensure_ascii=False, indent=2) + "\n").encode("utf-8")
    return json.dumps(doc, ensure_ascii=False, separators=(",", ":")).encode("utf-8")


def _data_uri(uri: str, path, what: str) -> bytes:
    head, sep, payload = uri.partition(",")
    if not sep:
        raise _fail(path, f"{what}: malformed data: URI (no comma)")
    if head.endswith(";base64"):
        try:
            return base64.b64decode(payload)
        except ValueError:
            raise _fail(path, f"{what}: malformed base64 in data: URI") from None
    return unquote_to_bytes(payload)


def _to_data_uri(data: bytes, old_uri=None) -> str:
    mime = "application/octet-stream"
    if isinstance(old_uri, str) and old_uri.startswith("data:"):
        mime = old_uri[5:].split(",", 1)[0].split(";", 1)[0] or mime
    return f"data:{mime};base64," + base64.b64encode(bytes(data)).decode("ascii")


def _is_relative(uri) -> bool:
    return isinstance(uri, str) and not uri.startswith("data:") and not _SCHEME.match(uri) \
        and not uri.startswith("/")


def _to_float(x: np.ndarray, dtype: np.dtype, normalized: bool) -> np.ndarray:
    """Stored values → float64 (dequantized for normalized integer types, as the spec says)."""
    y = x.astype(np.float64)
    if dtype.kind in "iu" and normalized:
        y = y / np.iinfo(dtype).max
        if dtype.kind == "i":
            y = np.maximum(y, -1.0)
    return y


def _from_float(y: np.ndarray, dtype: np.dtype, normalized: bool, clip: bool, path, what: str):
    """float64 → stored values (float32, or rounded integers; refused when not representable)."""
    if dtype.kind == "f":
        with np.errstate(over="ignore"):
            out = y.astype(dtype)
        if not np.all(np.isfinite(out)):
            raise _fail(path, f"{what}: new values overflow float32")
        return out
    info = np.iinfo(dtype)
    z = y * info.max if normalized else y
    z = np.round(z)
    lo = -info.max if (normalized and dtype.kind == "i") else info.min
    if clip:
        z = np.clip(z, lo, info.max)
    elif z.size and (z.min() < lo or z.max() > info.max):
        raise _fail(path, f"{what}: new values fall outside the range of the quantized accessor "
                          f"({dtype.name}{', normalized' if normalized else ''})")
    return z.astype(dtype)


def _local_matrix(node: dict, n: int, path) -> np.ndarray:
    try:
        if "matrix" in node:
            m = np.array(node["matrix"], dtype=np.float64)
            if m.shape != (16,):
                raise ValueError
            M = m.reshape(4, 4).T  # column-major
        else:
            t = np.array(node.get("translation", [0, 0, 0]), dtype=np.float64)
            q = np.array(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
            s = np.array(node.get("scale", [1, 1, 1]), dtype=np.float64)
            if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
                raise ValueError
            nq = np.linalg.norm(q)
            if not nq > 0:
                raise ValueError
            x, y, z, w = q / nq
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            M = np.eye(4)
            M[:3, :3] = R * s[None, :]
            M[:3, 3] = t
    except (TypeError, ValueError):
        raise _fail(path, f"node {n} has a malformed matrix/translation/rotation/scale") from None
    if not np.all(np.isfinite(M)):
        raise _fail(path, f"node {n} has a non-finite transform")
    return M


def _triangles(idx: np.ndarray, mode: int, path, where: str) -> np.ndarray:
    k = len(idx)
    if mode == _TRIANGLES:
        if k % 3:
            raise _fail(path, f"{where}: {k} indices is not a multiple of 3")
        return idx.reshape(-1, 3)
    if k < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(k - 2)
    if mode == _STRIP:  # spec: {v_i, v_{i+(1+i%2)}, v_{i+(2-i%2)}}
        T = np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
    else:  # fan: {v_{i+1}, v_{i+2}, v_0}
        T = np.stack([idx[i + 1], idx[i + 2], np.full(k - 2, idx[0])], axis=1)
    keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])  # strip joins
    return T[keep]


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
    """Load a ``.gltf``/``.glb`` file's scene as one triangle mesh (see the module docstring)."""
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


# --- writing back ----------------------------------------------------------------------------------------


@dataclass
class _Unit:
    """New stored data of one accessor as one node instance needs it."""

    acc: int
    node: int
    mesh: int
    prims: tuple[int, ...]
    sem: str
    data: np.ndarray


def _accessor_refs(doc: dict) -> dict[int, list[tuple]]:
    """Every place the JSON names an accessor (that meshmark knows of)."""
    refs: dict[int, list[tuple]] = {}

    def add(a, ref):
        if _is_index(a):
            refs.setdefault(a, []).append(ref)

    for m, mesh in enumerate(_arr(doc.get("meshes"))):
        for p, prim in enumerate(_arr(_obj(mesh).get("primitives"))):
            prim = _obj(prim)
            for sem, a in _obj(prim.get("attributes")).items():
                add(a, ("attr", m, p, sem))
            add(prim.get("indices"), ("indices", m, p))
            for t, tgt in enumerate(_arr(prim.get("targets"))):
                for sem, a in _obj(tgt).items():
                    add(a, ("target", m, p, t, sem))
    for s, skin in enumerate(_arr(doc.get("skins"))):
        add(_obj(skin).get("inverseBindMatrices"), ("skin", s))
    for k, anim in enumerate(_arr(doc.get("animations"))):
        for j, smp in enumerate(_arr(_obj(anim).get("samplers"))):
            add(_obj(smp).get("input"), ("anim", k, j))
            add(_obj(smp).get("output"), ("anim", k, j))
    for n, node in enumerate(_arr(doc.get("nodes"))):
        ext = _obj(_obj(node).get("extensions"))
        for sem, a in _obj(_obj(ext.get(_INSTANCING)).get("attributes")).items():
            add(a, ("instancing", n, sem))
    return refs


def _view_refs_outside_accessors(doc) -> set[int]:
    """Buffer views named anywhere but an accessor's own ``bufferView`` (images, Draco, sparse …)."""
    out: set[int] = set()

    def walk(x, top_accessor=False):
        if isinstance(x, dict):
            for k, v in x.items():
                if k == "bufferView" and _is_index(v) and not top_accessor:
                    out.add(v)
                else:
                    walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    for k, v in doc.items():
        if k == "accessors" and isinstance(v, list):
            for acc in v:
                walk(acc, top_accessor=True)
        else:
            walk(v)
    return out


class _Writer:
    def __init__(self, src: _GltfSource, path: Path):
        self.src, self.R, self.path = src, src.reader, path
        self.doc = copy.deepcopy(src.doc)
        self.doc.setdefault("accessors", [])
        self.patched: dict[int, bytearray] = {}  # buffer → patched copy
        self.fresh: dict[int, np.ndarray] = {}  # accessor → data for a new buffer view
        self.cover: dict[int, np.ndarray] = {}
        self.refs = _accessor_refs(src.doc)

    def fail(self, msg):
        return _fail(self.path, msg)

    def _coverage(self, b: int) -> np.ndarray:
        """How many accessors / non-accessor buffer views use each byte of buffer ``b``."""
        if b in self.cover:
            return self.cover[b]
        doc, R = self.src.doc, self.R
        cnt = np.zeros(len(R.buffer(b)), np.uint16)
        views = doc.get("bufferViews") or []
        outside = _view_refs_outside_accessors(doc)
        acc_views = set()
        for c, acc in enumerate(doc.get("accessors") or []):
            v = (acc or {}).get("bufferView")
            if not _is_index(v) or v >= len(views) or (views[v] or {}).get("buffer") != b:
                continue
            acc_views.add(v)
            try:
                L = R.layout(c, f"accessor {c}")
            except MeshmarkError:
                outside.add(v)  # unreadable: treat its whole view as used
                continue
            if L.count:
                end = L.offset + (L.count - 1) * L.stride + 1
                for k in range(L.esize):
                    cnt[L.offset + k : end + k : L.stride] += 1
        for v, bv in enumerate(views):
            if isinstance(bv, dict) and bv.get("buffer") == b and (v not in acc_views or v in outside):
                off = bv.get("byteOffset", 0)
                if _is_index(off) and _is_index(bv.get("byteLength")):
                    cnt[off : off + bv["byteLength"]] += 1
        self.cover[b] = cnt
        return cnt

    def _exclusive(self, L: _Layout) -> bool:
        cnt = self._coverage(L.buffer)
        end = L.offset + (L.count - 1) * L.stride + 1
        return all(not (cnt[L.offset + k : end + k : L.stride] > 1).any() for k in range(L.esize))

    def _minmax(self, a: int, data: np.ndarray, force: bool) -> None:
        acc = self.doc["accessors"][a]
        if not len(data):
            return
        conv = float if data.dtype.kind == "f" else int
        for key, f in (("min", np.min), ("max", np.max)):
            if force or key in acc:
                acc[key] = [conv(x) for x in f(data, axis=0)]

    def set_data(self, a: int, new: np.ndarray, old: np.ndarray, force_minmax: bool) -> None:
        """Accessor ``a`` holds ``new`` from now on: patched in place when it can be, else re-pointed."""
        if a not in self.fresh:
            L = self.R.layout(a, f"accessor {a}")
            if L.buffer is not None and L.acc.get("sparse") is None and self._exclusive(L):
                if L.buffer not in self.patched:
                    self.patched[L.buffer] = bytearray(self.R.buffer(L.buffer))
                view = np.ndarray((L.count, L.nc), L.dtype, buffer=self.patched[L.buffer],
                                  offset=L.offset, strides=(L.stride, L.dtype.itemsize))
                rows = np.flatnonzero(np.any(new != old, axis=1))
                view[rows] = new[rows]
                self._minmax(a, new, force_minmax)
                return
        self.fresh[a] = new
        self._minmax(a, new, force_minmax)

    def new_accessor(self, a: int, data: np.ndarray, force_minmax: bool) -> int:
        acc = copy.deepcopy(self.doc["accessors"][a])
        for k in ("bufferView", "byteOffset", "sparse"):
            acc.pop(k, None)
        self.doc["accessors"].append(acc)
        a2 = len(self.doc["accessors"]) - 1
        self.fresh[a2] = data
        self._minmax(a2, data, force_minmax)
        return a2

    def decompress(self, m: int, p: int) -> None:
        prim = self.doc["meshes"][m]["primitives"][p]
        ext = prim["extensions"].pop(_DRACO)
        if not prim["extensions"]:
            del prim["extensions"]
        for sem in ext["attributes"]:
            a = prim["attributes"][sem]
            self.fresh[a] = self.R.draco[a]
        self.fresh[prim["indices"]] = self.R.draco[prim["indices"]]

    def _indices_role(self, a: int) -> bool:
        return any(r[0] == "indices" for r in self.refs.get(a, ()))

    def finish(self, fmt: str) -> bytes:
        doc, R, src = self.doc, self.R, self.src
        glb = fmt == "glb"
        buffers = doc.setdefault("buffers", [])
        new = bytearray()
        if glb and not buffers:
            buffers.append({"byteLength": 0})
        elif glb:
            new = self.patched.get(0) or bytearray(R.buffer(0))
        target = 0 if glb else len(buffers)
        views = doc.setdefault("bufferViews", [])
        for a, data in self.fresh.items():
            new += b"\0" * (-len(new) % 4)
            nc, isz = data.shape[1], data.dtype.itemsize
            idx = self._indices_role(a)
            stride = nc * isz if idx else -(-nc * isz // 4) * 4
            out = np.zeros(len(data) * stride, np.uint8)
            if len(data):
                np.ndarray(data.shape, data.dtype, buffer=out, strides=(stride, isz))[:] = data
            bv = {"buffer": target, "byteOffset": len(new), "byteLength": int(out.size),
                  "target": _ELEMENT_ARRAY_BUFFER if idx else _ARRAY_BUFFER}
            if not idx and stride != nc * isz:
                bv["byteStride"] = stride
            new += out.tobytes()
            views.append(bv)
            acc = doc["accessors"][a]
            for k in ("byteOffset", "sparse"):
                acc.pop(k, None)
            acc["bufferView"] = len(views) - 1
        if not views:
            del doc["bufferViews"]
        src_dir = Path(src.path).parent
        out_dir = Path(self.path).parent
        for i, b in enumerate(buffers):
            if glb and i == 0:
                b.pop("uri", None)
                b["byteLength"] = len(new)
            elif i in self.patched or b.get("uri") is None:
                data = self.patched.get(i) or R.buffer(i)
                b["uri"] = _to_data_uri(data, b.get("uri"))
                b["byteLength"] = len(data)
            else:
                b["uri"] = _repoint(b["uri"], src_dir, out_dir)
        if not glb and self.fresh:
            buffers.append({"byteLength": len(new), "uri": _to_data_uri(new)})
        for img in doc.get("images") or []:
            if isinstance(img, dict) and _is_relative(img.get("uri")):
                img["uri"] = _repoint(img["uri"], src_dir, out_dir)
        if glb:
            return _glb_bytes(doc, new, src.chunks if src.container == "glb" else ())
        return _json_bytes(doc, src.pretty)


def _same_dir(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def _repoint(uri: str, src_dir: Path, out_dir: Path) -> str:
    if not _is_relative(uri) or _same_dir(src_dir, out_dir):
        return uri
    target = os.path.abspath(os.path.join(src_dir, unquote(uri)))
    try:
        rel = os.path.relpath(target, os.path.abspath(out_dir))
    except ValueError:  # another drive (Windows)
        return Path(target).as_uri()
    return quote(rel.replace(os.sep, "/"), safe="/")


def _has_relative_uris(doc: dict) -> bool:
    return any(isinstance(x, dict) and _is_relative(x.get("uri"))
               for key in ("buffers", "images") for x in (doc.get(key) or []))


def _normals(R: _Reader, blk: _Block, Vb: np.ndarray, V0b: np.ndarray, moved: np.ndarray, a: int,
             prims, path):
    """NORMAL accessor ``a`` with the normals of moved vertices updated (module docstring).

    The file's own (authored) normal of a moved vertex is turned by the rotation that takes the
    area-weighted normal of the original surface there to that of the marked surface: where the
    geometry barely changes the authored normal barely changes — smoothing groups, hard edges and
    artist tweaks survive — and where it tilts, the normal tilts with it. (Replacing authored
    normals by computed ones changed the Duck's by up to 52° after a 1e-6 move.)
    """
    L = R.layout(a, f"mesh {blk.mesh} NORMAL")
    old = R.read(a, f"mesh {blk.mesh} NORMAL")
    F = np.concatenate([blk.prims[p] for p in prims])
    # copies of one point with one original normal (a UV seam) share their sum; a hard edge does not
    pos = blk.stored + 0 if blk.stored.dtype.kind == "f" else blk.stored  # -0.0 → 0.0
    key = np.concatenate([np.ascontiguousarray(pos).view(np.uint8).reshape(blk.count, -1),
                          np.ascontiguousarray(old).view(np.uint8).reshape(blk.count, -1)], axis=1)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    A = blk.M[:3, :3]

    def computed(P):
        T = P[F]
        fn = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])  # |fn| = 2 × area: area-weighted
        g = np.zeros((inv.max() + 1, 3))
        for k in range(3):
            for c in range(3):
                g[:, c] += np.bincount(inv[F[:, k]], weights=fn[:, c], minlength=len(g))
        loc = np.sign(np.linalg.det(A)) * (g[inv] @ A)  # Aᵀ n, row vectors: to the local frame
        ln = np.linalg.norm(loc, axis=1)
        return loc / np.maximum(ln, 1e-300)[:, None], ln > 0

    u, ok_u = computed(V0b)
    w, ok_w = computed(Vb)
    n = _to_float(old, L.dtype, L.normalized)
    # Rodrigues, the rotation u → w applied to n (u, w unit; c = cos of the angle between them)
    v = np.cross(u, w)
    c = np.einsum("ij,ij->i", u, w)
    turned = (n * c[:, None] + np.cross(v, n)
              + v * (np.einsum("ij,ij->i", v, n) / np.maximum(1.0 + c, 1e-12))[:, None])
    ln = np.linalg.norm(turned, axis=1)
    sel = moved & ok_u & ok_w & (c > -0.999) & (ln > 0)
    new = old.copy()
    if sel.any():
        new[sel] = _from_float(turned[sel] / ln[sel, None], L.dtype, L.normalized, True, path,
                               f"mesh {blk.mesh} NORMAL")
    return new


def _write_back(mesh: Mesh, path: Path, fmt: str, recompute_normals: bool) -> bytes:
    src: _GltfSource = mesh.source
    R, V = src.reader, mesh.vertices
    moved = np.any(V != src.vertices, axis=1)
    if not moved.any() and fmt == src.container and (
            _same_dir(Path(src.path).parent, path.parent) or not _has_relative_uris(src.doc)):
        return src.raw
    W = _Writer(src, path)
    units: list[_Unit] = []
    for blk in src.blocks:
        L = R.layout(blk.pos, "POSITION")
        sl = slice(blk.start, blk.start + blk.count)
        mv, Vb = moved[sl], V[sl]
        data = blk.stored
        prims = tuple(blk.prims)
        if mv.any():
            A, t = blk.M[:3, :3], blk.M[:3, 3]
            if not np.linalg.cond(A) < 1e12:
                raise _fail(path, f"node {blk.node} has a singular transform: the moved vertices of mesh "
                                  f"{blk.mesh} cannot be written back")
            local = np.linalg.solve(A, (Vb[mv] - t).T).T
            data = data.copy()
            data[mv] = _from_float(local, L.dtype, L.normalized, False, path,
                                   f"mesh {blk.mesh} POSITION accessor {blk.pos}")
        units.append(_Unit(blk.pos, blk.node, blk.mesh, prims, "POSITION", data))
        if not recompute_normals:
            continue
        groups: dict[int, list[int]] = {}
        for p in prims:
            a = src.doc["meshes"][blk.mesh]["primitives"][p]["attributes"].get("NORMAL")
            if a is not None:
                groups.setdefault(a, []).append(p)
        for a, ps in groups.items():
            Ln = R.layout(a, f"mesh {blk.mesh} NORMAL")
            if Ln.count != blk.count or Ln.nc != 3:
                continue  # not per vertex of this block: left as it is
            nd = (_normals(R, blk, Vb, src.vertices[sl], mv, a, ps, path) if mv.any()
                  else R.read(a, "NORMAL"))
            units.append(_Unit(a, blk.node, blk.mesh, tuple(ps), "NORMAL", nd))

    by_acc: dict[int, list[_Unit]] = {}
    for u in units:
        by_acc.setdefault(u.acc, []).append(u)
    orig = {a: R.read(a, f"accessor {a}") for a in by_acc}
    changed = [a for a, us in by_acc.items() if any(not np.array_equal(u.data, orig[a]) for u in us)]
    # a Draco primitive any of whose attributes changes is written back uncompressed (before any copy)
    draco_left, decompressed = False, False
    for m, mesh_j in enumerate(_arr(W.doc.get("meshes"))):
        for p, prim in enumerate(_arr(_obj(mesh_j).get("primitives"))):
            ext = _obj(_obj(prim).get("extensions")).get(_DRACO)
            if ext is not None and any(prim["attributes"].get(s) in changed for s in ext["attributes"]) \
                    and all(prim["attributes"].get(s) in R.draco for s in ext["attributes"]):
                W.decompress(m, p)
                decompressed = True
            else:
                draco_left = draco_left or ext is not None
    if decompressed and not draco_left:
        for key in ("extensionsUsed", "extensionsRequired"):
            if _DRACO in (W.doc.get(key) or []):
                W.doc[key] = [e for e in W.doc[key] if e != _DRACO]
                if not W.doc[key]:
                    del W.doc[key]

    covered = {(u.node, u.mesh, p, u.sem) for u in units for p in u.prims}
    mesh_nodes: dict[int, list[int]] = {}
    for n, node in enumerate(src.doc.get("nodes") or []):
        if isinstance(node, dict) and _is_index(node.get("mesh")):
            mesh_nodes.setdefault(node["mesh"], []).append(n)

    def others(a: int) -> bool:
        """Is accessor ``a`` used anywhere that was not read (so it must keep its meaning)?"""
        for ref in W.refs.get(a, ()):
            if ref[0] != "attr" or not mesh_nodes.get(ref[1]):
                return True
            if any((n, ref[1], ref[2], ref[3]) not in covered for n in mesh_nodes[ref[1]]):
                return True
        return False

    remap: dict[int, dict[tuple[int, str], int]] = {}  # node → {(primitive, semantic): new accessor}
    for a in changed:
        us = by_acc[a]
        variants: dict[bytes, list[_Unit]] = {}
        for u in us:
            variants.setdefault(u.data.tobytes(), []).append(u)
        keep = orig[a] if others(a) else us[0].data
        force = any(u.sem == "POSITION" for u in us)
        if not np.array_equal(keep, orig[a]):
            W.set_data(a, keep, orig[a], force)
        for key, vus in variants.items():
            if key == keep.tobytes():
                continue
            a2 = W.new_accessor(a, vus[0].data, force)
            for u in vus:
                for p in u.prims:
                    remap.setdefault(u.node, {})[(p, u.sem)] = a2
    for m in sorted({src.doc["nodes"][n]["mesh"] for n in remap}):
        groups: dict[frozenset, list[int]] = {}
        for n in mesh_nodes[m]:
            groups.setdefault(frozenset(remap.get(n, {}).items()), []).append(n)
        in_place = frozenset() not in groups  # no node keeps the mesh as it is: the first group takes it
        for rm, ns in groups.items():
            if not rm:
                continue
            if in_place:
                target, in_place = W.doc["meshes"][m], False
            else:
                target = copy.deepcopy(W.doc["meshes"][m])
                W.doc["meshes"].append(target)
                for n in ns:
                    W.doc["nodes"][n]["mesh"] = len(W.doc["meshes"]) - 1
            for (p, sem), a2 in rm:
                target["primitives"][p]["attributes"][sem] = a2
    return W.finish(fmt)


def _write_new(mesh: Mesh, path: Path, fmt: str) -> bytes:
    """A minimal glTF/GLB of a mesh that did not come from glTF (module docstring)."""
    with np.errstate(over="ignore"):
        V = mesh.vertices.astype("<f4")
    if not np.all(np.isfinite(V)):
        raise _fail(path, "vertex positions overflow float32 (glTF stores float32 positions)")
    blob, views, accs, attrs = bytearray(), [], [], {}

    def add(arr, ctype, typ, target, normalized=False, minmax=False):
        arr = np.ascontiguousarray(arr)
        nc = 1 if arr.ndim == 1 else arr.shape[1]
        isz = arr.dtype.itemsize
        stride = nc * isz if target == _ELEMENT_ARRAY_BUFFER else -(-nc * isz // 4) * 4
        out = np.zeros(len(arr) * stride, np.uint8)
        dst = np.ndarray((len(arr), nc), arr.dtype, buffer=out, strides=(stride, isz))
        dst[:] = arr.reshape(len(arr), nc)
        blob.extend(b"\0" * (-len(blob) % 4))
        bv = {"buffer": 0, "byteOffset": len(blob), "byteLength": int(out.size), "target": target}
        if stride != nc * isz:
            bv["byteStride"] = stride
        blob.extend(out.tobytes())
        views.append(bv)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr), "type": typ}
        if normalized:
            acc["normalized"] = True
        if minmax:
            acc["min"] = [float(x) for x in arr.min(axis=0)]
            acc["max"] = [float(x) for x in arr.max(axis=0)]
        accs.append(acc)
        return len(accs) - 1

    attrs["POSITION"] = add(V, 5126, "VEC3", _ARRAY_BUFFER, minmax=True)
    nrm = mesh.vertex_attributes.get("normal")
    if nrm is not None and np.shape(nrm) == V.shape:
        nrm = np.asarray(nrm, np.float64)
        ln = np.linalg.norm(nrm, axis=1, keepdims=True)
        if np.all(np.isfinite(nrm)) and np.all(ln > 0):
            attrs["NORMAL"] = add((nrm / ln).astype("<f4"), 5126, "VEC3", _ARRAY_BUFFER)
    col = _colors_u8(mesh)
    if col is not None and len(col) == len(V):
        attrs["COLOR_0"] = add(col, 5121, f"VEC{col.shape[1]}", _ARRAY_BUFFER, normalized=True)
    ind = add(mesh.faces.astype("<u4").ravel(), 5125, "SCALAR", _ELEMENT_ARRAY_BUFFER)
    doc = {"asset": {"version": "2.0", "generator": "meshmark"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": attrs, "indices": ind}]}],
           "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}
    if fmt == "glb":
        return _glb_bytes(doc, blob)
    doc["buffers"][0]["uri"] = _to_data_uri(blob)
    return _json_bytes(doc, True)


def write_gltf(mesh: Mesh, path, fmt: str, *, recompute_normals: bool = True) -> bytes:
    """The bytes of ``mesh`` as ``fmt`` (``"glb"`` or ``"gltf"``), for :func:`meshmark.mesh.save_mesh`.

    A mesh loaded from glTF/GLB is written back faithfully (module docstring); any other mesh as a
    minimal glTF/GLB. ``recompute_normals`` recomputes the NORMAL of moved vertices (glTF only).
    """
    path = Path(path)
    src = mesh.source
    if isinstance(src, _GltfSource) and mesh.vertices.shape == src.vertices.shape:
        return _write_back(mesh, path, fmt, recompute_normals)
    return _write_new(mesh, path, fmt)
