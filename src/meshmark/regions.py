"""Geodesic Voronoi regions around the salient points (paper sec. II-B-2b).

The paper splits the surface into the geodesic Voronoi cells
``VC(p_i) = {q in M | d(p_i, q) <= d(p_j, q) for all j != i}`` of its salient points, with ``d`` the
Fast Marching distance of eq. 6. :func:`voronoi_regions` computes them on the vertices with one
multi-source march (:func:`meshmark.geodesic.fast_marching`): vertex ``i`` belongs to the cell of
the seed whose front reached it first, i.e. the nearest seed; exact ties go to the seed listed first.

Face rule
---------
A face whose three vertices lie in one cell belongs to that cell. A face straddling cells goes to
the cell holding the *majority* of its (reachable) vertices; when its reachable vertices are all in
different cells, to the cell of the vertex nearest to its own seed (smallest ``distance``; equal
distances: the smaller region id). Faces with no reachable vertex get ``-1``. The rule uses only
labels and distances, never vertex numbers, so it is as independent of the file's vertex order as
the labels themselves.

Neighbours: two regions are adjacent when a mesh edge joins a vertex of one to a vertex of the other.

The second half of the module is what the watermark's ``salient`` and ``global`` methods carry the
payload in: :class:`Region` (vertices, weights, centre, norm range) and :func:`analyse`, the regions
of a mesh as embedding and extraction both find them (see :mod:`meshmark.watermark` for the choices
and their measurements).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from meshmark.carriers import tail_mean
from meshmark.errors import MeshmarkError
from meshmark.geodesic import _check_mesh, _check_sources, fast_marching
from meshmark.mesh import check_arrays
from meshmark.params import Params
from meshmark.saliency import DEFAULT_N_POINTS, salient_points
from meshmark.spectral import cotan_stiffness, lumped_mass

Progress = Callable[[str], None] | None


@dataclass(frozen=True)
class Regions:
    """Geodesic Voronoi diagram of a mesh (see the module docstring for the face rule).

    Attributes
    ----------
    label : (n,) int64
        Region id per vertex (= index into ``seeds``); ``-1`` for vertices no seed can reach.
    distance : (n,) float64
        Fast Marching distance to the vertex's own seed (``inf`` where unreachable).
    seeds : (p,) int64
        Seed vertex indices, in the caller's order.
    face_label : (m,) int64
        Region id per face.
    vertices : tuple of (k,) int64 arrays
        Per region, its sorted vertex indices.
    faces : tuple of int64 arrays
        Per region, its sorted face indices.
    neighbours : tuple of int64 arrays
        Per region, the sorted ids of the regions sharing a mesh edge with it.
    """

    label: np.ndarray
    distance: np.ndarray
    seeds: np.ndarray
    face_label: np.ndarray
    vertices: tuple[np.ndarray, ...]
    faces: tuple[np.ndarray, ...]
    neighbours: tuple[np.ndarray, ...]

    @property
    def n_regions(self) -> int:
        return int(self.seeds.shape[0])


def _face_labels(F: np.ndarray, label: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Majority label per face; three different labels -> label of the nearest vertex."""
    if F.shape[0] == 0:
        return np.empty(0, np.int64)
    L = label[F]  # (m, 3)
    D = distance[F]
    out = np.full(F.shape[0], -1, np.int64)
    # majority: a label carried by at least two (reachable) corners
    for i, j in ((0, 1), (0, 2), (1, 2)):
        hit = (out < 0) & (L[:, i] == L[:, j]) & (L[:, i] >= 0)
        out[hit] = L[hit, i]
    rest = np.flatnonzero(out < 0)
    if rest.size:
        Lr = L[rest]
        Dr = np.where(Lr >= 0, D[rest], np.inf)
        Kr = np.where(Lr >= 0, Lr, np.iinfo(np.int64).max)
        rows = np.arange(rest.size)
        best = np.zeros(rest.size, np.int64)
        for k in (1, 2):  # lexicographic (distance, label) minimum over the three corners
            db = Dr[rows, best]
            better = (Dr[:, k] < db) | ((Dr[:, k] == db) & (Kr[:, k] < Kr[rows, best]))
            best[better] = k
        out[rest] = Lr[rows, best]  # stays -1 if no corner is reachable
    return out


