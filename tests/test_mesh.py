"""Tests of meshmark.mesh: faithful I/O round trips, validation of bad input, check_mesh truths, CLI."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapes import bumpy

from meshmark.cli import main
from meshmark.errors import MeshmarkError
from meshmark.mesh import (
    Mesh,
    check_mesh,
    load_mesh,
    mesh_from_arrays,
    save_mesh,
    stored_vertices,
)

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
BUNNY = MESHES / "bunny_npm.ply"

# --- small files written in code -------------------------------------------------------------

# a cube made of 6 quads, 8 vertices; per-vertex colours, normals, uvs
CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float) * 0.5 + 0.125
CUBE_Q = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
CUBE_C = (np.arange(24).reshape(8, 3) * 10).astype(np.uint8)
CUBE_N = (CUBE_V - CUBE_V.mean(0)).astype(np.float32)
CUBE_UV = np.stack([np.arange(8) / 8, 1 - np.arange(8) / 8], axis=1)


def _obj_text() -> str:
    out = ["# cube with everything", "mtllib cube.mtl", "o cube"]
    out += [f"v {x!r} {y!r} {z!r} {r / 255!r} {g / 255!r} {b / 255!r}"
            for (x, y, z), (r, g, b) in zip(CUBE_V.tolist(), CUBE_C.tolist(), strict=True)]
    out += [f"vt {u!r} {v!r}" for u, v in CUBE_UV.tolist()]
    out += [f"vn {a!r} {b!r} {c!r}" for a, b, c in CUBE_N.astype(float).tolist()]
    out += ["g side", "usemtl red", "s 1"]
    out += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in q) for q in CUBE_Q[:3]]
    out += ["f " + " ".join(f"{i - 8}/{i - 8}/{i - 8}" for i in q) for q in CUBE_Q[3:]]  # relative
    out += ["l 1 2", "# trailing comment"]
    return "\r\n".join(out) + "\r\n"  # CRLF on purpose: must survive verbatim


def _off_text() -> str:
    out = ["COFF", "# comment line", "8 6 12"]
    out += [f"{x!r} {y!r}  {z!r} {r} {g} {b} 255"
            for (x, y, z), (r, g, b) in zip(CUBE_V.tolist(), CUBE_C.tolist(), strict=True)]
    out += [f"4 {q[0]} {q[1]} {q[2]} {q[3]} 1 0 0" for q in CUBE_Q]  # face colours kept verbatim
    return "\n".join(out) + "\n"


def _ply_ascii_text() -> str:
    head = ["ply", "format ascii 1.0", "comment cube", "element vertex 8",
            "property float x", "property float y", "property double z",
            "property float nx", "property float ny", "property float nz",
            "property uchar red", "property uchar green", "property uchar blue",
            "property float s", "property float t", "property float quality",
            "element face 6", "property list uchar int vertex_indices", "property uchar flags",
            "element edge 1", "property int vertex1", "property int vertex2", "end_header"]
    body = []
    for i in range(8):
        x, y, z = CUBE_V[i]
        vals = [str(np.float32(x)), str(np.float32(y)), repr(float(z))]
        vals += [str(v) for v in CUBE_N[i]] + [str(int(c)) for c in CUBE_C[i]]
        vals += [str(np.float32(u)) for u in CUBE_UV[i]] + ["0.5"]
        body.append(" ".join(vals))
    body += [f"4 {' '.join(map(str, q))} {k}" for k, q in enumerate(CUBE_Q)]
    body += ["0 6"]
    return "\n".join(head + body) + "\n"


def _ply_binary_bytes(endian: str = "<") -> bytes:
    """Binary PLY: float32 xyz, extra vertex props, mixed tri/quad faces, a face prop, an edge element."""
    name = "binary_little_endian" if endian == "<" else "binary_big_endian"
    head = (f"ply\nformat {name} 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
            "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
            "property float nx\nproperty float ny\nproperty float nz\n"
            "element face 7\nproperty list uchar int vertex_indices\nproperty ushort tag\n"
            "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n")
    vdt = np.dtype([("x", endian + "f4"), ("y", endian + "f4"), ("z", endian + "f4"),
                    ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                    ("nx", endian + "f4"), ("ny", endian + "f4"), ("nz", endian + "f4")])
    v = np.zeros(8, vdt)
    v["x"], v["y"], v["z"] = CUBE_V.T
    v["red"], v["green"], v["blue"] = CUBE_C.T
    v["nx"], v["ny"], v["nz"] = CUBE_N.T
    faces = b""
    polys = [[0, 3, 2], [0, 2, 1]] + CUBE_Q[1:]  # first quad split: 2 triangles + 5 quads
    for k, p in enumerate(polys):
        faces += np.uint8(len(p)).tobytes() + np.array(p, endian + "i4").tobytes()
        faces += np.array([k], endian + "u2").tobytes()
    edge = np.array([0, 6], endian + "i4").tobytes()
    return head.encode() + v.tobytes() + faces + edge


def _stl_binary_bytes() -> bytes:
    m = trimesh.creation.icosphere(1)
    return trimesh.exchange.stl.export_stl(m)


def _stl_ascii_text() -> str:
    m = trimesh.creation.icosphere(1)
    return trimesh.exchange.stl.export_stl_ascii(m)


def _write(tmp_path: Path, name: str, content) -> Path:
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode("latin-1"))
    return p


SAMPLES = {
    "cube.obj": lambda: _obj_text().encode(),
    "cube.off": lambda: _off_text().encode(),
    "cube_ascii.ply": lambda: _ply_ascii_text().encode(),
    "cube_le.ply": lambda: _ply_binary_bytes("<"),
    "cube_be.ply": lambda: _ply_binary_bytes(">"),
    "sphere.stl": _stl_binary_bytes,
    "sphere_ascii.stl": lambda: _stl_ascii_text().encode(),
}


def _perturb(mesh: Mesh, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return mesh.vertices + rng.normal(scale=1e-3, size=mesh.vertices.shape)


def _file_type_round(mesh: Mesh, V: np.ndarray) -> np.ndarray:
    """What the file can hold of V: float32 where the file declares float."""
    kinds = mesh.source.coord_types
    return np.stack([V[:, a].astype(kinds[a]).astype(np.float64) for a in range(3)], axis=1)


# --- round trips -------------------------------------------------------------------------------


def test_real_mesh_round_trip_bit_exact(tmp_path):
    digest = hashlib.sha256(BUNNY.read_bytes()).hexdigest()
    m = load_mesh(BUNNY)
    assert m.format == "ply" and m.vertices.shape == (1839, 3) and m.faces.shape == (3674, 3)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    ref = trimesh.load(BUNNY, process=False)  # independent reader, keeps order
    np.testing.assert_array_equal(m.vertices, ref.vertices)
    np.testing.assert_array_equal(m.faces, ref.faces)
    # unchanged mesh -> byte-identical file
    save_mesh(m, tmp_path / "same.ply")
    assert (tmp_path / "same.ply").read_bytes() == BUNNY.read_bytes()
    # new positions: float64 full precision, everything else identical
    V = _perturb(m)
    out = tmp_path / "marked.ply"
    save_mesh(m.with_vertices(V), out)
    m2 = load_mesh(out)
    np.testing.assert_array_equal(m2.vertices, V)
    np.testing.assert_array_equal(m2.faces, m.faces)
    a, b = BUNNY.read_bytes(), out.read_bytes()
    assert len(a) == len(b) and a[: a.index(b"end_header")] == b[: b.index(b"end_header")]
    assert hashlib.sha256(BUNNY.read_bytes()).hexdigest() == digest  # input untouched


@pytest.mark.parametrize("name", list(SAMPLES))
def test_round_trip_all_formats(tmp_path, name):
    src = _write(tmp_path, name, SAMPLES[name]())
    original = src.read_bytes()
    m = load_mesh(src)
    # unchanged -> byte-identical
    save_mesh(m, tmp_path / ("same_" + name))
    assert (tmp_path / ("same_" + name)).read_bytes() == original
    V = _perturb(m, seed=1)
    out = tmp_path / ("new_" + name)
    save_mesh(m.with_vertices(V), out)
    m2 = load_mesh(out)
    assert m2.format == m.format
    np.testing.assert_array_equal(m2.vertices, _file_type_round(m, V))
    np.testing.assert_array_equal(m2.faces, m.faces)
    assert [p.tolist() for p in m2.polygons] == [p.tolist() for p in m.polygons]
    assert m2.vertex_attributes.keys() == m.vertex_attributes.keys()
    for k, a in m.vertex_attributes.items():
        assert m2.vertex_attributes[k].dtype == a.dtype
        np.testing.assert_array_equal(m2.vertex_attributes[k], a)
    assert src.read_bytes() == original
    # a second save of the reloaded mesh with the same positions changes nothing
    save_mesh(m2.with_vertices(m2.vertices), tmp_path / ("again_" + name))
    assert (tmp_path / ("again_" + name)).read_bytes() == out.read_bytes()


def test_text_formats_keep_non_vertex_lines_verbatim(tmp_path):
    for name in ("cube.obj", "cube.off", "cube_ascii.ply", "sphere_ascii.stl"):
        src = _write(tmp_path, name, SAMPLES[name]())
        m = load_mesh(src)
        out = tmp_path / ("new_" + name)
        save_mesh(m.with_vertices(_perturb(m)), out)
        a = src.read_bytes().splitlines(keepends=True)
        b = out.read_bytes().splitlines(keepends=True)
        assert len(a) == len(b)
        vline = set(m.source.loc.ravel().tolist())
        if name.endswith(".ply"):
            vline = {i + len(m.source.header.splitlines()) for i in vline}
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if i in vline:
                assert x != y
                # tokens after the coordinates (colours, normals, uvs) unchanged
                skip = 4 if name.endswith(".obj") or name.endswith(".stl") else 3
                assert x.split()[skip:] == y.split()[skip:]
            else:
                assert x == y, (name, i)


def test_attributes_parsed(tmp_path):
    obj = load_mesh(_write(tmp_path, "c.obj", _obj_text()))
    np.testing.assert_allclose(obj.vertex_attributes["color"] * 255, CUBE_C)
    np.testing.assert_array_equal(obj.vertex_attributes["uv"], CUBE_UV)
    np.testing.assert_array_equal(obj.vertex_attributes["normal"], CUBE_N.astype(float))
    assert obj.faces.shape == (12, 3) and len(obj.polygons) == 6
    off = load_mesh(_write(tmp_path, "c.off", _off_text()))
    assert off.vertex_attributes["color"].dtype == np.uint8
    np.testing.assert_array_equal(off.vertex_attributes["color"][:, :3], CUBE_C)
    ply = load_mesh(_write(tmp_path, "c.ply", _ply_ascii_text()))
    np.testing.assert_array_equal(ply.vertex_attributes["color"], CUBE_C)
    np.testing.assert_array_equal(ply.vertex_attributes["normal"], CUBE_N)
    assert ply.vertex_attributes["uv"].shape == (8, 2) and "quality" in ply.vertex_attributes
    for endian in "<>":
        b = load_mesh(_write(tmp_path, "b.ply", _ply_binary_bytes(endian)))
        np.testing.assert_array_equal(b.vertices, CUBE_V.astype(np.float32))
        np.testing.assert_array_equal(b.vertex_attributes["color"], CUBE_C)
        assert b.faces.shape == (12, 3) and [len(p) for p in b.polygons] == [3, 3, 4, 4, 4, 4, 4]
    # all formats give the same cube geometry (fan triangulation is deterministic)
    np.testing.assert_array_equal(obj.faces, off.faces)
    np.testing.assert_array_equal(obj.faces, ply.faces)
    for m in (obj, off, ply):
        r = check_mesh(m.vertices, m.faces)
        assert (r.n_vertices, r.n_faces, r.n_edges, r.genus, r.is_closed) == (8, 12, 18, 0, True)


def test_float32_file_writes_float32(tmp_path):
    m = load_mesh(_write(tmp_path, "b.ply", _ply_binary_bytes("<")))
    V = _perturb(m)
    save_mesh(m.with_vertices(V), tmp_path / "o.ply")
    m2 = load_mesh(tmp_path / "o.ply")
    assert not np.array_equal(m2.vertices, V)  # float64 precision does not fit...
    np.testing.assert_array_equal(m2.vertices, V.astype(np.float32))  # ...float32 is kept exactly
    with pytest.raises(MeshmarkError, match="overflow"):
        save_mesh(m.with_vertices(V * 1e39), tmp_path / "o.ply")
    assert load_mesh(tmp_path / "o.ply").vertices.tolist() == m2.vertices.tolist()


def test_stl_merges_duplicated_corners(tmp_path):
    m = load_mesh(_write(tmp_path, "s.stl", _stl_binary_bytes()))
    ico = trimesh.creation.icosphere(1)
    assert m.vertices.shape == ico.vertices.shape and m.faces.shape == ico.faces.shape
    r = check_mesh(m.vertices, m.faces)
    assert r.is_closed and r.genus == 0 and r.n_components == 1
    a = load_mesh(_write(tmp_path, "a.stl", _stl_ascii_text()))
    np.testing.assert_allclose(a.vertices, m.vertices, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(a.faces, m.faces)


def test_cross_family_and_in_code_meshes(tmp_path):
    m = load_mesh(_write(tmp_path, "c.obj", _obj_text()))
    for ext in ("ply", "off", "obj", "stl"):
        save_mesh(m, tmp_path / f"x.{ext}")
        m2 = load_mesh(tmp_path / f"x.{ext}")
        if ext == "stl":
            # STL: vertices re-derived from facet corners (first-appearance order), float32
            np.testing.assert_array_equal(m2.vertices[m2.faces],
                                          m.vertices[m.faces].astype(np.float32))
            continue
        np.testing.assert_array_equal(m2.vertices, m.vertices)
        assert [p.tolist() for p in m2.polygons] == [p.tolist() for p in m.polygons]
        if ext == "obj":  # same family: written back faithfully, float colours as in the file
            np.testing.assert_array_equal(m2.vertex_attributes["color"],
                                          m.vertex_attributes["color"])
        else:  # generic writer: colours as uchar
            np.testing.assert_array_equal(m2.vertex_attributes["color"][:, :3],
                                          np.round(m.vertex_attributes["color"] * 255))
    ico = trimesh.creation.icosphere(2)
    c = mesh_from_arrays(ico.vertices, ico.faces)
    assert c.format == "ply"
    for ext in ("ply", "obj", "off"):
        save_mesh(c, tmp_path / f"ico.{ext}")
        back = load_mesh(tmp_path / f"ico.{ext}")
        np.testing.assert_array_equal(back.vertices, ico.vertices)
        np.testing.assert_array_equal(back.faces, ico.faces)


def test_with_vertices_validates():
    ico = trimesh.creation.icosphere(1)
    m = mesh_from_arrays(ico.vertices, ico.faces)
    with pytest.raises(MeshmarkError, match="shape"):
        m.with_vertices(ico.vertices[:-1])
    bad = ico.vertices.copy()
    bad[3, 1] = np.nan
    with pytest.raises(MeshmarkError, match="NaN"):
        m.with_vertices(bad)
    m2 = m.with_vertices(ico.vertices * 2)
    assert m2.faces is m.faces and np.array_equal(m2.vertices, ico.vertices * 2)
    with pytest.raises(MeshmarkError):
        mesh_from_arrays(ico.vertices, ico.faces + 1000)


# --- writing safety ------------------------------------------------------------------------------


def test_save_is_atomic_and_never_clobbers_on_error(tmp_path):
    m = load_mesh(_write(tmp_path, "b.ply", _ply_binary_bytes("<")))
    out = tmp_path / "out.ply"
    out.write_bytes(b"precious")
    with pytest.raises(MeshmarkError):
        save_mesh(m.with_vertices(m.vertices * 1e39), out)  # float32 overflow, raised before writing
    assert out.read_bytes() == b"precious"
    with pytest.raises(MeshmarkError, match="input"):
        save_mesh(m, tmp_path / "b.ply")  # never overwrite the input
    with pytest.raises(MeshmarkError, match="directory"):
        save_mesh(m, tmp_path / "missing_dir" / "x.ply")
    with pytest.raises(MeshmarkError, match="extension"):
        save_mesh(m, tmp_path / "x.xyz")
    save_mesh(m, out)
    assert out.read_bytes() == (tmp_path / "b.ply").read_bytes()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["b.ply", "out.ply"]  # no temp files left behind


@pytest.mark.parametrize("fail", ["fsync", "replace", "interrupt"])
def test_save_failing_mid_write_leaves_the_old_file_and_no_temp(tmp_path, monkeypatch, fail):
    # the failures the first test cannot reach: they happen inside atomic_write, after the temp
    # file exists (a full disk at fsync, a failing rename, SIGINT while writing)
    import meshmark.mesh as mm

    m = load_mesh(_write(tmp_path, "b.ply", _ply_binary_bytes("<")))
    out = tmp_path / "out.ply"
    out.write_bytes(b"precious")

    def boom(*args, **kwargs):
        if fail == "interrupt":
            raise KeyboardInterrupt
        raise OSError(28, "No space left on device")

    if fail == "fsync":
        monkeypatch.setattr(mm.os, "fsync", boom)
    elif fail == "replace":
        monkeypatch.setattr(mm.os, "replace", boom)
    else:
        real_fdopen = os.fdopen

        class Interrupted:
            def __init__(self, fh):
                self.fh = fh

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.fh.close()

            def write(self, data):
                self.fh.write(data[: len(data) // 2])  # half of it, then Ctrl-C
                boom()

        monkeypatch.setattr(mm.os, "fdopen", lambda fd, mode: Interrupted(real_fdopen(fd, mode)))
    with pytest.raises((OSError, MeshmarkError, KeyboardInterrupt)):
        save_mesh(m, out)
    monkeypatch.undo()
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.ply", "out.ply"]


# --- bad input -----------------------------------------------------------------------------------

_TRI = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"


def _bad_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = _ply_binary_bytes("<")
    cases = {
        "missing": (tmp_path / "nope.ply", "no such file"),
        "empty": (_write(tmp_path, "empty.obj", b""), "empty"),
        "truncated binary ply": (_write(tmp_path, "trunc.ply", good[: len(good) - 30]),
                                 "truncated"),
        "unknown extension": (_write(tmp_path, "mesh.xyz", _TRI), "extension"),
        "nan": (_write(tmp_path, "nan.off", _TRI.replace("1 0 0\n", "nan 0 0\n")), "NaN"),
        "inf": (_write(tmp_path, "inf.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n"), "inf"),
        "index out of range": (_write(tmp_path, "oob.off", _TRI.replace("3 0 1 2", "3 0 1 7")),
                               "out of range"),
        "obj index out of range": (_write(tmp_path, "oob.obj",
                                          "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"), "out of range"),
        "zero faces": (_write(tmp_path, "nofaces.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"),
                       "no faces"),
        "two vertices": (_write(tmp_path, "two.obj", "v 0 0 0\nv 1 0 0\nf 1 2 1\n"),
                         "2 vertices"),
        "two-vertex face": (_write(tmp_path, "f2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n"),
                            "at least 3"),
        "stl nan": (_write(tmp_path, "nan.stl",
                           "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"
                           "vertex nan 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n"), "NaN"),
        "truncated stl": (_write(tmp_path, "t.stl", _stl_binary_bytes()[:-7]), "truncated"),
        "garbage ply": (_write(tmp_path, "g.ply", b"\x00\x01garbage"), "PLY"),
    }
    return cases


def test_bad_input_load_mesh(tmp_path):
    for what, (path, needle) in _bad_inputs(tmp_path).items():
        with pytest.raises(MeshmarkError) as ei:
            load_mesh(path)
        msg = str(ei.value)
        assert "\n" not in msg and path.name in msg, what
        assert needle.lower() in msg.lower(), (what, msg)


def test_bad_input_cli_exit_2(tmp_path, capsys):
    for what, (path, _) in _bad_inputs(tmp_path).items():
        assert main(["info", str(path)]) == 2, what
        err = capsys.readouterr().err
        assert err.startswith("meshmark: error:") and err.count("\n") == 1, (what, err)
        assert "Traceback" not in err


def test_cli_info_text_json_and_subprocess(tmp_path, capsys):
    assert main(["info", str(BUNNY), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["path"] == str(BUNNY) and d["format"] == "ply"
    assert (d["n_vertices"], d["n_faces"], d["genus"], d["n_components"]) == (1839, 3674, 0, 1)
    assert main(["info", str(_write(tmp_path, "c.obj", _obj_text()))]) == 0
    out = capsys.readouterr().out
    assert "vertices            8" in out and "6 faces in the file" in out
    bad = _write(tmp_path, "bad.ply", _ply_binary_bytes("<")[:-40])
    r = subprocess.run([sys.executable, "-m", "meshmark.cli", "info", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("meshmark: error:")
    assert "truncated" in r.stderr and "Traceback" not in r.stderr


# --- check_mesh truths -----------------------------------------------------------------------


def _tm(m):
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_check_closed_surfaces_genus():
    for mk, genus in ((trimesh.creation.icosphere(2), 0), (trimesh.creation.torus(1, 0.3), 1),
                      (trimesh.creation.box(), 0)):
        r = check_mesh(*_tm(mk))
        assert r.genus == genus and r.euler_characteristic == mk.euler_number
        assert r.is_closed and r.is_manifold and r.is_oriented and r.n_boundary_loops == 0
    # two disjoint spheres: 2 components, chi = 4, genus 0
    a = trimesh.creation.icosphere(1)
    b = a.copy()
    b.apply_translation([5, 0, 0])
    V, F = _tm(trimesh.util.concatenate([a, b]))
    r = check_mesh(V, F)
    assert (r.n_components, r.euler_characteristic, r.genus) == (2, 4, 0)
    assert r.bbox_diagonal == pytest.approx(np.linalg.norm(V.max(0) - V.min(0)))


def test_check_real_meshes_genus():
    for name, genus in (("bunny_npm.ply", 0), ("casting.ply", 9), ("elephant_12471v.ply", 3)):
        m = load_mesh(MESHES / name)
        r = check_mesh(m.vertices, m.faces)
        assert r.genus == genus and r.is_closed and r.n_components == 1, name


def test_check_boundaries_and_defects():
    # open cylinder (annulus): 2 boundary loops, genus 0, chi 0
    cyl = trimesh.creation.cylinder(radius=1, height=2, sections=16)
    V, F = _tm(cyl)
    z = V[:, 2]
    keep = ~np.all(np.abs(z[F]) > 0.99, axis=1) | ~np.any(np.linalg.norm(V[F][..., :2],
                                                                         axis=2) < 1e-9, axis=1)
    Fo = F[keep]
    r = check_mesh(V, Fo)
    assert (r.n_boundary_loops, r.genus, r.euler_characteristic) == (2, 0, 0)
    assert r.n_unreferenced_vertices == 2 and not r.is_closed  # the two cap centres
    # a grid with one removed face: disk with a hole -> b = 2
    g = _grid(4)
    r = check_mesh(g[0], np.delete(g[1], 9, axis=0))
    assert (r.n_boundary_loops, r.genus, r.n_components) == (2, 0, 1)
    # bow-tie: two triangles sharing one vertex -> a non-manifold vertex
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    r = check_mesh(V, np.array([[0, 1, 2], [0, 3, 4]]))
    assert (r.n_nonmanifold_vertices, r.n_boundary_loops, r.genus) == (1, 2, None)
    # three triangles on one edge -> a non-manifold edge
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    r = check_mesh(V, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))
    assert r.n_nonmanifold_edges == 1 and not r.is_manifold and r.genus is None
    # degenerate faces: repeated index and zero area; one flipped face breaks orientation
    ico = trimesh.creation.icosphere(1)
    V, F = _tm(ico)
    F2 = np.vstack([F, [[0, 0, 1]]])
    V3 = np.vstack([V, [[0, 0, 0], [1, 0, 0], [2, 0, 0]]])
    F3 = np.vstack([F, [[len(V), len(V) + 1, len(V) + 2]]])
    assert check_mesh(V, F2).n_degenerate_faces == 1
    assert check_mesh(V3, F3).n_degenerate_faces == 1
    Ff = F.copy()
    Ff[0] = Ff[0, ::-1]
    r = check_mesh(V, Ff)
    assert not r.is_oriented and r.is_closed and r.genus == 0


def test_check_moebius_strip_has_no_genus():
    k = 12
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    V = np.concatenate([np.stack([np.cos(t) * (1 + s * np.cos(t / 2)),
                                  np.sin(t) * (1 + s * np.cos(t / 2)),
                                  s * np.sin(t / 2)], axis=1) for s in (-0.3, 0.3)])
    F = []
    for i in range(k):
        j = (i + 1) % k
        a, b, c, d = i, j, k + i, k + j
        if j == 0:  # the half twist: the strips swap sides
            b, d = d, b
        F += [[a, b, c], [b, d, c]]
    r = check_mesh(V, np.array(F))
    assert r.n_boundary_loops == 1 and r.euler_characteristic == 0 and r.genus is None


def _grid(n: int):
    x, y = np.meshgrid(np.arange(n), np.arange(n))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1).astype(float)
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            F += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    return V, np.array(F)


def test_report_to_dict_json():
    ico = trimesh.creation.icosphere(1)
    d = check_mesh(*_tm(ico)).to_dict()
    json.dumps(d, allow_nan=False)
    assert d["n_vertices"] == 42 and d["genus"] == 0


def test_check_mesh_rejects_bad_arrays():
    with pytest.raises(MeshmarkError):
        check_mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(MeshmarkError):
        check_mesh(np.full((3, 3), np.nan), np.array([[0, 1, 2]]))
    with pytest.raises(MeshmarkError):
        check_mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))


# --- fuzzing ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(SAMPLES)),
       edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255), st.sampled_from("sid")),
                      min_size=1, max_size=6),
       cut=st.one_of(st.none(), st.floats(0, 1)))
def test_fuzz_loaders_raise_only_meshmark_error(fuzz_dir, name, edits, cut):
    data = bytearray(SAMPLES[name]())
    for where, byte, op in edits:
        i = min(int(where * len(data)), len(data) - 1)
        if op == "s":
            data[i] = byte
        elif op == "i":
            data.insert(i, byte)
        else:
            del data[i]
    if cut is not None:
        data = data[: int(cut * len(data))]
    p = fuzz_dir / name
    p.write_bytes(bytes(data))
    try:
        m = load_mesh(p)
    except MeshmarkError as exc:
        assert "\n" not in str(exc)
        return
    # whatever loads is valid and can be written back and re-read
    assert np.all(np.isfinite(m.vertices)) and m.faces.min() >= 0
    assert m.faces.max() < len(m.vertices)
    out = fuzz_dir / ("out_" + name)
    save_mesh(m.with_vertices(m.vertices), out)
    assert load_mesh(out).vertices.shape == m.vertices.shape


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 60).flatmap(lambda n: st.tuples(
    st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=3 * n))))
def test_components_match_scipy(graph):
    # mesh._components is a numpy union-find (importing scipy's graph module was half of
    # `meshmark info`): the same count and the same labels as scipy's connected_components
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from meshmark.mesh import _components

    n, edges = graph
    a = np.array([e[0] for e in edges], dtype=np.int64)
    b = np.array([e[1] for e in edges], dtype=np.int64)
    want = connected_components(coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n, n)),
                                directed=False)
    count, labels = _components(n, a, b)
    assert count == want[0]
    np.testing.assert_array_equal(labels, want[1])


def test_info_does_not_import_scipy(tmp_path):
    # `meshmark info` should start fast (issue 9): nothing on its path needs scipy
    V, F = trimesh.creation.icosphere(subdivisions=2).vertices, trimesh.creation.icosphere(
        subdivisions=2).faces
    path = tmp_path / "s.ply"
    save_mesh(mesh_from_arrays(V, F), path)
    code = ("import sys; from meshmark.cli import main; main(['info', sys.argv[1], '--json']); "
            "print('SCIPY' if any(m.startswith('scipy') for m in sys.modules) else 'NOSCIPY', "
            "file=sys.stderr)")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip().endswith("NOSCIPY"), out.stderr


def test_stored_vertices_are_what_the_file_type_keeps(tmp_path):
    # what save_mesh then load_mesh would give, without writing: float32 in a PLY of 'float',
    # binary STL and GLB; every digit in a PLY of 'double' and in OBJ
    V, F = bumpy(2)
    V = V + 1e4                                   # far from the origin: float32 keeps ~1e-3
    rng = np.random.default_rng(0)
    W = V + 1e-4 * rng.normal(size=V.shape)
    single = tmp_path / "single.ply"
    trimesh.Trimesh(V, F, process=False).export(single)   # trimesh writes 'property float'
    mesh = load_mesh(single)
    f32 = W.astype(np.float32).astype(np.float64)
    assert np.array_equal(stored_vertices(mesh.with_vertices(W), single), f32)
    assert np.array_equal(stored_vertices(mesh.with_vertices(W), tmp_path / "x.stl"), f32)
    assert np.array_equal(stored_vertices(mesh.with_vertices(W), tmp_path / "x.glb"), f32)
    double = tmp_path / "double.ply"
    save_mesh(mesh_from_arrays(V, F), double)
    mesh = load_mesh(double)
    assert np.array_equal(stored_vertices(mesh.with_vertices(W), double), W)
    assert np.array_equal(stored_vertices(mesh.with_vertices(W), tmp_path / "x.obj"), W)
    assert not (tmp_path / "x.stl").exists() and not (tmp_path / "x.glb").exists()
