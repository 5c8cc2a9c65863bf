"""Distortion and robustness metrics: surface distances (Metro, eq. 14), correlation (eq. 15), BER.

Surface distances follow Metro's approach (Cignoni et al. 1998), which the paper uses to report the
Hausdorff distance HD = max{h(M1), h(M2)} (eq. 14): points are sampled on each surface with density
proportional to area, and each sample's *exact* distance to the other surface (closest point on any
triangle) is computed. The point-to-triangle queries use libigl's AABB tree
(``igl.point_mesh_squared_distance``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays
from meshmark.statistics import (  # eq. 15, one implementation for detection and metrics
    check_bit_vectors,
    correlation,
)

__all__ = [
    "bit_error_rate", "correlation", "hausdorff_distance", "max_displacement", "moved_surface_rms",
    "sample_surface", "surface_distances",
]


def _check_count(n, name: str) -> int:
    try:
        k = int(n)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{name} must be an integer, got {n!r}") from None
    if k != n or k < 1:
        raise MeshmarkError(f"{name} must be a positive integer, got {n}")
    return k


def sample_surface(V, F, n, *, seed=0, return_faces=False):
    """``n`` points uniformly distributed over the surface (area-weighted, as Metro samples faces).

    A face is drawn with probability proportional to its area, then a point uniformly inside it
    (square-root barycentric trick). Returns ``(n, 3)`` points, plus their face indices if
    ``return_faces``.
    """
    V, F = check_arrays(V, F, name="sample_surface")
    n = _check_count(n, "number of samples")
    area = 0.5 * np.linalg.norm(
        np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1
    )
    total = area.sum()
    if not total > 0:
        raise MeshmarkError("sample_surface: mesh has zero surface area")
    rng = np.random.default_rng(seed)
    # inverse-CDF draw of faces: exact for any area distribution, O(n log m)
    cdf = np.cumsum(area)
    face = np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], size=n), side="right")
    face = np.minimum(face, F.shape[0] - 1)
    r1 = np.sqrt(rng.uniform(size=n))
    r2 = rng.uniform(size=n)
    a, b, c = V[F[face, 0]], V[F[face, 1]], V[F[face, 2]]
    P = (1.0 - r1)[:, None] * a + (r1 * (1.0 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    return (P, face) if return_faces else P


def _point_distances(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Exact unsigned distance from each point to the triangle mesh (V, F)."""
    import igl  # lazy: importing libigl costs ~0.3 s

    d2, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), V, F)
    return np.sqrt(np.maximum(np.asarray(d2, dtype=np.float64), 0.0))


def _bbox_diagonal(V: np.ndarray) -> float:
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


@dataclass(frozen=True)
class OneSidedDistance:
    """Distances from the samples of one surface to the other surface."""

    max: float  #: over the surface samples and (if included) the vertices
    mean: float  #: over the area-weighted surface samples
    rms: float  #: over the area-weighted surface samples


@dataclass(frozen=True)
class SurfaceDistances:
    """Metro-style distances between two surfaces (absolute units and relative to a diagonal).

    ``forward`` samples mesh 1 and measures to mesh 2, ``backward`` the reverse. The two-sided
    values are the larger of the two sides, as eq. 14 defines HD = max{h(M1), h(M2)} (Metro reports
    RMS and mean the same way). ``diagonal`` is the bounding-box diagonal of mesh 1, the reference.
    """

    hausdorff: float
    rms: float
    mean: float
    forward: OneSidedDistance
    backward: OneSidedDistance
    diagonal: float
    n_samples: int

    @property
    def hausdorff_relative(self) -> float:
        """Hausdorff distance divided by the bounding-box diagonal of mesh 1."""
        return self.hausdorff / self.diagonal if self.diagonal > 0 else 0.0

    @property
    def rms_relative(self) -> float:
        return self.rms / self.diagonal if self.diagonal > 0 else 0.0

    @property
    def mean_relative(self) -> float:
        return self.mean / self.diagonal if self.diagonal > 0 else 0.0

    def as_dict(self) -> dict:
        return {
            "hausdorff": self.hausdorff,
            "rms": self.rms,
            "mean": self.mean,
            "hausdorff_relative": self.hausdorff_relative,
            "rms_relative": self.rms_relative,
            "mean_relative": self.mean_relative,
            "forward": vars(self.forward).copy(),
            "backward": vars(self.backward).copy(),
            "diagonal": self.diagonal,
            "n_samples": self.n_samples,
        }


def _one_side(Va, Fa, Vb, Fb, n, seed, include_vertices) -> OneSidedDistance:
    P = sample_surface(Va, Fa, n, seed=seed)
    d = _point_distances(P, Vb, Fb)
    dmax = float(d.max())
    if include_vertices:
        # Metro also samples vertices: they are where a vertex-moving distortion peaks.
        used = np.unique(Fa)
        dmax = max(dmax, float(_point_distances(Va[used], Vb, Fb).max()))
    return OneSidedDistance(max=dmax, mean=float(d.mean()), rms=float(np.sqrt(np.mean(d * d))))


def surface_distances(V1, F1, V2, F2, *, n_samples=200_000, seed=0, include_vertices=True):
    """Two-sided Metro distances between surfaces (V1, F1) and (V2, F2).

    Parameters
    ----------
    V1, F1, V2, F2 : the two triangle meshes (any vertex counts, any connectivity).
    n_samples : int
        Area-weighted samples drawn on *each* surface.
    seed : int
        Seed for the sampling (side 2 uses ``seed + 1``).
    include_vertices : bool
        Also measure from every referenced vertex (for the maxima only; mean and RMS are over the
        area-weighted samples so that they estimate surface integrals).

    Returns
    -------
    SurfaceDistances
    """
    V1, F1 = check_arrays(V1, F1, name="mesh 1")
    V2, F2 = check_arrays(V2, F2, name="mesh 2")
    n = _check_count(n_samples, "n_samples")
    fwd = _one_side(V1, F1, V2, F2, n, seed, include_vertices)
    bwd = _one_side(V2, F2, V1, F1, n, seed + 1, include_vertices)
    return SurfaceDistances(
        hausdorff=max(fwd.max, bwd.max),
        rms=max(fwd.rms, bwd.rms),
        mean=max(fwd.mean, bwd.mean),
        forward=fwd,
        backward=bwd,
        diagonal=_bbox_diagonal(V1[np.unique(F1)]),
        n_samples=n,
    )


