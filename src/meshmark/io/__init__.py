"""Mesh I/O (PLY, OBJ, OFF, STL, glTF/GLB) that keeps the file as it is.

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

One module per format, each with its loader and its generic writer: :mod:`meshmark.io.ply`,
:mod:`meshmark.io.obj`, :mod:`meshmark.io.off`, :mod:`meshmark.io.stl` and :mod:`meshmark.io.gltf`
(imported only when a glTF/GLB file is read or written). :mod:`meshmark.io.core` holds :class:`Mesh`
and the helpers the formats share, :mod:`meshmark.io.faithful` the faithful writer of the four
simple formats, :mod:`meshmark.io.dispatch` :func:`load_mesh`, :func:`save_mesh` and
:func:`mesh_from_arrays` (format chosen by suffix). The public import path stays
:mod:`meshmark.mesh`, which re-exports these names.
"""

from meshmark.io.core import Mesh, atomic_write, file_sha256
from meshmark.io.dispatch import load_mesh, mesh_from_arrays, save_mesh, stored_vertices

__all__ = ["Mesh", "atomic_write", "file_sha256", "load_mesh", "mesh_from_arrays", "save_mesh",
           "stored_vertices"]
