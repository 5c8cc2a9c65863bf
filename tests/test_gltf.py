"""glTF 2.0 / GLB reading and faithful write-back (meshmark.io.gltf through load_mesh / save_mesh).

Fixtures are built here with pygltflib and numpy (a tiny PNG made in code, UV seams, normals, an
interleaved buffer view, a node hierarchy with rotation + non-uniform scale + translation, a camera
and an animation); the output is read back with meshmark, with pygltflib and with a GLB splitter of
this file's own, and compared part by part.
"""

from __future__ import annotations

import base64
import copy
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshmark.errors import MeshmarkError
from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh
from meshmark.seams import weld

pygltflib = pytest.importorskip("pygltflib")
# pygltflib's dataclasses_json warns about fields the spec makes optional (an image's uri, scene)
pytestmark = pytest.mark.filterwarnings("ignore:.*non-optional type:RuntimeWarning")

ASSETS = Path(__file__).resolve().parents[2] / "shared" / "assets"
F32, U16, U32 = 5126, 5123, 5125


# --- building fixtures ----------------------------------------------------------------------------


def _png() -> bytes:
    """A 2×2 RGB PNG, made without an image library."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"\x00\xff\x00\x00\x00\xff\x00" + b"\x00\x00\x00\xff\xff\xff\xff"
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


class Builder:
    """Accumulates a binary blob, buffer views and accessors as plain glTF dicts."""

    def __init__(self):
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accs: list[dict] = []

    def view(self, data: bytes, stride=None, target=None) -> int:
        self.blob += b"\0" * (-len(self.blob) % 4)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride:
            v["byteStride"] = stride
        if target:
            v["target"] = target
        self.blob += data
        self.views.append(v)
        return len(self.views) - 1

    def acc(self, arr, ctype=F32, view=None, offset=0, normalized=False, minmax=False, **extra) -> int:
        arr = np.asarray(arr)
        typ = "SCALAR" if arr.ndim == 1 else f"VEC{arr.shape[1]}"
        if view is None:
            view = self.view(arr.tobytes())
        a = {"bufferView": view, "byteOffset": offset, "componentType": ctype, "count": len(arr),
             "type": typ, **extra}
        if normalized:
            a["normalized"] = True
        if minmax:
            a["min"] = np.atleast_1d(arr.min(axis=0)).tolist()
            a["max"] = np.atleast_1d(arr.max(axis=0)).tolist()
        self.accs.append(a)
        return len(self.accs) - 1

    def glb(self, doc: dict) -> bytes:
        doc = {**doc, "accessors": self.accs, "bufferViews": self.views,
               "buffers": [{"byteLength": len(self.blob)}]}
        g = pygltflib.GLTF2.from_dict(doc)
        g.set_binary_blob(bytes(self.blob))
        return b"".join(g.save_to_bytes())

    def gltf_doc(self, doc: dict, uri: str | None = None) -> dict:
        """The JSON of a .gltf whose buffer is ``uri`` (default: a base64 data URI)."""
        uri = uri or "data:application/octet-stream;base64," + base64.b64encode(self.blob).decode()
        return {**doc, "accessors": self.accs, "bufferViews": self.views,
                "buffers": [{"byteLength": len(self.blob), "uri": uri}]}


def split_glb(data: bytes) -> tuple[dict, bytes]:
    """JSON and BIN chunk of a GLB, parsed independently of meshmark."""
    magic, version, length = struct.unpack_from("<4sII", data)
    assert magic == b"glTF" and version == 2 and length == len(data)
    jl, jt = struct.unpack_from("<II", data, 12)
    assert jt == 0x4E4F534A
    doc = json.loads(data[20 : 20 + jl])
    off = 20 + jl
    binc = b""
    if off < len(data):
        bl, bt = struct.unpack_from("<II", data, off)
        assert bt == 0x004E4942
        binc = data[off + 8 : off + 8 + bl]
    return doc, binc


def read_acc(doc: dict, binc: bytes, a: int) -> np.ndarray:
    """Accessor ``a`` (float32 or uint, no sparse) read with numpy from the JSON by hand."""
    acc = doc["accessors"][a]
    dt = np.dtype({F32: "<f4", U16: "<u2", U32: "<u4", 5122: "<i2", 5121: "<u1"}[acc["componentType"]])
    nc = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    bv = doc["bufferViews"][acc["bufferView"]]
    stride = bv.get("byteStride", nc * dt.itemsize)
    off = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.ndarray((acc["count"], nc), dt, buffer=binc, offset=off, strides=(stride, dt.itemsize)).copy()


def acc_bytes(doc: dict, a: int) -> np.ndarray:
    """Absolute BIN byte positions of accessor ``a``'s elements."""
    acc = doc["accessors"][a]
    bv = doc["bufferViews"][acc["bufferView"]]
    esize = {"VEC2": 8, "VEC3": 12}[acc["type"]]
    stride = bv.get("byteStride", esize)
    base = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return (base + np.arange(acc["count"])[:, None] * stride + np.arange(esize)).ravel()


# the scene: node 0 (TRS) → node 1 (matrix, mesh 0) and node 2 (camera, animated)
T0, S0 = np.array([0.5, -1.0, 2.0]), np.array([2.0, 0.5, 1.5])
R0 = Rotation.from_rotvec(np.radians(40) * np.array([1.0, 2.0, 3.0]) / np.sqrt(14))
R1 = Rotation.from_euler("z", 90, degrees=True)
T1 = np.array([0.0, 0.0, 1.0])


def world_matrix() -> np.ndarray:
    M0, M1 = np.eye(4), np.eye(4)
    M0[:3, :3] = R0.as_matrix() @ np.diag(S0)
    M0[:3, 3] = T0
    M1[:3, :3] = R1.as_matrix()
    M1[:3, 3] = T1
    return M0 @ M1


