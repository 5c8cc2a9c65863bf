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

The code: :mod:`~meshmark.io.gltf.common` (constants, the GLB/JSON container, accessor value
conversions, node transforms), :mod:`~meshmark.io.gltf.read` (buffers, accessors, Draco, the scene
→ :class:`~meshmark.io.core.Mesh`) and :mod:`~meshmark.io.gltf.write` (the faithful write-back and
the minimal file).
"""

from meshmark.io.gltf.read import load_gltf
from meshmark.io.gltf.write import write_gltf

__all__ = ["load_gltf", "write_gltf"]