def hausdorff_distance(V1, F1, V2, F2, *, n_samples=200_000, seed=0, include_vertices=True):
    """Two-sided Hausdorff distance (eq. 14, absolute units), estimated by Metro's sampling.

    HD = max{h(M1, M2), h(M2, M1)} with h(A, B) = max over samples a of A of min over B of d(a, B);
    the inner min is exact (point-to-triangle), the outer max runs over ``n_samples`` area-weighted
    samples per surface plus, if ``include_vertices``, every vertex. The estimate is a lower bound
    that converges as ``n_samples`` grows. See :func:`surface_distances` for RMS / relative values.
    """
    return surface_distances(
        V1, F1, V2, F2, n_samples=n_samples, seed=seed, include_vertices=include_vertices
    ).hausdorff


def _normal_rms(D, F, area, normal) -> float:
    """RMS over the faces, uniformly by ``area``, of the moves' component along the unit face
    normals ``normal`` (0 for a degenerate face; linear in the barycentric coordinates, squared and
    integrated exactly: for corner values a, the mean of (Σ bᵢ aᵢ)² over a triangle is
    (Σ aᵢ² + (Σ aᵢ)²) / 12)."""
    a = np.einsum("fkj,fj->fk", D[F], normal)
    mean_sq = ((a * a).sum(axis=1) + a.sum(axis=1) ** 2) / 12.0
    total = area.sum()
    return float(np.sqrt(np.dot(area, mean_sq) / total)) if total > 0 else 0.0


def moved_surface_rms(V, W, F) -> float:
    """Metro's two-sided RMS surface distance (the larger side, as :func:`surface_distances`) between
    a surface and the same surface with its vertices moved, ``(V, F)`` and ``(W, F)``, to first order
    in the moves and without sampling.

    A point with barycentric coordinates b on a face of one surface lies within
    ``|Σ bᵢ (Wᵢ − Vᵢ) · n|`` of the other (n the other's face normal) while the moves are small
    against the face and its curvature: only a move's component across the surface changes the
    surface, one along it slides the vertex within it. Each side integrates that square exactly
    over its own faces' areas. Used for the RMS budget (``Params.max_rms``): deterministic, a few
    milliseconds on 100k faces where Metro's sampling takes a second, and 0–3 % above Metro's
    100k-sample estimate on the default's embedding of every shared mesh and asset
    (``python benchmarks/bench_distortion.py``). Returns absolute units (divide by the diagonal
    for Metro's relative figure).
    """
    V, F = check_arrays(V, F, name="moved_surface_rms")
    W = np.asarray(W, dtype=np.float64)
    if W.shape != V.shape or not np.all(np.isfinite(W)):
        raise MeshmarkError(f"moved_surface_rms needs finite moved vertices of shape {V.shape}, "
                            f"got {W.shape}")
    from meshmark.surface import face_normals_areas  # lazy: meshmark.surface loads numba

    D = W - V
    (nv, av), (nw, aw) = face_normals_areas(V, F), face_normals_areas(W, F)
    # samples on the original measured to the moved surface, and the reverse
    return max(_normal_rms(D, F, av, nw), _normal_rms(D, F, aw, nv))


def max_displacement(V1, V2) -> float:
    """Largest Euclidean distance between corresponding vertices, ``max_i ‖V1[i] − V2[i]‖``."""
    A = np.asarray(V1, dtype=np.float64)
    B = np.asarray(V2, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != 3 or A.shape != B.shape or A.shape[0] == 0:
        raise MeshmarkError(
            f"max_displacement needs two non-empty (n, 3) arrays of one shape, got {A.shape}, "
            f"{B.shape}"
        )
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise MeshmarkError("max_displacement: vertices contain NaN or infinite coordinates")
    return float(np.linalg.norm(A - B, axis=1).max())


def bit_error_rate(w, w_extracted, erasures=None, *, erasure_cost=1.0) -> float:
    """Fraction of signature bits extracted wrongly.

    Parameters
    ----------
    w, w_extracted : sequences of equal length
        Bits, compared element-wise (any two-symbol alphabet, e.g. {0, 1} or {−1, +1}, as long as
        both sides use the same one).
    erasures : boolean array, optional
        True where the extractor could not decide a bit (e.g. its region was cropped away); the
        value of ``w_extracted`` there is ignored.
    erasure_cost : float
        What an erased bit counts as: 1.0 (default, conservative: a bit not recovered is an
        error) or 0.5 (the expected cost of guessing it).

    Returns
    -------
    float in [0, 1]
    """
    a, b = check_bit_vectors(w, w_extracted, "bit_error_rate")
    errors = (a != b).astype(np.float64)
    if erasures is not None:
        e = np.asarray(erasures)
        if e.shape != a.shape or e.dtype != bool:
            raise MeshmarkError(f"erasures must be a boolean mask of length {a.size}")
        cost = float(erasure_cost)
        if not 0.0 <= cost <= 1.0:
            raise MeshmarkError(f"erasure_cost must lie in [0, 1], got {erasure_cost}")
        errors[e] = cost
    return float(errors.mean())