def grid():
    """Primitive A: a 3×3 grid (z = 0) cut by a UV seam at x = 1 (3 duplicated positions)."""
    P = [(x, y, 0.0) for y in range(3) for x in range(3)] + [(1.0, y, 0.0) for y in range(3)]
    UV = [(x / 2, y / 2) for y in range(3) for x in range(3)] + [(0.6, y / 2) for y in range(3)]
    dup = {(1, y): 9 + y for y in range(3)}
    tris = []
    for y in range(2):
        for x in range(2):
            def v(i, j, right=x == 1):
                return dup[(i, j)] if right and i == 1 else j * 3 + i
            a, b, c, d = v(x, y), v(x + 1, y), v(x + 1, y + 1), v(x, y + 1)
            tris += [(a, b, c), (a, c, d)]
    N = np.tile([0.0, 0.0, 1.0], (12, 1))
    return np.array(P, np.float32), N.astype(np.float32), np.array(UV, np.float32), np.array(tris, np.uint16)


B_POS = np.array([(0, 0, 1), (1, 0, 1), (0, 1, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], np.float32)


def scene(as_gltf: bool = False):
    """The test scene: GLB bytes (or a .gltf JSON dict with a data URI) and what it was made of."""
    b = Builder()
    P, N, UV, tris = grid()
    inter = np.zeros(12, [("p", "<f4", 3), ("n", "<f4", 3)])
    inter["p"], inter["n"] = P, N
    iv = b.view(inter.tobytes(), stride=24, target=34962)
    pos_a = b.acc(P, view=iv, minmax=True)
    nrm_a = b.acc(N, view=iv, offset=12)
    uv_a = b.acc(UV)
    ind_a = b.acc(tris.ravel(), U16, view=b.view(tris.tobytes(), target=34963))
    # primitive B: non-indexed, POSITION at byteOffset 8 inside its view
    pos_b = b.acc(B_POS, view=b.view(b"\x07" * 8 + B_POS.tobytes()), offset=8, minmax=True)
    nrm_b = b.acc(np.tile(np.float32([0, 0, 1]), (6, 1)))
    times = b.acc(np.float32([0, 1]), minmax=True)
    moves = b.acc(np.float32([[0, 0, 0], [0, 0, 3]]))
    img = b.view(_png())
    m1 = [*R1.as_matrix().T.ravel().tolist()]  # column-major 3×3 part
    matrix = m1[0:3] + [0] + m1[3:6] + [0] + m1[6:9] + [0] + [*T1.tolist(), 1]
    doc = {
        "asset": {"version": "2.0", "generator": "meshmark tests"},
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "scene": 0, "scenes": [{"nodes": [0], "name": "main"}],
        "nodes": [
            {"children": [1, 2], "translation": T0.tolist(), "rotation": R0.as_quat().tolist(),
             "scale": S0.tolist(), "name": "root"},
            {"mesh": 0, "matrix": matrix, "extras": {"tag": "surface"}},
            {"camera": 0, "translation": [0.0, 0.0, 5.0]},
        ],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"name": "thing", "primitives": [
            {"attributes": {"POSITION": pos_a, "NORMAL": nrm_a, "TEXCOORD_0": uv_a}, "indices": ind_a,
             "material": 0},
            {"attributes": {"POSITION": pos_b, "NORMAL": nrm_b}, "material": 1},
        ]}],
        "materials": [
            {"name": "textured", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
             "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 2.0}}},
            {"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.0, 0.0, 1.0]},
             "extras": {"note": "kept"}},
        ],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987}],
        "images": [{"bufferView": img, "mimeType": "image/png"}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 2, "path": "translation"}}],
                        "samplers": [{"input": times, "output": moves}]}],
    }
    info = {"pos": [pos_a, pos_b], "nrm": [nrm_a, nrm_b], "uv": uv_a, "img": img, "tris": tris}
    if as_gltf:
        return b.gltf_doc(doc), b, info
    return b.glb(doc), info


def expected_world():
    P, *_ = grid()
    local = np.concatenate([P, B_POS]).astype(np.float64)
    M = world_matrix()
    return local @ M[:3, :3].T + M[:3, 3]


def wobble(V, eps):
    """A smooth displacement: coincident vertices (UV seams) move together, as the watermark does."""
    d = np.stack([np.sin(3 * V[:, 0] + 1), np.cos(2 * V[:, 1]), np.sin(V.sum(axis=1))], axis=1)
    return V + eps * d


@pytest.fixture
def glb(tmp_path):
    data, info = scene()
    p = tmp_path / "scene.glb"
    p.write_bytes(data)
    return p, info


# --- reading --------------------------------------------------------------------------------------


def test_load_world_positions_faces_attributes(glb):
    path, info = glb
    m = load_mesh(path)
    assert m.format == "glb" and m.n_vertices == 18 and m.n_faces == 8 + 2
    np.testing.assert_allclose(m.vertices, expected_world(), rtol=0, atol=1e-12)
    assert np.array_equal(m.faces[:8], info["tris"].astype(np.int64))
    assert np.array_equal(m.faces[8:], np.arange(12, 18).reshape(2, 3))  # non-indexed: triples
    # UV seam: duplicated positions stay separate vertices
    assert len(np.unique(m.vertices.round(9), axis=0)) == 18 - 3 - 2  # seam + B's shared corners
    _, _, UV, _ = grid()
    assert "uv" not in m.vertex_attributes  # primitive B has no TEXCOORD_0
    n = m.vertex_attributes["normal"]
    M = world_matrix()
    expect = np.float64([0, 0, 1]) @ np.linalg.inv(M[:3, :3])
    np.testing.assert_allclose(n, np.tile(expect / np.linalg.norm(expect), (18, 1)), atol=1e-7)
    assert m.polygons[0].tolist() == info["tris"][0].tolist()


def test_load_matches_trimesh(glb):
    trimesh = pytest.importorskip("trimesh")
    path, _ = glb
    t = trimesh.load(path, force="mesh", process=False)
    m = load_mesh(path)
    assert len(t.vertices) == m.n_vertices
    np.testing.assert_allclose(np.sort(m.vertices, axis=0), np.sort(t.vertices, axis=0), atol=1e-6)