def voronoi_regions(V, F, seeds) -> Regions:
    """Geodesic Voronoi regions of ``seeds`` on the mesh (paper sec. II-B-2b, distances of eq. 6).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    seeds : sequence of int
        Distinct seed vertex indices (e.g. the salient points); region ``r`` is the cell of
        ``seeds[r]``.

    Returns
    -------
    Regions
        Per-vertex labels and distances, per-face labels (rule in the module docstring) and the
        per-region vertex, face and neighbour lists.

    Raises
    ------
    MeshmarkError
        Malformed mesh or empty / out-of-range / duplicated seeds.
    """
    V, F_all = _check_mesh(V, F)
    # keep the caller's face numbering (``_check_mesh`` drops faces repeating a vertex)
    F = np.asarray(F).astype(np.int64, copy=False).reshape(-1, 3)
    seeds = _check_sources(seeds, V.shape[0])
    distance, label = fast_marching(V, F_all, seeds)
    p = seeds.shape[0]
    face_label = _face_labels(F, label, distance)

    vorder = np.argsort(label, kind="stable")
    vcuts = np.searchsorted(label[vorder], np.arange(p + 1))
    vertices = tuple(np.sort(vorder[vcuts[r] : vcuts[r + 1]]) for r in range(p))
    forder = np.argsort(face_label, kind="stable")
    fcuts = np.searchsorted(face_label[forder], np.arange(p + 1))
    faces = tuple(np.sort(forder[fcuts[r] : fcuts[r + 1]]) for r in range(p))

    # region adjacency from the labels at the two ends of every edge
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    la = label[E[:, 0]]
    lb = label[E[:, 1]]
    cross = (la != lb) & (la >= 0) & (lb >= 0)
    pairs = np.concatenate([np.stack([la[cross], lb[cross]], 1), np.stack([lb[cross], la[cross]], 1)])
    pairs = np.unique(pairs, axis=0) if pairs.size else np.empty((0, 2), np.int64)
    pcuts = np.searchsorted(pairs[:, 0], np.arange(p + 1))
    neighbours = tuple(pairs[pcuts[r] : pcuts[r + 1], 1].astype(np.int64) for r in range(p))

    return Regions(
        label=label,
        distance=distance,
        seeds=seeds,
        face_label=face_label,
        vertices=vertices,
        faces=faces,
        neighbours=neighbours,
    )


# --- the regions the salient and global methods carry the payload in ---------------------------------


@dataclass(frozen=True)
class Region:
    """One carrier of the payload: its vertices, their weights, seed, centre and norm range."""

    id: int
    seed_vertex: int          # −1 for the global method
    vertices: np.ndarray      # (r,) vertex indices
    weights: np.ndarray       # (r,) weight of each vertex in the centre and the bin statistics
    centre: np.ndarray        # (3,)
    rho_range: tuple[float, float]

    @property
    def capacity(self) -> float:
        """Effective number of vertices, Kish's (Σw)²/Σw² (the count for equal weights)."""
        w = self.weights
        return float(w.sum() ** 2 / (w * w).sum()) if w.size and (w * w).sum() > 0 else 0.0


def _base_weights(S, F, params: Params) -> np.ndarray:
    """Per-vertex weight of the bin statistics: 1 (Cho's count) or the vertex's lumped area (eq. 2)
    on the analysis positions S, divided by the mean area (scale-free). Area makes a bin's mean a
    statistic of the surface rather than of its sampling, which is what survives re-meshing; taken
    on S, it does not see the embedding's own ripples."""
    if params.weighting == "count":
        return np.ones(len(S))
    a = np.asarray(lumped_mass(S, F).diagonal(), dtype=np.float64)
    if not (a > 0).any():
        raise MeshmarkError("mesh has zero surface area")
    return a / a[a > 0].mean()


def analysis_positions(V, F, params: Params = Params()) -> np.ndarray:
    """The positions the region geometry is computed on: one implicit heat-flow step.

    ``(D − t·Q) S = D V`` with Q, D of eq. 2–3 and ``t = (s·√area)²``, s = ``params.analysis_smoothing``.
    Embedding adds radial ripples at the scale of a bin width (about one edge); seen through them,
    Fast Marching distances, Voronoi boundaries and ADF maxima all shift a little, and a region whose
    membership changes reads wrong bits. The smoothed surface hardly sees the ripples (nor 0.1 % noise),
    so the salient points, regions and weights found on it are the same before and after embedding.
    The bins themselves are always read on the real positions. ``s = 0`` returns V unchanged.
    """
    if params.analysis_smoothing <= 0:
        return V
    from scipy.sparse.linalg import factorized

    Q = cotan_stiffness(V, F)
    D = lumped_mass(V, F)
    area = float(D.diagonal().sum())
    t = (params.analysis_smoothing**2) * area
    d = D.diagonal()
    # Unreferenced vertices have no mass and no stiffness: keep them fixed (identity rows).
    free = d > 0
    A = (D - t * Q + sp.diags(np.where(free, 0.0, 1.0))).tocsc()
    solve = factorized(A)
    rhs = V * np.where(free, d, 1.0)[:, None]
    return np.column_stack([solve(rhs[:, j]) for j in range(3)])


