"""Salient points: local maxima of the Auto Diffusion Function (paper eq. 5).

``ADF_t(x) = sum_i exp(-t lambda_i / lambda_2) h_i(x)^2`` is the heat-kernel diagonal ``K(x, x)`` at the
time ``t / lambda_2``, built from the eigenpairs of eq. 1 (:func:`meshmark.spectral.eigenpairs`);
``lambda_2`` is the first *non-zero* eigenvalue (one zero per connected component).

Selection rule (defaults chosen by measurement on bunny, elephant and spot, see
``benchmarks/bench_saliency.py`` and the figures below):

* "local" = the 1-ring graph neighbourhood, but maxima are **ranked by topological persistence**
  (0-dimensional persistence of the super-level sets of the ADF on the edge graph, elder rule), not by
  their raw ADF value.  A ripple created by noise or simplification has a tiny persistence however high
  it sits, so persistence is what makes the same maxima come back; it also makes the result independent
  of the mesh's vertex order except for exact ties.
* maxima whose persistence is below ``min_persistence`` times the persistence range (``max - min`` of
  the ADF) are not salient; of the rest at most ``n_points`` are kept, greedily in persistence order,
  skipping any closer (Euclidean) than ``min_separation * sqrt(area)`` to one already kept.
* **open meshes (a crop): Neumann/Dirichlet average.**  Eq. 1 with the cotan matrix has the natural
  (Neumann) boundary condition: heat is reflected at a cut, so near it ``K(x, x)`` gains the mirror
  term ``K(x, x*)`` (up to 2x at the cut), which creates spurious maxima along the cut, swallows real
  maxima near it (their persistence dies into the cut's ridge) and inflates the ADF range (so every
  relative persistence shrinks).  With the boundary vertices held at zero (Dirichlet) the same mirror
  term appears with the opposite sign; the mean ``(K_N + K_D) / 2`` cancels it to first order (exact
  for a straight cut of a flat sheet) and is the kernel of the uncut surface, locally.  This costs a
  second eigen-solve on open meshes only (``boundary="mixed"``, the default; ``"neumann"`` = eq. 5
  as written).  It also makes the ``boundary_margin`` guard unnecessary (default now 0).
* **snap**: the discrete argmax of a flat ADF peak jumps between neighbouring vertices under
  perturbations at the scale of one edge (the watermark's own embedding), which moves every region.
  With ``snap="centroid"`` each maximum is replaced by the vertex nearest the ADF-weighted centroid
  of its cap (vertices within ``0.03 sqrt(area)`` whose ADF is within 30 % of the ball's ADF drop of
  the maximum); the centroid averages over tens of vertices and moves ~0.05-0.1 mean edge under such
  a ripple (median, measured), against the argmax's all-or-nothing jumps.  No rounding rule can make
  exact re-detection certain (an estimate next to the border of two vertex cells still flips).
* ties: vertices are swept in ADF-descending order, equal values ordered by vertex index (a last
  resort; attacks do not preserve vertex order, but exact ties do not occur on real meshes).  A plateau
  therefore yields one maximum, its first vertex in that order.

Measured (``python benchmarks/bench_saliency.py``; 2 % of the bbox diagonal; crop = 30 % plane cut,
six directions; ripple = ``0.0015 diag * sin(2 pi |v - c| / (2 mean edge))`` along the normals):

=================  =====  ======  ========  ======  ===========  =====================  ==============
mesh               noise  smooth  simplify  ripple  crop mean    crop x+ x- y+ y- z+ z-  exact (6 rip.)
=================  =====  ======  ========  ======  ===========  =====================  ==============
bunny_12942v       100    100     100       100     95.8 (78)    100 100 100 75 100 100  100 % (36/36)
elephant_12471v    100    100     100       100     100 (84)     100 in all six          83 % (30/36)
spot_9511v         100    100     100       100     100 (100)    100 in all six          100 % (36/36)
=================  =====  ======  ========  ======  ===========  =====================  ==============

(in brackets: the previous defaults, ``t = 0.1``, Neumann, margin 0.05, argmax).  The one miss is
bunny vertex 4188, which the y- cut moves by 2.8 % of the diagonal.  Exact re-detection misses are
two elephant points (517, 4156) landing one edge away on 2-3 of the six ripples.  Cost (same run,
2 shared cores): ``salient_points`` 0.76 / 0.68 / 0.45 s on bunny / elephant / spot, 0.68 / 0.68 /
0.51 s on their 30 % crops (two eigen-solves).

Why these defaults (``python benchmarks/bench_saliency.py --sweep``, eigenpairs cached, every
variant on all three meshes): the Neumann/Dirichlet average raised the mean over the 18 cuts from
87 % to 97 % at ``t = 0.1`` (and the elephant x+ cut from 75 % to 100 %); with it a margin of 0.02 or
0.05 *lost* points lying close to the cut (elephant z- 50 %), so the margin is 0.  Over t in
{0.05, 0.07, 0.1, 0.14, 0.2}: 93, 94, 97, 98.6, 96 % mean over cuts, t < 0.1 losing points to noise
and ripple, so ``t = 0.14``.  Normalising the time by the area instead of ``1 / lambda_2``
(``tau = s * area``; ``lambda_2`` changes by up to 2.8x under a cut, the area by 0.7x) gave the same
cut figures at the best ``s = 0.014`` (98.6 %) and no better exact re-detection, so eq. 5's
``lambda_2`` normalisation is kept.  Climbing on a smaller ``t`` (``refine_t`` = 0.07, 0.1) lowered
the cut mean (95, 97 %).  Exact same vertex over six ripples (36 points per mesh): argmax 75 / 97 /
86 %, centroid snap 100 / 83 / 100 % (bunny / elephant / spot); a 1-ring plateau rule (choose, among
1-ring vertices within a relative tolerance 1e-4..1e-2 of the maximum, the one nearest the ring's
ADF centroid) gave 69-75 / 97 / 89-92 %; a weighted quadratic fit 53-81 / 94 / 81-92 %.
8 points or a larger separation (0.2) lost cut repeatability.  k = 40, 60 and 100 gave identical
figures at ``t = 0.14`` (``exp(-0.14 lambda_40 / lambda_2) ~ 1e-3`` on these meshes; k = 30 lost an
elephant point on one cut), and k = 40 keeps a cropped 13k mesh (two solves) under ~0.8 s.

Every quantity is intrinsic or a ratio of lengths (``t / lambda_2``, distances over ``sqrt(area)``,
persistence over the ADF range), so the points are invariant to rigid motion and uniform scaling by
construction.  ``SalientPoints.indices`` are ordered by ADF value, descending.

For meshes above ``proxy_vertices`` vertices the spectrum is computed on a quadric-simplified proxy
(fast-simplification) and each salient point is mapped back to the nearest vertex of the full mesh:
the ADF at the scale used here is smooth, so the proxy loses nothing measurable, and the cost becomes
bounded (see the benchmark for igea, 134k vertices).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from meshmark.errors import MeshmarkError
from meshmark.spectral import _check_mesh, eigenpairs

DEFAULT_T = 0.14
DEFAULT_K = 40
DEFAULT_N_POINTS = 6
DEFAULT_MIN_PERSISTENCE = 0.02
DEFAULT_MIN_SEPARATION = 0.15
DEFAULT_BOUNDARY_MARGIN = 0.0
DEFAULT_BOUNDARY = "mixed"
DEFAULT_SNAP = "centroid"
DEFAULT_SNAP_RADIUS = 0.03
DEFAULT_SNAP_LEVEL = 0.3
DEFAULT_PROXY_VERTICES = 20000


def _lambda2(eigenvalues: np.ndarray) -> float:
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.size == 0 or not np.all(np.isfinite(lam)):
        raise MeshmarkError("eigenvalues must be a non-empty finite array")
    scale = float(np.max(np.abs(lam)))
    nz = lam[lam > 1e-8 * scale]
    if nz.size == 0:
        raise MeshmarkError("no non-zero eigenvalue: need more eigenpairs than components")
    return float(nz.min())


def adf(eigenvalues, eigenvectors, t: float) -> np.ndarray:
    """Auto Diffusion Function of eq. 5, ``sum_i exp(-t lambda_i / lambda_2) h_i^2``.

    Parameters
    ----------
    eigenvalues : (k,) array, ascending or not, >= 0
    eigenvectors : (n, k) array, D-orthonormal columns
    t : float > 0
        Diffusion time in units of ``1 / lambda_2`` (``lambda_2`` = first non-zero eigenvalue).

    Returns
    -------
    (n,) float64.  All terms are included, the zero eigenvalues too (a constant per component).
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    H = np.asarray(eigenvectors, dtype=np.float64)
    if H.ndim != 2 or H.shape[1] != lam.size:
        raise MeshmarkError(f"eigenvectors shape {H.shape} does not match {lam.size} eigenvalues")
    if not (np.isfinite(t) and t > 0):
        raise MeshmarkError(f"diffusion time t must be positive, got {t}")
    w = np.exp(-float(t) * lam / _lambda2(lam))
    return (H * H) @ w


