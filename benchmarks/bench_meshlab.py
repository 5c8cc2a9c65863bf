"""MeshLab's own filters, at their default settings, on marked meshes: is the mark still found?

    python benchmarks/bench_meshlab.py [MESH ...] [--methods joint,global] [--jobs 2]

What a user of MeshLab (or of pymeshlab in a pipeline) does to an asset in one click, none of it
used to choose the method's parameters, and none of it written here: each operation is MeshLab's
filter (pymeshlab, the ``bench`` extra) with its default parameters unless the name says otherwise.

* smoothing: ``taubin`` (λ 0.5, μ −0.53, 10 steps), ``laplacian`` (3 steps, cotangent weights),
  ``laplacian 1`` (one step), ``hc laplacian``, ``two-step`` (normal smoothing then fitting),
  ``surf-preserve`` (the surface-preserving Laplacian), ``unsharp`` (unsharp masking);
* noise: ``random 1 %`` (MeshLab's random vertex displacement, up to 1 % of the diagonal);
* subdivision: ``loop 1``, ``ls3 loop 1``, ``butterfly 1`` (one iteration where MeshLab's default
  is three; it splits only edges over its default length threshold, 1 % of the diagonal);
* re-meshing: ``qem 50 %`` and ``qem 90 %`` (quadric edge collapse to 50 % / 10 % of the faces),
  ``clustering`` (MeshLab's vertex clustering), ``iso remesh`` (isotropic explicit remeshing),
  ``flip curv`` (edge flips by curvature optimisation).

Same marking, detection and printed columns as ``benchmarks/bench_pipeline.py`` (whose runner this
uses): per operation the vertex count after it, the RMS and Hausdorff surface distance from the
marked mesh (× its diagonal), whether the mark is detected, the best correlation, the carriers
detected of those read, and whether the unmarked mesh after the same operation is detected (a false
positive; should never be).
"""

from __future__ import annotations

import bench_pipeline  # benchmarks/ is on the path: its runner, meshes and printed columns
import numpy as np


def _filter(name: str, **kwargs):
    """A MeshLab filter as an operation ``(V, F) -> (V', F')``."""

    def apply(V, F):
        import pymeshlab

        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(np.asarray(V, np.float64), np.asarray(F, np.int32)))
        getattr(ms, name)(**kwargs)
        m = ms.current_mesh()
        return np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)

    return apply


def operations() -> dict:
    return {
        "taubin": _filter("apply_coord_taubin_smoothing"),
        "laplacian": _filter("apply_coord_laplacian_smoothing"),
        "laplacian 1": _filter("apply_coord_laplacian_smoothing", stepsmoothnum=1),
        "hc laplacian": _filter("apply_coord_hc_laplacian_smoothing"),
        "two-step": _filter("apply_coord_two_steps_smoothing"),
        "surf-preserve": _filter("apply_coord_laplacian_smoothing_surface_preserving"),
        "unsharp": _filter("apply_coord_unsharp_mask"),
        "random 1 %": _filter("apply_coord_random_displacement"),
        "loop 1": _filter("meshing_surface_subdivision_loop", iterations=1),
        "ls3 loop 1": _filter("meshing_surface_subdivision_ls3_loop", iterations=1),
        "butterfly 1": _filter("meshing_surface_subdivision_butterfly", iterations=1),
        "qem 50 %": _filter("meshing_decimation_quadric_edge_collapse", targetperc=0.5),
        "qem 90 %": _filter("meshing_decimation_quadric_edge_collapse", targetperc=0.1),
        "clustering": _filter("meshing_decimation_clustering"),
        "iso remesh": _filter("meshing_isotropic_explicit_remeshing"),
        "flip curv": _filter("meshing_edge_flip_by_curvature_optimization"),
    }


def main() -> None:
    try:
        from importlib.metadata import version

        import pymeshlab  # noqa: F401
    except ImportError:
        raise SystemExit("bench_meshlab: needs pymeshlab (pip install -e \".[bench]\")") from None
    bench_pipeline.main("bench_meshlab", __doc__, f"; pymeshlab {version('pymeshlab')}")


if __name__ == "__main__":
    main()
