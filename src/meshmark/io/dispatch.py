"""Loading and saving by file suffix: :func:`load_mesh`, :func:`save_mesh`, :func:`mesh_from_arrays`.

The format modules below do the work; glTF/GLB (:mod:`meshmark.io.gltf`) is imported on first use.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.io.core import Mesh, _check_arrays, _colors_u8, _fail, _read, atomic_write
from meshmark.io.faithful import _write_faithful
from meshmark.io.obj import _load_obj, _write_generic_obj
from meshmark.io.off import _load_off, _write_generic_off
from meshmark.io.ply import _load_ply, _write_generic_ply
from meshmark.io.stl import _load_stl, _write_generic_stl

__all__ = ["load_mesh", "mesh_from_arrays", "save_mesh", "stored_vertices"]

_SUFFIX_FORMAT = {".ply": "ply", ".obj": "obj", ".off": "off", ".stl": "stl", ".gltf": "gltf", ".glb": "glb"}


def _format_of(path: Path) -> str:
    fmt = _SUFFIX_FORMAT.get(path.suffix.lower())
    if fmt is None:
        raise _fail(path, f"unknown mesh file extension {path.suffix or '(none)'!r} "
                          "(expected .ply, .obj, .off, .stl, .gltf or .glb)")
    return fmt


# --- public loading ----------------------------------------------------------------------------

def _load_gltf(path: Path, data: bytes) -> Mesh:
    from meshmark.io.gltf import load_gltf  # imported here: only a glTF/GLB file loads glTF support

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


def _write_generic(mesh: Mesh, fmt: str) -> bytes:
    """Positions + original polygons (+ colours, normals, uvs where simple) in a fresh file."""
    V = mesh.vertices
    counts, flat = mesh._polygon_arrays()
    polys = np.split(flat, np.cumsum(counts)[:-1])
    col = _colors_u8(mesh)
    nrm = mesh.vertex_attributes.get("normal")
    uv = mesh.vertex_attributes.get("uv")
    if fmt == "stl":
        return _write_generic_stl(V, mesh.faces)
    if fmt == "obj":
        return _write_generic_obj(V, polys, col, nrm, uv)
    if fmt == "off":
        return _write_generic_off(V, polys, col)
    # PLY, binary little endian, double positions
    return _write_generic_ply(V, counts, flat, polys, col, nrm, uv)


def save_mesh(mesh: Mesh, path, *, recompute_normals: bool = True) -> None:
    """Write ``mesh`` to ``path`` atomically (temp file in the same directory + rename).

    The format comes from the suffix. If it is the family the mesh was loaded from, the file is written
    back faithfully (only changed coordinates differ; see :mod:`meshmark.io`). Otherwise (or for a
    mesh made in code) positions, original polygons and colours (PLY/OBJ also normals, uvs) are written
    generically: binary little-endian PLY with double positions, OBJ/OFF with full-precision text,
    binary STL (float32). Refuses to overwrite the file the mesh was loaded from.

    ``.gltf``/``.glb`` go through :func:`meshmark.io.gltf.write_gltf`: a glTF-loaded mesh is written back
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
    data = _encode(mesh, path, fmt, recompute_normals)
    try:
        atomic_write(path, data)
    except OSError as exc:
        raise _fail(path, f"cannot write file ({exc.strerror or exc})") from None


def _encode(mesh: Mesh, path: Path, fmt: str, recompute_normals: bool = True) -> bytes:
    """The bytes :func:`save_mesh` writes to ``path``."""
    src = mesh.source
    V = mesh.vertices
    if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
        raise _fail(path, "mesh vertices must be a finite (n, 3) array")
    if fmt in ("gltf", "glb"):
        from meshmark.io.gltf import write_gltf

        return write_gltf(mesh, path, fmt, recompute_normals=recompute_normals)
    if src is not None and src.kind.split("-")[0] == fmt and V.shape == src.vertices.shape:
        return _write_faithful(mesh, path)
    return _write_generic(mesh, fmt)


def stored_vertices(mesh: Mesh, path) -> np.ndarray:
    """The vertex positions that loading ``path`` would give after ``save_mesh(mesh, path)``,
    without writing it: what the file's coordinate type keeps of ``mesh.vertices`` (float32 in a
    binary PLY of ``float``, STL and glTF — where an accessor is quantized, its integer grid).

    The embedder verifies its mark on these, so that what it reports is what the written file
    holds: float32 keeps 7 significant digits, and a scan stored in site coordinates 10⁴ × its
    size from the origin keeps only 1e-3 of its size — as much as the mark moves vertices."""
    path = Path(path)
    fmt = _format_of(path)
    # (normals are not recomputed: they do not change the positions)
    back = _LOADERS[fmt](path, _encode(mesh, path, fmt, recompute_normals=False))
    if back.vertices.shape == mesh.vertices.shape and np.array_equal(back.faces, mesh.faces):
        return back.vertices
    if back.faces.shape == mesh.faces.shape:
        # a format without shared vertices (STL) writes the faces' corners in order; loading it
        # numbers the distinct corners anew — each vertex is where its corners went
        out = mesh.vertices.copy()
        out[mesh.faces.ravel()] = back.vertices[back.faces.ravel()]
        return out
    raise _fail(path, f"the {fmt.upper()} writer does not keep this mesh's faces "
                      f"({len(mesh.faces)} written as {len(back.faces)})")