def heat_diagonal(eigenvalues, eigenvectors, tau: float) -> np.ndarray:
    """Heat-kernel diagonal ``K_tau(x, x) = sum_i exp(-tau lambda_i) h_i(x)^2`` at absolute time tau.

    Eq. 5 is this at ``tau = t / lambda_2``; with Dirichlet eigenpairs (no zero eigenvalue) it is the
    Dirichlet heat kernel, which :func:`adf` cannot normalise by ``lambda_2``.
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    H = np.asarray(eigenvectors, dtype=np.float64)
    if H.ndim != 2 or H.shape[1] != lam.size:
        raise MeshmarkError(f"eigenvectors shape {H.shape} does not match {lam.size} eigenvalues")
    if not (np.isfinite(tau) and tau > 0):
        raise MeshmarkError(f"diffusion time must be positive, got {tau}")
    return (H * H) @ np.exp(-float(tau) * lam)


def _edge_graph(F: np.ndarray, n: int) -> sp.csr_matrix:
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.int8).tocsr()
    A.sort_indices()
    return A


@numba.njit(cache=True)
def _find(parent, v):
    r = v
    while parent[r] != r:
        r = parent[r]
    while parent[v] != r:  # path compression
        nxt = parent[v]
        parent[v] = r
        v = nxt
    return r


@numba.njit(cache=True)
def _persistence(order, indptr, indices, f):
    """0-dim super-level-set persistence on a graph; returns (is_max, persistence) per vertex."""
    n = f.size
    parent = np.full(n, -1, dtype=np.int64)
    top = np.empty(n, dtype=np.int64)  # per root: its maximum vertex
    rank = np.empty(n, dtype=np.int64)  # position in the sweep (earlier = higher)
    for p in range(n):
        rank[order[p]] = p
    is_max = np.zeros(n, dtype=np.bool_)
    pers = np.zeros(n, dtype=np.float64)
    fmin = f[order[n - 1]]
    for p in range(n):
        v = order[p]
        parent[v] = v
        top[v] = v
        seen = False
        for q in range(indptr[v], indptr[v + 1]):
            u = indices[q]
            if parent[u] < 0:
                continue
            seen = True
            ru = _find(parent, u)
            rv = _find(parent, v)
            if ru == rv:
                continue
            # elder rule: the component whose maximum came later dies here
            if rank[top[ru]] < rank[top[rv]]:
                old, young = ru, rv
            else:
                old, young = rv, ru
            if is_max[top[young]]:
                pers[top[young]] = f[top[young]] - f[v]
            parent[young] = old
        if not seen:
            is_max[v] = True
    for v in range(n):
        if is_max[v] and _find(parent, v) == v and top[v] == v:
            pers[v] = f[v] - fmin  # a component's global maximum never dies
    return is_max, pers


def maxima_persistence(F, f) -> tuple[np.ndarray, np.ndarray]:
    """Local maxima of the vertex function ``f`` on the edge graph of ``F`` and their persistence.

    Returns ``(indices, persistence)``, sorted by persistence descending (ties: higher ``f``, then
    lower index).  Ties in ``f`` are swept in vertex-index order, so a plateau gives one maximum.
    """
    f = np.asarray(f, dtype=np.float64)
    n = f.size
    A = _edge_graph(np.asarray(F, dtype=np.int64), n)
    order = np.lexsort((np.arange(n), -f)).astype(np.int64)
    is_max, pers = _persistence(order, A.indptr.astype(np.int64), A.indices.astype(np.int64), f)
    idx = np.flatnonzero(is_max)
    srt = np.lexsort((idx, -f[idx], -pers[idx]))
    return idx[srt], pers[idx][srt]


def _boundary_vertices(F: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1).astype(np.int64)
    # One int64 key per undirected edge: a 1-D unique is ~15x faster than np.unique(axis=0).
    n = int(F.max()) + 1
    keys, cnt = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    once = keys[cnt == 1]
    return np.unique(np.concatenate([once // n, once % n]))


def _climb(F, f, idx):
    """Steepest ascent of each start vertex on the 1-ring graph of ``f`` (ties: lower index)."""
    A = _edge_graph(F, f.size)
    out = []
    for i in idx:
        while True:
            nb = A.indices[A.indptr[i]:A.indptr[i + 1]]
            j = nb[np.argmax(f[nb])]
            if f[j] <= f[i]:
                break
            i = j
        out.append(int(i))
    return np.asarray(out, dtype=np.int64)


def _snap(V, field, idx, radius, level):
    """Move each maximum to the vertex nearest the centroid of the ADF cap around it.

    The cap is the vertices within ``radius`` (Euclidean) of the maximum ``m`` whose ADF exceeds
    ``f(m) - level * (f(m) - min of f in the ball)``, weighted by their excess.  The discrete argmax
    of a flat peak jumps between neighbours under edge-scale perturbations (the watermark's own
    embedding); the cap centroid is an average over many vertices and moves far less than an edge.
    """
    from scipy.spatial import cKDTree  # imported here: 0.25 s, and not every command needs it
    tree = cKDTree(V)
    out = []
    for m in idx:
        nb = np.asarray(tree.query_ball_point(V[m], radius), dtype=np.int64)
        if nb.size < 2:
            out.append(int(m))
            continue
        fm = field[m]
        w = np.maximum(field[nb] - (fm - level * (fm - field[nb].min())), 0.0)
        if not w.sum() > 0:
            out.append(int(m))
            continue
        c = (w[:, None] * V[nb]).sum(0) / w.sum()
        d2 = np.sum((V[nb] - c) ** 2, axis=1)
        out.append(int(nb[np.lexsort((nb, d2))[0]]))  # ties: lower index
    return np.asarray(out, dtype=np.int64)


@dataclass(frozen=True)
class SalientPoints:
    """Salient points of a mesh, ordered by ADF value descending.

    Attributes
    ----------
    indices : (p,) int64 vertex indices into the mesh given to :func:`salient_points`
    adf : (p,) float64 ADF at each point, times the total surface area (dimensionless, so the values
        themselves are scale invariant; the ordering is that of eq. 5)
    positions : (p, 3) float64 vertex positions
    persistence : (p,) float64 persistence of each maximum over the ADF range, in (0, 1]
    t : float diffusion time used, in units of ``1 / lambda_2``
    lambda2 : float first non-zero eigenvalue of the mesh (of the proxy if one was used)
    field : (n,) float64 area-normalised ADF at every vertex (nearest proxy vertex if a proxy was used)
    """

    indices: np.ndarray
    adf: np.ndarray
    positions: np.ndarray
    persistence: np.ndarray
    t: float
    lambda2: float
    field: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready form: ``{"t", "lambda2", "points": [{index, position, adf, persistence}]}``."""
        return {
            "t": float(self.t),
            "lambda2": float(self.lambda2),
            "points": [
                {"index": int(i), "position": [float(x) for x in p], "adf": float(a),
                 "persistence": float(s)}
                for i, p, a, s in zip(self.indices, self.positions, self.adf, self.persistence,
                                      strict=True)
            ],
        }