# welded = distinct positions (bit-exact, as meshmark.seams welds). The assets' README says 2277 and 2448:
# trimesh's merge_vertices(merge_norm=True), which keeps UV-split copies apart; exact welding merges them.
@pytest.mark.parametrize("name,n,welded", [("Duck", 2399, 2108), ("CesiumMilkTruck", 3564, 1840),
                                           ("BoxInterleaved", 24, 8)])
def test_shared_assets_load_like_trimesh(name, n, welded):
    trimesh = pytest.importorskip("trimesh")
    path = ASSETS / f"{name}.glb"
    if not path.exists():
        pytest.skip(f"{path} not available")
    m = load_mesh(path)
    assert m.n_vertices == n
    assert len(np.unique(m.vertices, axis=0)) == welded
    t = trimesh.load(path, force="mesh", process=False)
    a = np.unique(m.vertices.round(5), axis=0)
    b = np.unique(np.asarray(t.vertices).round(5), axis=0)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, atol=2e-5)
    np.testing.assert_allclose(np.sort(m.vertices, axis=0), np.sort(t.vertices, axis=0), atol=1e-6)


def test_gltf_data_uri_and_external_bin(tmp_path):
    doc, b, _ = scene(as_gltf=True)
    p = tmp_path / "embedded.gltf"
    p.write_text(json.dumps(doc))
    m = load_mesh(p)
    assert m.format == "gltf"
    np.testing.assert_allclose(m.vertices, expected_world(), atol=1e-12)
    ext = copy.deepcopy(doc)
    ext["buffers"][0]["uri"] = "scene%20data.bin"  # percent-encoded relative URI
    (tmp_path / "scene data.bin").write_bytes(bytes(b.blob))
    q = tmp_path / "external.gltf"
    q.write_text(json.dumps(ext, indent=2))
    np.testing.assert_array_equal(load_mesh(q).vertices, m.vertices)


def test_sparse_strip_fan_and_ignored_points(tmp_path):
    b = Builder()
    P = np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [2, 1, 0]])
    base = b.acc(P, minmax=True)
    # sparse: vertices 1 and 4 replaced (base data still in the buffer view)
    sp = {"count": 2, "indices": {"bufferView": b.view(np.uint32([1, 4]).tobytes()), "componentType": U32},
          "values": {"bufferView": b.view(np.float32([[1, 0, 5], [2, 0, 7]]).tobytes())}}
    b.accs[base]["sparse"] = sp
    strip = b.acc(np.uint16([0, 1, 2, 3]), U16)
    fan = b.acc(np.uint16([1, 4, 5, 3]), U16)
    doc = {"asset": {"version": "2.0"}, "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": base}, "indices": strip, "mode": 5},
                                      {"attributes": {"POSITION": base}, "indices": fan, "mode": 6},
                                      {"attributes": {"POSITION": base}, "mode": 0}]}]}
    p = tmp_path / "sparse.glb"
    p.write_bytes(b.glb(doc))
    with pytest.warns(UserWarning, match="points"):
        m = load_mesh(p)
    expect = P.astype(float).copy()
    expect[[1, 4]] = [[1, 0, 5], [2, 0, 7]]
    assert m.n_vertices == 6  # primitives of one node sharing one POSITION accessor: one block
    np.testing.assert_array_equal(m.vertices, expect)
    assert m.faces.tolist() == [[0, 1, 2], [1, 3, 2], [4, 5, 1], [5, 3, 1]]  # the spec's orders
    # write back a displaced sparse accessor: it is written dense, reloads to the new positions
    V2 = m.vertices + 0.25
    out = tmp_path / "out.glb"
    save_mesh(m.with_vertices(V2), out)
    with pytest.warns(UserWarning):
        r = load_mesh(out)
    np.testing.assert_allclose(r.vertices, V2, atol=1e-6)
    d, _ = split_glb(out.read_bytes())
    prims = d["meshes"][0]["primitives"]
    # the points primitive was not read: it keeps the sparse accessor; the triangles get a dense copy
    assert prims[2]["attributes"]["POSITION"] == base and "sparse" in d["accessors"][base]
    new = prims[0]["attributes"]["POSITION"]
    assert new == prims[1]["attributes"]["POSITION"] != base and "sparse" not in d["accessors"][new]
    assert d["accessors"][new]["max"] == [float(np.float32(x)) for x in V2.max(axis=0)]
    assert len(d["meshes"]) == 1  # one node: its mesh is changed in place, not copied


def test_quantized_positions(tmp_path):
    """KHR_mesh_quantization: normalized int16 positions, dequantized by the node's scale."""
    b = Builder()
    q = np.int16([[0, 0, 0], [32767, 0, 0], [0, 32767, 0], [-32767, -16384, 100]])
    pa = b.acc(q, 5122, normalized=True, minmax=True)
    ia = b.acc(np.uint16([0, 1, 2, 0, 2, 3]), U16)
    doc = {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_mesh_quantization"],
           "extensionsRequired": ["KHR_mesh_quantization"], "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0, "scale": [10.0, 10.0, 10.0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": pa}, "indices": ia}]}]}
    p = tmp_path / "q.glb"
    p.write_bytes(b.glb(doc))
    m = load_mesh(p)
    np.testing.assert_allclose(m.vertices, 10 * np.maximum(q / 32767.0, -1), atol=1e-12)
    step = 10 / 32767
    V2 = m.vertices + [3 * step, 0, -2 * step]
    V2[1, 0] = 9.0  # stays inside [-10, 10]
    out = tmp_path / "q2.glb"
    save_mesh(m.with_vertices(V2), out)
    np.testing.assert_allclose(load_mesh(out).vertices, V2, atol=step / 2 + 1e-12)
    d, binc = split_glb(out.read_bytes())
    assert d["accessors"][pa]["componentType"] == 5122 and d["accessors"][pa]["normalized"] is True
    assert all(isinstance(x, int) for x in d["accessors"][pa]["max"])
    with pytest.raises(MeshmarkError, match="outside the range"):
        save_mesh(m.with_vertices(m.vertices * 2), tmp_path / "q3.glb")
    assert not (tmp_path / "q3.glb").exists()