def _anchors(S, points, area: float, params: Params) -> np.ndarray:
    """A continuous stand-in for each salient vertex: the ADF-weighted centroid of its near-maximal
    neighbourhood.

    The ADF maximum can hop to a neighbouring vertex when the mesh is perturbed slightly (seen after
    embedding alone), and every distance to the seed hops with it. The anchor
    ``Σ w_v S_v / Σ w_v`` over the vertices within ``anchor_radius·√area`` of the seed, with
    ``w_v = max(0, f_v − (f_max − Δ))²`` and Δ 5 % of the ADF spread in that ball, moves continuously
    instead: two near-equal maxima both carry weight whichever one wins.
    """
    from scipy.spatial import cKDTree

    out = points.positions.copy()
    r = params.anchor_radius * np.sqrt(area)
    if r <= 0:
        return out
    tree = cKDTree(S)
    f = points.field
    for i, seed in enumerate(points.indices):
        ball = np.asarray(tree.query_ball_point(S[seed], r), dtype=np.int64)
        fb = f[ball]
        top = fb.max()
        delta = 0.05 * (top - fb.min())
        w = np.maximum(0.0, fb - (top - delta)) ** 2
        if w.sum() > 0:
            out[i] = (S[ball] * w[:, None]).sum(0) / w.sum()
    return out


def _boundary_taper(S, regions, anchors, params: Params) -> np.ndarray:
    """Per-vertex weight in [0, 1] that fades to 0 towards the region boundary.

    ``clip((e2 − e_own) / h, 0, 1)``: e_own is the Euclidean distance to the vertex's own seed, e2 the
    smallest to any other seed, h = ``boundary_taper`` × the region's mean e_own. A vertex that can
    change region under a small perturbation has e2 ≈ e_own and weighs ~0 on both sides, so the centre
    and the bin statistics do not jump when the boundary moves. Euclidean rather than geodesic gaps:
    they change only by the vertices' own displacement, while Fast Marching distances (and so the
    geodesic gap) also change with the numerical error of the march on the perturbed triangles —
    measured on the bunny, geodesic-gap weights moved by up to 0.17 after embedding alone and the
    centroid by up to a bin width. Vertices Euclidean-nearer another seed than their own (possible on
    curved shapes) weigh 0.
    """
    n, seeds = len(S), regions.seeds
    if len(seeds) < 2 or params.boundary_taper <= 0:
        return np.ones(n)
    e = np.linalg.norm(S[:, None, :] - anchors[None, :, :], axis=2)  # (n, p)
    label = np.maximum(regions.label, 0)
    own = e[np.arange(n), label]
    e[np.arange(n), label] = np.inf
    gap = e.min(axis=1) - own
    mean_own = np.bincount(label, weights=own, minlength=len(seeds)) / np.maximum(
        np.bincount(label, minlength=len(seeds)), 1)
    h = params.boundary_taper * mean_own[label]
    taper = np.clip(gap / np.where(h > 0, h, 1.0), 0.0, 1.0)
    return np.where(regions.label >= 0, taper, 0.0)


def centroid(P, w):
    """Weighted centroid of the points P (their mean where all weights are 0)."""
    total = w.sum()
    return (P * w[:, None]).sum(0) / total if total > 0 else P.mean(0)


def norm_range(P, w, centre, params: Params) -> tuple[float, float]:
    """ρ_min, ρ_max of eq. 7–8.

    ρ_min is the smallest norm of a vertex of positive weight (the paper's min; near the region
    centre all weights are 1, so it is stable, and ρ̃ = 0 is a fixed point of the in-bin map).
    ρ_max is the weighted mean of the top ``1 − range_quantiles[1]`` of the weight mass — the paper's
    max when that fraction is 0. The max sits on the region boundary, where vertices come and go; the
    tail mean moves continuously instead.
    """
    rho = np.linalg.norm(P - centre, axis=1)
    lo_q, hi_q = params.range_quantiles
    pos = w > 0
    rho, w = rho[pos], w[pos]
    a = float(rho.min()) if lo_q <= 0 else tail_mean(rho, w, lo_q, upper=False)
    b = float(rho.max()) if hi_q >= 1 else tail_mean(rho, w, 1.0 - hi_q, upper=True)
    return a, b