def _select(V, F, field, area, n_points, min_persistence, min_separation, boundary_margin):
    idx, pers = maxima_persistence(F, field)
    from scipy.spatial import cKDTree  # imported here: 0.25 s, and not every command needs it
    rng = float(field.max() - field.min())
    rel = pers / rng if rng > 0 else np.ones_like(pers)
    keep = rel >= min_persistence
    idx, rel = idx[keep], rel[keep]
    scale = np.sqrt(area)
    bnd = _boundary_vertices(F)
    if bnd.size and boundary_margin > 0 and idx.size:
        d, _ = cKDTree(V[bnd]).query(V[idx])
        ok = d >= boundary_margin * scale
        idx, rel = idx[ok], rel[ok]
    chosen: list[int] = []
    chosen_rel: list[float] = []
    sep = min_separation * scale
    for i, r in zip(idx, rel, strict=True):
        if len(chosen) >= n_points:
            break
        if chosen and np.min(np.linalg.norm(V[chosen] - V[i], axis=1)) < sep:
            continue
        chosen.append(int(i))
        chosen_rel.append(float(r))
    return np.asarray(chosen, dtype=np.int64), np.asarray(chosen_rel, dtype=np.float64)


def _mixed_field(lam, H, dir_eig, tau, area):
    """Area-normalised ADF at absolute time tau; with ``dir_eig``, the Neumann/Dirichlet average."""
    f = heat_diagonal(lam, H, tau)
    if dir_eig is not None:
        f = 0.5 * (f + heat_diagonal(dir_eig[0], dir_eig[1], tau))
    return f * area