# --- writing back ---------------------------------------------------------------------------------


def _strip_minmax(doc, accs):
    doc = copy.deepcopy(doc)
    for a in accs:
        doc["accessors"][a].pop("min", None)
        doc["accessors"][a].pop("max", None)
    return doc


def test_displaced_save_keeps_everything_else(glb, tmp_path):
    path, info = glb
    m = load_mesh(path)
    V2 = wobble(m.vertices, 0.01)
    out = tmp_path / "marked.glb"
    save_mesh(m.with_vertices(V2), out, recompute_normals=False)
    r = load_mesh(out)
    scale = np.ptp(m.vertices)
    np.testing.assert_allclose(r.vertices, V2, rtol=0, atol=2e-7 * scale)
    assert np.array_equal(r.faces, m.faces)

    din, bin_in = split_glb(path.read_bytes())
    dout, bin_out = split_glb(out.read_bytes())
    # JSON: identical but for the POSITION min/max
    assert _strip_minmax(dout, info["pos"]) == _strip_minmax(din, info["pos"])
    for a in info["pos"]:
        P = read_acc(dout, bin_out, a)
        assert dout["accessors"][a]["min"] == P.min(axis=0).tolist()
        assert dout["accessors"][a]["max"] == P.max(axis=0).tolist()
        assert not np.array_equal(P, read_acc(din, bin_in, a))
    # BIN: identical but for the POSITION element bytes (interleaved normals untouched)
    assert len(bin_out) == len(bin_in)
    pos_bytes = np.concatenate([acc_bytes(din, a) for a in info["pos"]])
    keep = np.ones(len(bin_in), bool)
    keep[pos_bytes] = False
    a_in, a_out = np.frombuffer(bin_in, np.uint8), np.frombuffer(bin_out, np.uint8)
    assert np.array_equal(a_in[keep], a_out[keep])
    for a in info["nrm"] + [info["uv"]]:
        assert np.array_equal(read_acc(dout, bin_out, a), read_acc(din, bin_in, a))
    as_text = tmp_path / "marked.gltf"  # GLB in, .gltf out: the BIN chunk becomes a data: URI
    save_mesh(m.with_vertices(V2), as_text, recompute_normals=False)
    np.testing.assert_array_equal(load_mesh(as_text).vertices, r.vertices)
    g = pygltflib.GLTF2.load(str(out))  # an independent reader accepts it
    assert g.images[0].mimeType == "image/png"
    v = dout["bufferViews"][info["img"]]
    assert bin_out[v["byteOffset"] : v["byteOffset"] + v["byteLength"]] == _png()


def test_normals_recomputed_by_default(glb, tmp_path):
    path, info = glb
    m = load_mesh(path)
    V = m.vertices.copy()
    sel = [1, 3, 4, 5, 7, 12]  # the seam (1, y), the left column, one vertex of B
    V2 = V.copy()
    V2[sel] = wobble(V[sel], 0.05)
    V2[9:12] = V2[[1, 4, 7]]  # seam copies stay coincident
    moved = np.any(V2 != V, axis=1)
    assert moved.sum() == 9
    out = tmp_path / "n.glb"
    save_mesh(m.with_vertices(V2), out)
    r = load_mesh(out)
    n_out = r.vertex_attributes["normal"]
    # expected: area-weighted world face normals of the primitive, summed over a seam's copies
    Fa = m.faces[:8]
    T = V2[Fa]
    fn = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    acc = np.zeros((18, 3))
    for k in range(3):
        np.add.at(acc, Fa[:, k], fn)
    key = {tuple(p): i for i, p in enumerate(V2[:9].round(9).tolist())}
    shared = acc.copy()
    for i in range(9, 12):
        j = key[tuple(V2[i].round(9).tolist())]
        shared[i] = shared[j] = acc[i] + acc[j]
    idx = np.flatnonzero(moved[:12])
    exp = shared[idx] / np.linalg.norm(shared[idx], axis=1, keepdims=True)
    np.testing.assert_allclose(n_out[idx], exp, atol=1e-6)
    assert np.allclose(n_out[9:12], n_out[[1, 4, 7]], atol=1e-7)  # no shading crack at the seam
    n_in = m.vertex_attributes["normal"]
    unmoved = np.flatnonzero(~moved)
    np.testing.assert_array_equal(n_out[unmoved], n_in[unmoved])
    # the normal bytes of unmoved vertices are the input's; with the keyword, all normals are kept
    din, bin_in = split_glb(path.read_bytes())
    dout, bin_out = split_glb(out.read_bytes())
    na = info["nrm"][0]
    assert np.array_equal(read_acc(dout, bin_out, na)[~moved[:12]], read_acc(din, bin_in, na)[~moved[:12]])
    keep = tmp_path / "k.glb"
    save_mesh(m.with_vertices(V2), keep, recompute_normals=False)
    dk, bin_k = split_glb(keep.read_bytes())
    for a in info["nrm"]:
        assert np.array_equal(read_acc(dk, bin_k, a), read_acc(din, bin_in, a))


def test_unchanged_round_trips_byte_identical(glb, tmp_path):
    path, _ = glb
    m = load_mesh(path)
    out = tmp_path / "same.glb"
    save_mesh(m, out)
    assert out.read_bytes() == path.read_bytes()
    save_mesh(m.with_vertices(m.vertices.copy()), tmp_path / "same2.glb")
    assert (tmp_path / "same2.glb").read_bytes() == path.read_bytes()
    # .gltf in the same folder, external .bin: byte-identical too
    doc, b, _ = scene(as_gltf=True)
    doc["buffers"][0]["uri"] = "s.bin"
    (tmp_path / "s.bin").write_bytes(bytes(b.blob))
    src = tmp_path / "s.gltf"
    src.write_text(json.dumps(doc, indent=1))
    g = load_mesh(src)
    save_mesh(g, tmp_path / "s_copy.gltf")
    assert (tmp_path / "s_copy.gltf").read_bytes() == src.read_bytes()


