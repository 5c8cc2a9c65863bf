"""What every format module shares: :class:`Mesh`, its private :class:`_Source`, and small helpers.

The helpers: one-line errors naming the file (:func:`_fail`), reading a file (:func:`_read`), text
lines kept byte-exact (:func:`_lines_of`), fan triangulation (:func:`_fan`), the validation every loader
ends with (:func:`_finish`), the array check of :func:`~meshmark.io.dispatch.mesh_from_arrays` and
:func:`~meshmark.mesh.check_mesh` (:func:`_check_arrays`), colours as bytes for the generic writers
(:func:`_colors_u8`) and :func:`atomic_write`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from meshmark.errors import MeshmarkError

__all__ = ["Mesh", "atomic_write"]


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
    format : ``"ply" | "obj" | "off" | "stl" | "gltf" | "glb"`` (glTF: see :mod:`meshmark.io.gltf`).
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


# --- small helpers ---------------------------------------------------------------------------


def _fail(path, msg: str) -> MeshmarkError:
    msg = " ".join(str(msg).split())  # one line, always
    return MeshmarkError(f"{path}: {msg}" if path is not None else msg)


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


def _colors_u8(mesh: Mesh):
    c = mesh.vertex_attributes.get("color")
    if c is None or c.ndim != 2 or c.shape[1] not in (3, 4):
        return None
    if np.issubdtype(c.dtype, np.integer):
        return np.clip(c, 0, 255).astype(np.uint8)
    c = np.asarray(c, np.float64)
    scale = 255.0 if c.max(initial=0) <= 1.0 else 1.0
    return np.clip(np.round(c * scale), 0, 255).astype(np.uint8)


def file_sha256(path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks (what reports and registries record)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