def salient_points(V, F, *, n_points: int = DEFAULT_N_POINTS, t: float | None = None,
                   k: int = DEFAULT_K, min_persistence: float = DEFAULT_MIN_PERSISTENCE,
                   min_separation: float = DEFAULT_MIN_SEPARATION,
                   boundary_margin: float = DEFAULT_BOUNDARY_MARGIN,
                   proxy_vertices: int | None = DEFAULT_PROXY_VERTICES,
                   eig: tuple[np.ndarray, np.ndarray] | None = None,
                   refine_t: float | None = None,
                   boundary: str = DEFAULT_BOUNDARY,
                   eig_dirichlet: tuple[np.ndarray, np.ndarray] | None = None,
                   snap: str = DEFAULT_SNAP, snap_radius: float = DEFAULT_SNAP_RADIUS,
                   snap_level: float = DEFAULT_SNAP_LEVEL) -> SalientPoints:
    """Salient points: persistent local maxima of the ADF (eq. 5); see the module docstring.

    Parameters
    ----------
    V, F : mesh arrays
    n_points : int, default 6
        Maximum number of points returned (the paper gets 5-8 regions per model).
    t : float, optional
        Diffusion time in units of ``1 / lambda_2`` (Neumann ``lambda_2``); default ``DEFAULT_T``
        (0.14).  Larger = fewer, broader features.
    k : int, default 40
        Number of eigenpairs (truncation of eq. 5; ``exp(-t lambda_k / lambda_2)`` is negligible at
        the default t; use more for a smaller t).  The Dirichlet solve uses the same k.
    min_persistence : float, default 0.02
        Minimum persistence of a maximum, as a fraction of the ADF range.
    min_separation : float, default 0.15
        Minimum Euclidean distance between two points, in units of ``sqrt(area)``.
    boundary_margin : float, default 0
        Maxima closer than this (units of ``sqrt(area)``) to a boundary vertex are ignored.  Not
        needed with ``boundary="mixed"`` (and it cost points next to a cut, see module docstring).
    proxy_vertices : int or None, default 20000
        Above this many vertices, compute on a simplified proxy of this size (None = never).
    eig : (eigenvalues, eigenvectors), optional
        Precomputed (Neumann) eigenpairs of ``(V, F)`` (then ``k`` and ``proxy_vertices`` are
        ignored).
    refine_t : float, optional
        If given, move each selected maximum by steepest 1-ring ascent on the ADF at this smaller
        time (scale-space refinement).  Off by default (it lowered crop repeatability).
    boundary : {"mixed", "neumann"}, default "mixed"
        On a mesh with a boundary, "mixed" uses the average of the Neumann and the Dirichlet
        heat-kernel diagonals (a second eigen-solve with the boundary vertices fixed); "neumann" is
        eq. 5 as written.  Closed meshes are unaffected.
    eig_dirichlet : (eigenvalues, eigenvectors), optional
        Precomputed Dirichlet eigenpairs (boundary vertices fixed) to go with ``eig``.
    snap : {"centroid", "argmax"}, default "centroid"
        "centroid" moves each maximum to the vertex nearest the centroid of its ADF cap (see
        ``_snap``); "argmax" keeps the discrete maximum vertex.
    snap_radius : float, default 0.03
        Radius of the cap ball, in units of ``sqrt(area)``.
    snap_level : float, default 0.3
        Cap = vertices within this fraction of the ball's ADF drop below the maximum.

    Returns
    -------
    SalientPoints
    """
    from scipy.spatial import cKDTree  # imported here: 0.25 s, and not every command needs it
    V, F = _check_mesh(V, F)
    t = DEFAULT_T if t is None else float(t)
    if not (np.isfinite(t) and t > 0):
        raise MeshmarkError(f"diffusion time t must be positive, got {t}")
    if int(n_points) < 1:
        raise MeshmarkError(f"n_points must be at least 1, got {n_points}")
    if boundary not in ("mixed", "neumann"):
        raise MeshmarkError(f"boundary must be 'mixed' or 'neumann', got {boundary!r}")
    if snap not in ("centroid", "argmax"):
        raise MeshmarkError(f"snap must be 'centroid' or 'argmax', got {snap!r}")
    if not (np.isfinite(snap_radius) and snap_radius > 0 and 0 < snap_level <= 1):
        raise MeshmarkError(f"snap_radius must be > 0 and snap_level in (0, 1], got "
                            f"{snap_radius}, {snap_level}")
    n = V.shape[0]
    Vw, Fw = V, F
    to_full = None
    if eig is None and proxy_vertices is not None and n > proxy_vertices:
        import fast_simplification

        Vw, Fw = fast_simplification.simplify(V, F.astype(np.int32),
                                              target_reduction=1.0 - proxy_vertices / n)
        Vw = np.asarray(Vw, dtype=np.float64)
        Fw = np.asarray(Fw, dtype=np.int64)
        to_full = cKDTree(V)
    if eig is None:
        kk = min(int(k), Vw.shape[0] - 1)
        lam, H = eigenpairs(Vw, Fw, kk)
    else:
        lam, H = eig
    lam2 = _lambda2(lam)
    dir_eig = None
    if boundary == "mixed":
        bnd = _boundary_vertices(Fw)
        if bnd.size:
            # Neumann raises K(x, x) next to a cut (the mirror image of the heat), Dirichlet lowers it
            # by the same first-order amount: their mean is the kernel without the cut.
            if eig_dirichlet is not None:
                dir_eig = eig_dirichlet
            else:
                free = np.unique(Fw.ravel()).size - bnd.size
                if free < 3:
                    raise MeshmarkError("mesh has too few interior vertices for boundary='mixed'")
                dir_eig = eigenpairs(Vw, Fw, min(lam.size, free - 1), dirichlet=bnd)
    dbl = np.linalg.norm(np.cross(Vw[Fw[:, 1]] - Vw[Fw[:, 0]], Vw[Fw[:, 2]] - Vw[Fw[:, 0]]), axis=1)
    area = 0.5 * float(dbl.sum())
    field = _mixed_field(lam, H, dir_eig, t / lam2, area)
    idx, rel = _select(Vw, Fw, field, area, int(n_points), min_persistence, min_separation,
                       boundary_margin)
    if refine_t is not None:
        idx = _climb(Fw, _mixed_field(lam, H, dir_eig, float(refine_t) / lam2, area), idx)
    if snap == "centroid":
        idx = _snap(Vw, field, idx, snap_radius * np.sqrt(area), snap_level)
    _, first = np.unique(idx, return_index=True)  # two maxima may end on one vertex
    first = np.sort(first)
    idx, rel = idx[first], rel[first]
    vals = field[idx]
    full_field = field
    if to_full is not None:
        _, idx = to_full.query(Vw[idx])
        idx = np.asarray(idx, dtype=np.int64)
        _, near = cKDTree(Vw).query(V)
        full_field = field[near]
    order = np.lexsort((idx, -vals))
    idx, vals, rel = idx[order], vals[order], rel[order]
    return SalientPoints(indices=idx, adf=vals, positions=V[idx].copy(), persistence=rel, t=t,
                         lambda2=lam2, field=full_field)
