"""Attacks on a watermarked mesh, as in the 3D mesh watermarking benchmark.

Every attack is a pure function ``(V, F, …, seed) -> (V', F')``: it returns new arrays, never
modifies its inputs and is deterministic for a given ``seed`` (``numpy.random.default_rng(seed)``).
The paper (Section III-B, Table II) attacks the marked mesh with RST, Laplacian smoothing, additive
noise (0.1 %), quadric simplification (30 %) and cropping; the parameters follow the benchmark's
conventions (Wang et al., "A benchmark for 3D mesh watermarking", SMI 2010):

* noise amplitude is a percentage of the mean vertex distance to the centroid,
* Laplacian smoothing uses the umbrella operator with step λ = 0.03,
* quantization is to R bits over the bounding box.

Attacks that renumber vertices (cropping, re-ordering, subdivision, unwelding) accept
``return_map=True`` and then also return ``vertex_map``: for each output vertex, the index of the
input vertex it came from, or ``-1`` for a vertex the attack created. Attacks that only move
vertices or only re-triangulate (edge flips) keep the numbering, so their map is the identity and
they return none; vertex clustering makes every vertex anew (a mean of several) and has none.

The attacks live in modules by what they do to the mesh (all importable from here):
:mod:`~meshmark.attacks.moves` (vertices moved, faces kept), :mod:`~meshmark.attacks.resampling`
(a new sampling of the surface), :mod:`~meshmark.attacks.cropping` (part of the surface cut away)
and :mod:`~meshmark.attacks.connectivity` (the same surface described differently).
"""

from __future__ import annotations

from meshmark.attacks._common import (  # noqa: F401  (tests and benchmarks use the helpers)
    _check_fraction,
    _face_areas,
    _keep_faces,
    _unique_edges,
    umbrella_operator,
)
from meshmark.attacks.connectivity import flip_edges, flip_faces, reorder, unweld
from meshmark.attacks.cropping import crop_ball, crop_plane
from meshmark.attacks.moves import mirror, noise, quantize, similarity, smooth, stretch, taubin
from meshmark.attacks.resampling import cluster, simplify, subdivide

__all__ = [
    "cluster", "crop_ball", "crop_plane", "flip_edges", "flip_faces", "mirror", "noise", "quantize",
    "reorder", "similarity", "simplify", "smooth", "stretch", "subdivide", "taubin",
    "umbrella_operator", "unweld",
]
