"""Writing glTF/GLB: a glTF-loaded mesh back into its own asset with new positions (and turned
normals), any other mesh as a minimal file (:func:`write_gltf`). See :mod:`meshmark.io.gltf`.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.io.core import Mesh, _colors_u8, _fail
from meshmark.io.gltf.common import (
    _ARRAY_BUFFER,
    _DRACO,
    _ELEMENT_ARRAY_BUFFER,
    _INSTANCING,
    _arr,
    _from_float,
    _glb_bytes,
    _is_index,
    _is_relative,
    _json_bytes,
    _obj,
    _to_data_uri,
    _to_float,
)
from meshmark.io.gltf.read import _Block, _GltfSource, _Layout, _Reader

__all__ = ["write_gltf"]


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
    """NORMAL accessor ``a`` with the normals of moved vertices updated (see :mod:`meshmark.io.gltf`).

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
    """A minimal glTF/GLB of a mesh that did not come from glTF (see :mod:`meshmark.io.gltf`)."""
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

    A mesh loaded from glTF/GLB is written back faithfully (see :mod:`meshmark.io.gltf`); any other mesh as a
    minimal glTF/GLB. ``recompute_normals`` recomputes the NORMAL of moved vertices (glTF only).
    """
    path = Path(path)
    src = mesh.source
    if isinstance(src, _GltfSource) and mesh.vertices.shape == src.vertices.shape:
        return _write_back(mesh, path, fmt, recompute_normals)
    return _write_new(mesh, path, fmt)