def test_gltf_written_elsewhere_keeps_resources(tmp_path):
    doc, b, info = scene(as_gltf=True)
    doc["buffers"][0]["uri"] = "s.bin"
    (tmp_path / "s.bin").write_bytes(bytes(b.blob))
    src = tmp_path / "s.gltf"
    src.write_text(json.dumps(doc))
    m = load_mesh(src)
    (tmp_path / "out").mkdir()
    same = tmp_path / "out" / "same.gltf"
    save_mesh(m, same)  # unchanged, another folder: the relative URI is re-pointed
    assert json.loads(same.read_text())["buffers"][0]["uri"] == "../s.bin"
    np.testing.assert_array_equal(load_mesh(same).vertices, m.vertices)
    V2 = wobble(m.vertices, 0.01)
    out = tmp_path / "out" / "marked.gltf"
    save_mesh(m.with_vertices(V2), out)
    assert (tmp_path / "s.bin").read_bytes() == bytes(b.blob)  # the input's .bin is untouched
    d = json.loads(out.read_text())
    assert d["buffers"][0]["uri"].startswith("data:")  # the changed buffer is embedded
    np.testing.assert_allclose(load_mesh(out).vertices, V2, atol=2e-7 * np.ptp(V2))
    # GLB in → .gltf out and back
    glb_path = tmp_path / "s.glb"
    save_mesh(m.with_vertices(V2), glb_path)
    np.testing.assert_allclose(load_mesh(glb_path).vertices, V2, atol=2e-7 * np.ptp(V2))
    assert split_glb(glb_path.read_bytes())[0]["images"] == doc["images"]


def test_instanced_mesh_is_split_when_instances_differ(tmp_path):
    """The milk truck's wheels: one mesh, two nodes. Each instance gets its own marked positions."""
    path = ASSETS / "CesiumMilkTruck.glb"
    if not path.exists():
        pytest.skip(f"{path} not available")
    m = load_mesh(path)
    V2 = wobble(m.vertices, 0.002)
    out = tmp_path / "truck.glb"
    save_mesh(m.with_vertices(V2), out)
    r = load_mesh(out)
    np.testing.assert_allclose(r.vertices, V2, atol=1e-6)
    din, bin_in = split_glb(path.read_bytes())
    dout, bin_out = split_glb(out.read_bytes())
    assert len(dout["meshes"]) == len(din["meshes"]) + 1
    wheel_nodes = [n for n, nd in enumerate(din["nodes"]) if nd.get("mesh") == 1]
    assert len({dout["nodes"][n]["mesh"] for n in wheel_nodes}) == 2
    copy_ = dout["meshes"][-1]["primitives"][0]
    orig = din["meshes"][1]["primitives"][0]
    assert copy_["material"] == orig["material"]
    assert copy_["attributes"]["TEXCOORD_0"] == orig["attributes"]["TEXCOORD_0"]
    for key in ("materials", "textures", "images", "samplers", "animations", "scenes"):
        assert dout[key] == din[key]
    assert [{k: v for k, v in nd.items() if k != "mesh"} for nd in dout["nodes"]] == \
        [{k: v for k, v in nd.items() if k != "mesh"} for nd in din["nodes"]]
    v = din["bufferViews"][din["images"][0]["bufferView"]]
    seg = slice(v["byteOffset"], v["byteOffset"] + v["byteLength"])
    assert bin_out[seg] == bin_in[seg]
    # unchanged instances share again: writing the unmarked truck adds nothing
    save_mesh(m.with_vertices(m.vertices + 0.0), tmp_path / "t0.glb")
    assert (tmp_path / "t0.glb").read_bytes() == path.read_bytes()