def _centre_and_range(V, idx, w, seed, params: Params):
    centre = V[seed].copy() if params.centre == "seed" and seed >= 0 else centroid(V[idx], w)
    return centre, norm_range(V[idx], w, centre, params)


def _n_regions(n_vertices: int, params: Params) -> int:
    if params.n_regions is not None:
        return params.n_regions
    # Small meshes get fewer, larger regions: each should hold ~3× the vertices a full payload
    # needs, or its bins are too sparse to carry bits.
    return int(np.clip(n_vertices // (3 * params.min_capacity), 1, DEFAULT_N_POINTS))


def _partition(V, F, S, points, base, params: Params) -> tuple[Region, ...]:
    """Regions of the geodesic Voronoi diagram of ``points`` (found on S), measured on V."""
    regions = voronoi_regions(S, F, points.indices)
    area = float(lumped_mass(S, F).diagonal().sum())
    anchors = _anchors(S, points, area, params)
    taper = _boundary_taper(S, regions, anchors, params)
    return _measure(V, list(regions.vertices), [int(x) for x in regions.seeds], base, taper, params,
                    anchors=anchors)


def _measure(V, groups, seeds, base, taper, params: Params, anchors=None) -> tuple[Region, ...]:
    out = []
    for i, (idx, seed) in enumerate(zip(groups, seeds, strict=True)):
        idx = np.asarray(idx, dtype=np.int64)
        w = base[idx] * taper[idx]
        if idx.size < 2 or not w.sum() > 0:
            continue
        if params.centre == "anchor" and anchors is not None:
            centre = anchors[i].copy()
            rng = norm_range(V[idx], w, centre, params)
        else:
            centre, rng = _centre_and_range(V, idx, w, seed, params)
        if rng[1] <= rng[0]:
            continue
        out.append(Region(id=i, seed_vertex=seed, vertices=idx, weights=w, centre=centre,
                          rho_range=rng))
    return tuple(out)


def _prefix(points, n: int):
    return replace(points, indices=points.indices[:n], adf=points.adf[:n],
                   positions=points.positions[:n], persistence=points.persistence[:n])


def global_region(V, F, params: Params = Params(), *, referenced=None) -> tuple[Region, ...]:
    """Cho's whole-mesh region (method "global"): every referenced vertex, its base weight, the
    weighted centroid and norm range. ``V``, ``F`` as :func:`meshmark.mesh.check_arrays` returns
    them; ``referenced``: ``np.unique(F)`` if the caller has it (the embedder measures the region
    at every step on the same faces — at 537k vertices the sort alone cost 0.45 s a step)."""
    if referenced is None:
        referenced = np.unique(F)
    base = _base_weights(V, F, params)
    return _measure(V, [referenced], [-1], base, np.ones(len(V)), params)


def analyse_partitions(V, F, params: Params = Params(), *, counts=None,
                       progress: Progress = None) -> list[tuple[Region, ...]]:
    """The regions of a mesh for several numbers of salient points (one eigen-solve).

    The first partition uses the default count (:func:`analyse`); the others the top ``n`` points
    for each ``n`` in ``counts``. Salient points are selected greedily by persistence, so the top
    ``n`` of a larger selection are the selection of ``n``.
    """
    V, F = check_arrays(V, F)
    referenced = np.unique(F)
    if params.method == "global":
        return [global_region(V, F, params, referenced=referenced)]
    S = analysis_positions(V, F, params)
    base = _base_weights(S, F, params)
    n0 = _n_regions(referenced.size, params)
    counts = [n for n in (counts or []) if n != n0]
    if progress:
        progress("salient points")
    kwargs = dict(params.saliency)
    kwargs["n_points"] = max([n0, *counts])
    points = salient_points(S, F, **kwargs)
    if progress:
        progress("geodesic regions")
    parts = [_partition(V, F, S, _prefix(points, n0), base, params)]
    for n in counts:
        if n <= len(points.indices):
            parts.append(_partition(V, F, S, _prefix(points, n), base, params))
    return parts


def analyse(V, F, params: Params = Params(), *, progress: Progress = None) -> tuple[Region, ...]:
    """The regions, weights, centres and norm ranges of a mesh — what embedding and extraction share.

    Parameters
    ----------
    V : (n, 3) float — vertex positions.
    F : (m, 3) int — triangles.
    params : Params — method and detector settings.

    Returns
    -------
    tuple of Region — in seed order (the detector's order), ids 0, 1, …
    """
    return analyse_partitions(V, F, params, progress=progress)[0]