def test_box_interleaved_only_position_bytes_change(tmp_path):
    path = ASSETS / "BoxInterleaved.glb"
    if not path.exists():
        pytest.skip(f"{path} not available")
    m = load_mesh(path)
    V2 = m.vertices * 1.01
    out = tmp_path / "box.glb"
    save_mesh(m.with_vertices(V2), out, recompute_normals=False)
    np.testing.assert_allclose(load_mesh(out).vertices, V2, atol=1e-6)
    din, bin_in = split_glb(path.read_bytes())
    _, bin_out = split_glb(out.read_bytes())
    pa = din["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    diff = np.flatnonzero(np.frombuffer(bin_in, np.uint8) != np.frombuffer(bin_out, np.uint8))
    assert len(diff) and np.isin(diff, acc_bytes(din, pa)).all()


def test_draco_primitive_loads_and_is_written_back_uncompressed(tmp_path):
    DracoPy = pytest.importorskip("DracoPy")
    P, N, _, tris = grid()
    try:
        enc = DracoPy.encode(P, tris.astype(np.uint32), quantization_bits=16, normals=N.astype(np.float64),
                             preserve_order=True)
    except Exception as exc:  # pragma: no cover - depends on the DracoPy build
        pytest.skip(f"DracoPy cannot encode: {exc}")
    dec = DracoPy.decode(enc)
    ids = {a["attribute_type"]: a["unique_id"] for a in dec.attributes}  # 0 position, 1 normal
    b = Builder()
    dv = b.view(enc)
    pa = len(b.accs)
    b.accs += [{"componentType": F32, "count": len(dec.points), "type": "VEC3",
                "min": np.asarray(dec.points).min(0).tolist(), "max": np.asarray(dec.points).max(0).tolist()},
               {"componentType": F32, "count": len(dec.points), "type": "VEC3"},
               {"componentType": U16, "count": int(np.asarray(dec.faces).size), "type": "SCALAR"}]
    uv = b.acc(np.zeros((len(dec.points), 2), np.float32))  # an uncompressed attribute beside Draco
    ext = {"KHR_draco_mesh_compression": {"bufferView": dv, "attributes": {"POSITION": ids[0],
                                                                           "NORMAL": ids[1]}}}
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "extensionsUsed": ["KHR_draco_mesh_compression"],
           "extensionsRequired": ["KHR_draco_mesh_compression"],
           "nodes": [{"mesh": 0, "translation": [1.0, 2.0, 3.0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": pa, "NORMAL": pa + 1, "TEXCOORD_0": uv},
                                       "indices": pa + 2, "extensions": ext}]}]}
    p = tmp_path / "draco.glb"
    p.write_bytes(b.glb(doc))
    m = load_mesh(p)
    np.testing.assert_allclose(m.vertices, np.asarray(dec.points, float) + [1, 2, 3], atol=1e-6)
    np.testing.assert_array_equal(m.faces, np.asarray(dec.faces).reshape(-1, 3))
    np.testing.assert_allclose(m.vertices - [1, 2, 3], P, atol=1e-3)  # 16-bit quantization
    V2 = wobble(m.vertices, 0.01)
    out = tmp_path / "draco_out.glb"
    save_mesh(m.with_vertices(V2), out)
    r = load_mesh(out)
    np.testing.assert_allclose(r.vertices, V2, atol=1e-6)
    np.testing.assert_array_equal(r.faces, m.faces)
    d, _ = split_glb(out.read_bytes())
    prim = d["meshes"][0]["primitives"][0]
    assert "extensions" not in prim and "extensionsUsed" not in d and "extensionsRequired" not in d
    assert prim["attributes"]["TEXCOORD_0"] == uv
    n = r.vertex_attributes["normal"]  # recomputed for the moved vertices: unit, about +z
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-6)
    assert (n[:, 2] > 0.99).all()


def test_mesh_outside_the_scene_keeps_its_positions(tmp_path):
    """A mesh also used by a node of another scene and by a hidden (zero-scale) node: those nodes
    keep the original accessor."""
    b = Builder()
    P = np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    pa = b.acc(P, minmax=True)
    ia = b.acc(np.uint16([0, 1, 2, 1, 3, 2]), U16)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 2]}, {"nodes": [1]}],
           "nodes": [{"mesh": 0}, {"mesh": 0, "translation": [5.0, 0.0, 0.0]},
                     {"mesh": 0, "scale": [0.0, 0.0, 0.0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": pa}, "indices": ia}]}]}
    p = tmp_path / "two_scenes.glb"
    p.write_bytes(b.glb(doc))
    with pytest.warns(UserWarning, match="node 2 has a singular"):
        m = load_mesh(p)
    assert m.n_vertices == 4
    out = tmp_path / "o.glb"
    save_mesh(m.with_vertices(m.vertices + [0, 0, 0.5]), out)
    d, binc = split_glb(out.read_bytes())
    assert [nd["mesh"] for nd in d["nodes"]] == [1, 0, 0]
    np.testing.assert_array_equal(read_acc(d, binc, pa), P)
    np.testing.assert_allclose(read_acc(d, binc, d["meshes"][1]["primitives"][0]["attributes"]["POSITION"]),
                               P + [0, 0, 0.5])
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(load_mesh(out).vertices, m.vertices + [0, 0, 0.5])


def test_sparse_or_aliased_position_is_re_pointed(tmp_path):
    """Sparse POSITION (read only by triangles): written dense. Bytes shared with another accessor:
    the other accessor keeps them, the moved one gets a new buffer view."""
    b = Builder()
    P = np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    sp = b.acc(P, minmax=True)
    b.accs[sp]["sparse"] = {
        "count": 1, "values": {"bufferView": b.view(np.float32([[2, 2, 2]]).tobytes())},
        "indices": {"bufferView": b.view(np.uint16([3, 0]).tobytes()), "componentType": U16}}
    alias = b.acc(P, view=b.accs[sp]["bufferView"], minmax=True)  # same bytes, another accessor
    plain = b.acc(P, view=b.accs[sp]["bufferView"], minmax=True)
    plain2 = b.acc(P, view=b.accs[sp]["bufferView"], minmax=True)
    ia = b.acc(np.uint16([0, 1, 2, 1, 3, 2]), U16)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1, 2]}],
           "nodes": [{"mesh": 0}, {"mesh": 1, "translation": [3.0, 0.0, 0.0]},
                     {"mesh": 2, "translation": [6.0, 0.0, 0.0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": a}, "indices": ia}]}
                      for a in (sp, alias, plain)]}
    p = tmp_path / "alias.glb"
    p.write_bytes(b.glb(doc))
    m = load_mesh(p)
    assert m.vertices[3].tolist() == [2, 2, 2]
    V2 = m.vertices.copy()
    V2[:8, 2] += 0.5  # the sparse and the aliased mesh move, the third does not
    out = tmp_path / "alias_out.glb"
    save_mesh(m.with_vertices(V2), out)
    np.testing.assert_allclose(load_mesh(out).vertices, V2)
    d, binc = split_glb(out.read_bytes())
    assert "sparse" not in d["accessors"][sp]
    assert d["accessors"][alias]["bufferView"] != d["accessors"][plain]["bufferView"]
    np.testing.assert_array_equal(read_acc(d, binc, plain), P)
    np.testing.assert_array_equal(read_acc(d, binc, plain2), P)  # unused, yet unchanged
    assert [mj["primitives"][0]["attributes"]["POSITION"] for mj in d["meshes"]] == [sp, alias, plain]


def test_other_formats(glb, tmp_path):
    path, _ = glb
    m = load_mesh(path)
    save_mesh(m, tmp_path / "as.ply")  # another family: the generic writer
    np.testing.assert_array_equal(load_mesh(tmp_path / "as.ply").vertices, m.vertices)
    code = mesh_from_arrays(m.vertices, m.faces, {"normal": m.vertex_attributes["normal"]})
    for suffix in (".glb", ".gltf"):
        out = tmp_path / f"new{suffix}"
        save_mesh(code, out, recompute_normals=False)
        r = load_mesh(out)
        np.testing.assert_array_equal(r.vertices, m.vertices.astype(np.float32))
        np.testing.assert_array_equal(r.faces, m.faces)
        np.testing.assert_allclose(r.vertex_attributes["normal"], m.vertex_attributes["normal"], atol=1e-6)
    pygltflib.GLTF2.load(str(tmp_path / "new.glb"))
    pygltflib.GLTF2.load(str(tmp_path / "new.gltf"))


# --- errors ---------------------------------------------------------------------------------------


def _variants(tmp_path):
    data, _ = scene()
    doc, binc = split_glb(data)

    def glb_of(d):
        j = json.dumps(d).encode()
        j += b" " * (-len(j) % 4)
        b = binc + b"\0" * (-len(binc) % 4)
        body = struct.pack("<II", len(j), 0x4E4F534A) + j + struct.pack("<II", len(b), 0x004E4942) + b
        return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body

    bad_acc = copy.deepcopy(doc)
    bad_acc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 99
    bad_idx = copy.deepcopy(doc)
    bad_idx["accessors"][bad_idx["meshes"][0]["primitives"][0]["indices"]]["count"] = 5
    overrun = copy.deepcopy(doc)
    overrun["bufferViews"][0]["byteLength"] = 10**6
    not_gltf = {"type": "FeatureCollection", "features": []}
    lines = copy.deepcopy(doc)
    for prim in lines["meshes"][0]["primitives"]:
        prim["mode"] = 1
    no_bin = copy.deepcopy(doc)
    no_bin["buffers"][0]["uri"] = "missing.bin"
    return {
        "corrupt.glb": (b"glTF" + bytes(range(256)) * 3, "GLB version"),
        "random.glb": (bytes(np.random.default_rng(1).integers(0, 256, 500, dtype=np.uint8)), "not a glTF"),
        "truncated.glb": (data[: len(data) // 2], "truncated"),
        "header_only.glb": (data[:10], "truncated"),
        "not_gltf.gltf": (json.dumps(not_gltf).encode(), "not a glTF file"),
        "broken_json.gltf": (b'{"asset": {"version": "2.0"', "malformed glTF JSON"),
        "accessor.glb": (glb_of(bad_acc), "accessor 99"),
        "indices.glb": (glb_of(bad_idx), "not a multiple of 3"),
        "overrun.glb": (glb_of(overrun), "overruns buffer"),
        "lines.glb": (glb_of(lines), "no triangles"),
        "no_bin.gltf": (json.dumps(no_bin).encode(), "missing.bin"),
        "v1.gltf": (b'{"asset": {"version": "1.0"}}', "not supported"),
    }


def test_bad_input_is_a_one_line_error(tmp_path):
    for name, (data, msg) in _variants(tmp_path).items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(MeshmarkError) as ei:
            load_mesh(p)
        text = str(ei.value)
        assert "\n" not in text and name in text and msg in text, (name, text)


def test_index_out_of_range_in_index_data(tmp_path):
    b = Builder()
    pa = b.acc(np.float32([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), minmax=True)
    ia = b.acc(np.uint16([0, 1, 7]), U16)
    doc = {"asset": {"version": "2.0"}, "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": pa}, "indices": ia}]}]}
    p = tmp_path / "oob.glb"
    p.write_bytes(b.glb(doc))
    with pytest.raises(MeshmarkError, match=r"oob\.glb: .*index 7 out of range"):
        load_mesh(p)


@pytest.mark.skipif(not (ASSETS / "Duck.glb").is_file(), reason="../shared/assets not present")
def test_authored_normals_follow_the_surface_and_survive_tiny_moves(tmp_path):
    m = load_mesh(ASSETS / "Duck.glb")
    V, n0 = m.vertices, m.vertex_attributes["normal"].astype(np.float64)
    # a move far below the mark's: the authored normals stay (computed ones differ by up to 52°)
    tiny = V + np.random.default_rng(0).normal(scale=1e-6 * np.ptp(V), size=V.shape)
    save_mesh(m.with_vertices(tiny), tmp_path / "tiny.glb")
    n1 = load_mesh(tmp_path / "tiny.glb").vertex_attributes["normal"]
    assert np.degrees(np.arccos(np.clip((n0 * n1).sum(1), -1, 1))).max() < 0.5
    # a smooth bump turns each authored normal by about as much as the faces around it turn
    c, D = V.mean(0), np.ptp(V, axis=0).max()
    bumped = V + 0.01 * D * np.exp(-(((V - c) / (0.3 * D)) ** 2).sum(1))[:, None] * np.array([0, 1, 0])
    save_mesh(m.with_vertices(bumped), tmp_path / "bumped.glb")
    n2 = load_mesh(tmp_path / "bumped.glb").vertex_attributes["normal"]
    turn = np.degrees(np.arccos(np.clip((n0 * n2).sum(1), -1, 1)))

    def face_normals(P):
        f = np.cross(P[m.faces[:, 1]] - P[m.faces[:, 0]], P[m.faces[:, 2]] - P[m.faces[:, 0]])
        return f / np.linalg.norm(f, axis=1, keepdims=True)

    face_turn = np.degrees(np.arccos(np.clip((face_normals(V) * face_normals(bumped)).sum(1), -1, 1)))
    welded = weld(V, m.faces).index      # a seam's copies share their faces' turn
    around = np.zeros(welded.max() + 1)
    for k in range(3):
        np.maximum.at(around, welded[m.faces[:, k]], face_turn)
    around = around[welded]
    assert turn.max() > 0.1                                  # normals did follow the bump
    assert np.all(turn <= 1.5 * around + 0.01)


@pytest.mark.skipif(not (ASSETS / "Duck.glb").is_file(), reason="../shared/assets not present")
def test_the_duck_is_marked_without_cracks_and_found_after_noise(tmp_path):
    from meshmark import attacks
    from meshmark.watermark import detect, embed

    duck = load_mesh(ASSETS / "Duck.glb")
    marked, report = embed(duck, np.arange(64) % 3 == 0, key="duck")
    assert report.all_bits_read_back
    out = tmp_path / "duck.glb"
    save_mesh(marked, out)
    back = load_mesh(out)
    # formerly coincident vertices (UV seams) are still coincident in the written file
    index = weld(duck.vertices, duck.faces).index
    for c in range(3):
        lo = np.full(index.max() + 1, np.inf)
        hi = np.full(index.max() + 1, -np.inf)
        np.minimum.at(lo, index, back.vertices[:, c])
        np.maximum.at(hi, index, back.vertices[:, c])
        assert np.max(hi - lo) == 0.0
    assert np.array_equal(back.vertex_attributes["uv"], duck.vertex_attributes["uv"])
    assert np.array_equal(back.faces, duck.faces)
    Vn, Fn = attacks.noise(back.vertices, back.faces, 0.1, seed=1)
    assert detect((Vn, Fn), np.arange(64) % 3 == 0, key="duck").detected


@pytest.mark.skipif(not (ASSETS / "BoxInterleaved.glb").is_file(), reason="../shared/assets not present")
@pytest.mark.parametrize("name, needle", [("BoxInterleaved", "no spread of vertex distances"),
                                          ("CesiumMilkTruck", "a carrier needs at least 320")])
def test_assets_too_small_are_refused_naming_what_would_fit(tmp_path, name, needle):
    import subprocess
    import sys

    out = tmp_path / "o.glb"
    run = subprocess.run([sys.executable, "-m", "meshmark.cli", "embed", str(ASSETS / f"{name}.glb"),
                          str(out), "--payload", "9f3a5c7e12b4d608"], capture_output=True, text=True)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("meshmark: error: ")
    assert needle in run.stderr


def test_a_textured_two_primitive_glb_is_marked_faithfully_and_read_after_ply(tmp_path):
    """The issue's end-to-end case: two primitives split along a UV seam, a texture, normals and a
    node transform; embedding changes POSITION (and moved normals) only; the mark is found after
    the marked GLB is converted to PLY and back."""
    from meshmark.demo import demo_mesh
    from meshmark.mesh import mesh_from_arrays
    from meshmark.watermark import detect, embed

    V, F = demo_mesh(subdivisions=5)
    east = V[F].mean(axis=1)[:, 0] > 0
    b = Builder()
    prims = []
    for side in (east, ~east):
        used = np.unique(F[side])                        # seam vertices appear in both primitives
        local = np.searchsorted(used, F[side])
        P = V[used].astype(np.float32)
        N = (P / np.linalg.norm(P, axis=1, keepdims=True)).astype(np.float32)
        UV = np.c_[np.arctan2(P[:, 1], P[:, 0]) / (2 * np.pi) + 0.5, P[:, 2] * 0.3 + 0.5]
        prims.append({"attributes": {"POSITION": b.acc(P, minmax=True), "NORMAL": b.acc(N),
                                     "TEXCOORD_0": b.acc(UV.astype(np.float32))},
                      "indices": b.acc(local.astype(np.uint32).ravel(), U32), "material": 0})
    image_view = b.view(_png())
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0, "rotation": [0.0, 0.3826834, 0.0, 0.9238795],
                      "translation": [1.0, 2.0, 3.0], "scale": [2.0, 2.0, 2.0]}],
           "meshes": [{"primitives": prims}],
           "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
           "textures": [{"source": 0, "sampler": 0}], "samplers": [{"magFilter": 9729}],
           "images": [{"bufferView": image_view, "mimeType": "image/png"}]}
    src = tmp_path / "asset.glb"
    src.write_bytes(b.glb(doc))
    mesh = load_mesh(src)
    bits = np.random.default_rng(5).integers(0, 2, 64)
    marked, report = embed(mesh, bits, key="glb")
    assert report.n_marked_regions >= 2
    out = tmp_path / "marked.glb"
    save_mesh(marked, out)
    d0, b0 = split_glb(src.read_bytes())
    d1, b1 = split_glb(out.read_bytes())
    positions = {p["attributes"]["POSITION"] for p in prims}
    normals = {p["attributes"]["NORMAL"] for p in prims}
    for key in ("asset", "scene", "scenes", "nodes", "meshes", "materials", "textures", "samplers",
                "images"):
        assert d1.get(key) == d0.get(key), key
    for a, (acc0, acc1) in enumerate(zip(d0["accessors"], d1["accessors"], strict=True)):
        if a in positions:
            acc0, acc1 = ({k: v for k, v in x.items() if k not in ("min", "max")} for x in (acc0, acc1))
        assert acc0 == acc1, a
        if a not in positions | normals:                 # UVs, indices: the same values
            assert np.array_equal(read_acc(d1, b1, a), read_acc(d0, b0, a)), a
    iv = d0["bufferViews"][image_view]
    iv1 = d1["bufferViews"][d1["images"][0]["bufferView"]]
    assert b1[iv1["byteOffset"]:iv1["byteOffset"] + iv1["byteLength"]] == \
        b0[iv["byteOffset"]:iv["byteOffset"] + iv["byteLength"]]
    back = load_mesh(out)
    assert np.array_equal(back.faces, mesh.faces)
    index = weld(mesh.vertices, mesh.faces).index         # no crack along the primitives' seam
    first = np.zeros(index.max() + 1, int)
    first[index[::-1]] = np.arange(len(index))[::-1]
    assert np.array_equal(back.vertices, back.vertices[first[index]])
    ply = tmp_path / "marked.ply"
    save_mesh(mesh_from_arrays(back.vertices, back.faces), ply)
    assert detect(load_mesh(ply), bits, key="glb").detected
