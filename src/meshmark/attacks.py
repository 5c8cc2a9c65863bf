"""Attacks on a watermarked mesh, as in the 3D mesh watermarking benchmark.

Every attack is a pure function ``(V, F, …, seed) -> (V', F')``: it returns new arrays, never
modifies its inputs and is deterministic for a given ``seed`` (``numpy.random.default_rng(seed)``).
The paper (Section III-B, Table II) attacks the marked mesh with RST, Laplacian smoothing, additive
noise (0.1 %), quadric simplification (30 %) and cropping; the parameters follow the benchmark's
conventions (Wang et al., "A benchmark for 3D mesh watermarking", SMI 2010):

* noise amplitude is a percentage of the mean vertex distance to the centroid,
* Laplacian smoothing uses the umbrella operator with step λ = 0.03,
* quantization is to R bits over the bounding box.

Attacks that renumber vertices (cropping, re-ordering, subdivision) accept ``return_map=True`` and
then also return ``vertex_map``: for each output vertex, the index of the input vertex it came from,
or ``-1`` for a vertex the attack created. Attacks that only move vertices keep the numbering, so
their map is the identity and they return none.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays

# --- input checks and small helpers ---------------------------------------------------------------


def _check_fraction(x, name: str, *, allow_zero: bool = True) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{name} must be a number, got {x!r}") from None
    lo_ok = x >= 0.0 if allow_zero else x > 0.0
    if not (np.isfinite(x) and lo_ok and x < 1.0):
        rng = "[0, 1)" if allow_zero else "(0, 1)"
        raise MeshmarkError(f"{name} must lie in {rng}, got {x}")
    return x


def _face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(
        np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1
    )


def _keep_faces(V: np.ndarray, F: np.ndarray, keep: np.ndarray):
    """Keep the faces in boolean mask ``keep`` and drop now-unreferenced vertices.

    Renumbering is what deleting the faces and then the unreferenced vertices in a mesh editor does:
    kept vertices and faces stay in their original relative order. Returns (V', F', vertex_map).
    """
    F_kept = F[keep]
    used = np.zeros(V.shape[0], dtype=bool)
    used[F_kept.ravel()] = True
    vertex_map = np.flatnonzero(used)
    new_index = np.full(V.shape[0], -1, dtype=np.int64)
    new_index[vertex_map] = np.arange(vertex_map.size, dtype=np.int64)
    return V[vertex_map].copy(), new_index[F_kept], vertex_map


def _unique_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (e, 2) with e[:,0] < e[:,1], and for each of the 3m half-edges
    (face-major order: (0,1), (1,2), (2,0) of each face) the index of its edge."""
    he = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    he = np.sort(he, axis=1)
    edges, inverse = np.unique(he, axis=0, return_inverse=True)
    return edges, inverse.reshape(-1)


def umbrella_operator(n: int, F: np.ndarray) -> sp.csr_matrix:
    """Row-normalised adjacency W (W @ V = mean of the 1-ring) and the has-neighbour mask."""
    edges, _ = _unique_edges(F)
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    A = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    deg = np.asarray(A.sum(axis=1)).ravel()
    inv = np.divide(1.0, deg, out=np.zeros_like(deg), where=deg > 0)
    return sp.diags(inv) @ A, deg > 0


def _random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    while True:  # a normal sample of norm ~0 has probability 0; the loop guards it anyway
        d = rng.normal(size=3)
        norm = np.linalg.norm(d)
        if norm > 1e-12:
            return d / norm


# --- attacks --------------------------------------------------------------------------------------


def similarity(V, F, *, rotation=None, translation=None, scale=None, seed=0):
    """Similarity transform (the paper's "RST" attack): ``V' = scale · V Rᵀ + translation``.

    Parameters
    ----------
    V, F : (n, 3) float, (m, 3) int
    rotation : (3, 3) array, optional
        A proper rotation matrix (orthonormal, det +1). ``None``: uniformly random over SO(3).
    translation : (3,) array, optional
        ``None``: each coordinate uniform in ±0.5 × the bounding-box diagonal.
    scale : float, optional
        Uniform scale factor > 0. ``None``: log-uniform in [0.5, 2].
    seed : int
        Seed for the random parts.

    Returns
    -------
    V', F' : new arrays; F' is a copy of F (the connectivity is unchanged).
    """
    V, F = check_arrays(V, F)
    rng = np.random.default_rng(seed)
    if rotation is None:
        # QR of a Gaussian matrix with the sign fix gives a Haar-uniform orthogonal matrix.
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        R = q
    else:
        R = np.asarray(rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise MeshmarkError(f"rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-8) or np.linalg.det(R) <= 0:
            raise MeshmarkError("rotation must be orthonormal with determinant +1")
    if translation is None:
        diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        t = rng.uniform(-0.5, 0.5, size=3) * diag
    else:
        t = np.asarray(translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise MeshmarkError("translation must be a finite 3-vector")
    if scale is None:
        s = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    else:
        s = float(scale)
        if not (np.isfinite(s) and s > 0):
            raise MeshmarkError(f"scale must be a positive number, got {scale}")
    return s * (V @ R.T) + t, F.copy()


def noise(V, F, amplitude_percent, *, distribution="uniform", seed=0):
    """Additive random noise on every vertex coordinate (the benchmark's noise attack).

    Let d̄ be the mean distance of the vertices to their centroid and
    ``a = amplitude_percent / 100 · d̄``.

    * ``"uniform"`` (the benchmark's convention): each coordinate gets an independent offset uniform
      in [-a, a].
    * ``"gaussian"``: each coordinate gets an independent N(0, a²) offset (standard deviation a).

    Returns new (V', F'); F' is a copy of F.
    """
    V, F = check_arrays(V, F)
    a = float(amplitude_percent)
    if not (np.isfinite(a) and a >= 0):
        raise MeshmarkError(
            f"noise amplitude must be a non-negative percentage, got {amplitude_percent}"
        )
    d_mean = float(np.linalg.norm(V - V.mean(axis=0), axis=1).mean())
    amp = a / 100.0 * d_mean
    rng = np.random.default_rng(seed)
    if distribution == "uniform":
        offset = rng.uniform(-amp, amp, size=V.shape)
    elif distribution == "gaussian":
        offset = rng.normal(0.0, amp, size=V.shape) if amp > 0 else np.zeros_like(V)
    else:
        raise MeshmarkError(
            f"noise distribution must be 'uniform' or 'gaussian', got {distribution!r}"
        )
    return V + offset, F.copy()


def smooth(V, F, iterations, *, step=0.03):
    """Laplacian smoothing with the umbrella operator (the benchmark's smoothing attack).

    Each iteration moves every vertex towards the mean of its 1-ring neighbours,
    ``v ← v + λ (mean(N(v)) − v)``, with λ = ``step`` (0.03 in the benchmark). Vertices without
    neighbours stay put. Returns new (V', F').
    """
    V, F = check_arrays(V, F)
    try:
        n_it = int(iterations)
    except (TypeError, ValueError):
        raise MeshmarkError(f"smoothing iterations must be an integer: {iterations!r}") from None
    if n_it < 0 or n_it != iterations:
        raise MeshmarkError(f"smoothing iterations must be a non-negative integer: {iterations}")
    lam = float(step)
    if not (np.isfinite(lam) and 0 < lam <= 1):
        raise MeshmarkError(f"smoothing step must lie in (0, 1], got {step}")
    W, has_nb = umbrella_operator(V.shape[0], F)
    # (1-λ)I + λW on vertices with neighbours, identity on isolated ones.
    keep = np.where(has_nb, 1.0 - lam, 1.0)
    X = V.copy()
    for _ in range(n_it):
        X = keep[:, None] * X + lam * (W @ X)
    return X, F.copy()


def quantize(V, F, bits):
    """Uniform quantization of each coordinate to ``bits`` bits over the bounding box.

    Along each axis the range [min, max] is divided into 2**bits − 1 equal steps, so the 2**bits
    levels include both ends; every coordinate snaps to its nearest level. An axis of zero extent is
    left unchanged. Returns new (V', F').
    """
    V, F = check_arrays(V, F)
    try:
        R = int(bits)
    except (TypeError, ValueError):
        raise MeshmarkError(f"quantization bits must be an integer, got {bits!r}") from None
    if R != bits or not 1 <= R <= 52:
        raise MeshmarkError(f"quantization bits must be an integer in [1, 52], got {bits}")
    lo = V.min(axis=0)
    extent = V.max(axis=0) - lo
    levels = float(2**R - 1)
    step = np.where(extent > 0, extent / levels, 1.0)
    q = np.clip(np.rint((V - lo) / step), 0, levels)
    Vq = np.where(extent > 0, lo + q * step, V)
    return Vq, F.copy()


def simplify(V, F, fraction_removed, *, method="fast", seed=0):
    """Quadric-error edge-collapse simplification removing ``fraction_removed`` of the faces.

    The target face count is ``round(m · (1 − fraction_removed))``.

    * ``"fast"``: fast-simplification (Garland–Heckbert quadrics, Fast-Quadric-Mesh-Simplification);
      fastest, but its result can lie farther from the input than a careful decimator's.
    * ``"qslim"``: libigl's ``qslim`` (needs the ``libigl`` package), slower, higher quality.

    Both implementations are deterministic; ``seed`` is accepted for a uniform attack signature.
    Returns new (V', F') with unreferenced vertices removed.
    """
    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_removed, "simplification fraction")
    del seed  # deterministic algorithms
    m = F.shape[0]
    target = int(round(m * (1.0 - f)))
    if target >= m:
        return V.copy(), F.copy()
    if target < 4:
        raise MeshmarkError(f"simplification would leave {target} faces; at least 4 are needed")
    if method == "fast":
        import fast_simplification

        # fresh writable copies: the extension rejects read-only views
        V2, F2 = fast_simplification.simplify(
            np.array(V, dtype=np.float64, order="C"), np.array(F, dtype=np.int32, order="C"),
            target_count=target,
        )
    elif method == "qslim":
        try:
            import igl
        except ImportError:  # pragma: no cover - libigl is a dependency of meshmark
            raise MeshmarkError("method 'qslim' needs the libigl package") from None
        res = igl.qslim(
            np.array(V, dtype=np.float64, order="F"), np.array(F, dtype=np.int32, order="F"), target
        )
        # libigl >= 2.6 returns (U, G, J, I); the older pybind11 bindings prepend a success flag
        V2, F2 = (res[1], res[2]) if len(res) == 5 else (res[0], res[1])
    else:
        raise MeshmarkError(f"simplification method must be 'fast' or 'qslim', got {method!r}")
    V2 = np.ascontiguousarray(V2, dtype=np.float64)
    F2 = np.ascontiguousarray(F2, dtype=np.int64)
    if F2.shape[0] == 0:
        raise MeshmarkError("simplification removed every face")
    V2, F2, _ = _keep_faces(V2, F2, np.ones(F2.shape[0], dtype=bool))
    return V2, F2


def subdivide(V, F, *, scheme="midpoint", return_map=False):
    """One step of 1-to-4 subdivision.

    * ``"midpoint"``: a new vertex at each edge midpoint; the surface does not move.
    * ``"loop"``: Loop subdivision (libigl's ``loop``); the original vertices move too.

    The input vertices keep their indices 0..n−1 and the edge vertices follow, so ``vertex_map``
    (with ``return_map=True``) is ``[0, 1, …, n−1, −1, …, −1]``.
    """
    V, F = check_arrays(V, F)
    n = V.shape[0]
    if scheme == "midpoint":
        edges, he_edge = _unique_edges(F)
        Vn = np.vstack([V, 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])])
        e = (he_edge + n).reshape(-1, 3)  # e[:,k] = vertex on edge (corner k, corner k+1)
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        ab, bc, ca = e[:, 0], e[:, 1], e[:, 2]
        Fn = np.concatenate(
            [
                np.stack([a, ab, ca], axis=1),
                np.stack([ab, b, bc], axis=1),
                np.stack([ca, bc, c], axis=1),
                np.stack([ab, bc, ca], axis=1),
            ]
        )
    elif scheme == "loop":
        import igl

        Vn, Fn = igl.loop(np.ascontiguousarray(V), np.ascontiguousarray(F))
        Vn = np.ascontiguousarray(Vn, dtype=np.float64)
        Fn = np.ascontiguousarray(Fn, dtype=np.int64)
    else:
        raise MeshmarkError(f"subdivision scheme must be 'midpoint' or 'loop', got {scheme!r}")
    if not return_map:
        return Vn, Fn
    vmap = np.full(Vn.shape[0], -1, dtype=np.int64)
    vmap[:n] = np.arange(n)
    return Vn, Fn, vmap


def crop_plane(V, F, fraction_removed, *, direction=None, seed=0, return_map=False):
    """Cut away about ``fraction_removed`` of the surface area with a plane.

    The plane is normal to ``direction`` (random unit vector if ``None``); the faces whose centroid
    lies farthest along ``direction`` are removed until their area is closest to the requested
    fraction (the error is at most half a face's area). Whole faces are removed, no triangle is
    split. The kept part is renumbered as deleting faces and unreferenced vertices in a mesh editor
    would: kept vertices and faces in their original order. With ``return_map=True`` also returns
    ``vertex_map`` (kept original vertex indices, increasing).
    """
    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_removed, "crop fraction")
    rng = np.random.default_rng(seed)
    if direction is None:
        d = _random_unit_vector(rng)
    else:
        d = np.asarray(direction, dtype=np.float64).reshape(-1)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise MeshmarkError("crop direction must be a finite non-zero 3-vector")
        d = d / np.linalg.norm(d)
    area = _face_areas(V, F)
    total = area.sum()
    if not total > 0:
        raise MeshmarkError("mesh has zero surface area")
    height = V[F].mean(axis=1) @ d
    order = np.argsort(-height, kind="stable")  # highest first: these go
    # prefix[k] = area of the k highest faces; take the k closest to the target (keep >= 1 face)
    prefix = np.concatenate([[0.0], np.cumsum(area[order])])[: order.size]
    n_remove = int(np.argmin(np.abs(prefix - f * total)))
    keep = np.ones(F.shape[0], dtype=bool)
    keep[order[:n_remove]] = False
    V2, F2, vmap = _keep_faces(V, F, keep)
    return (V2, F2, vmap) if return_map else (V2, F2)


def crop_ball(V, F, fraction_kept, *, center=None, seed=0, return_map=False):
    """Keep one geodesic ball holding about ``fraction_kept`` of the surface area; drop the rest.

    Distances are shortest-path distances along mesh edges (Dijkstra) from the ``center`` vertex
    (an index, or a 3D point snapped to its nearest vertex; random vertex if ``None``). A face
    belongs to the ball when all its vertices do; faces are kept in order of their farthest vertex
    until their area is closest to the requested fraction. Faces not connected to the centre are
    never kept, so on a mesh with several components the kept fraction is at most the centre
    component's share. The kept part is renumbered as in :func:`crop_plane`; ``return_map=True``
    also returns ``vertex_map``.
    """
    from scipy.sparse.csgraph import dijkstra

    V, F = check_arrays(V, F)
    f = _check_fraction(fraction_kept, "crop-ball kept fraction", allow_zero=False)
    rng = np.random.default_rng(seed)
    n = V.shape[0]
    if center is None:
        c = int(rng.choice(np.unique(F)))
    else:
        c_arr = np.asarray(center)
        if c_arr.ndim == 0 and np.issubdtype(c_arr.dtype, np.integer):
            c = int(c_arr)
            if not 0 <= c < n:
                raise MeshmarkError(f"crop-ball centre vertex {c} out of range [0, {n})")
        elif c_arr.shape == (3,) and np.all(np.isfinite(c_arr.astype(float))):
            used = np.unique(F)
            c = int(used[np.argmin(np.linalg.norm(V[used] - c_arr.astype(float), axis=1))])
        else:
            raise MeshmarkError("crop-ball centre must be a vertex index or a 3D point")
    edges, _ = _unique_edges(F)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    # zero-length edges would vanish from a sparse matrix; a tiny positive length keeps them
    length = np.maximum(length, 1e-300)
    G = sp.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    dist = dijkstra(G, directed=False, indices=c)
    face_key = dist[F].max(axis=1)
    area = _face_areas(V, F)
    total = area.sum()
    if not total > 0:
        raise MeshmarkError("mesh has zero surface area")
    order = np.argsort(face_key, kind="stable")
    reachable = np.isfinite(face_key[order])
    n_reach = int(reachable.sum())
    # prefix[k-1] = area of the k nearest faces; take the k closest to the target (k >= 1)
    prefix = np.cumsum(area[order[:n_reach]])
    k = int(np.argmin(np.abs(prefix - f * total))) + 1
    keep = np.zeros(F.shape[0], dtype=bool)
    keep[order[:k]] = True
    V2, F2, vmap = _keep_faces(V, F, keep)
    return (V2, F2, vmap) if return_map else (V2, F2)


def stretch(V, F, percent, *, axis=0):
    """Non-uniform scaling: the coordinate ``axis`` multiplied by ``1 + percent/100`` about the
    bounding box's centre, the others unchanged (an affine map no similarity undoes; vertex norms,
    which Cho's histogram reads, change by up to ``percent`` %)."""
    V, F = check_arrays(V, F)
    if axis not in (0, 1, 2):
        raise MeshmarkError(f"stretch axis must be 0, 1 or 2, not {axis!r}")
    p = float(percent)
    if not np.isfinite(p) or p <= -100.0:
        raise MeshmarkError(f"stretch must be a finite percentage above -100, not {percent!r}")
    V2 = V.copy()
    mid = 0.5 * (V[:, axis].min() + V[:, axis].max())
    V2[:, axis] = mid + (1.0 + p / 100.0) * (V[:, axis] - mid)
    return V2, F.copy()


def mirror(V, F, *, axis=0):
    """Reflection in the plane ``x_axis = 0`` (the coordinate ``axis`` negated), faces as they were —
    what a modelling tool's mirror does without fixing the winding, so the faces' orientation is
    reversed relative to the surface. A mirror that does fix it is :func:`mirror` then
    :func:`flip_faces`."""
    V, F = check_arrays(V, F)
    if axis not in (0, 1, 2):
        raise MeshmarkError(f"mirror axis must be 0, 1 or 2, not {axis!r}")
    V2 = V.copy()
    V2[:, axis] = -V2[:, axis]
    return V2, F.copy()


def flip_faces(V, F):
    """Every face's orientation reversed (its corners in the opposite order), positions unchanged:
    what exporters between handedness conventions and "flip normals" / "recalculate normals
    inside" do."""
    V, F = check_arrays(V, F)
    return V.copy(), F[:, ::-1].copy()


def reorder(V, F, *, seed=0, roll_corners=True, return_map=False):
    """Random re-ordering of the vertices and of the faces (the geometry is unchanged).

    Vertices are permuted (``V' = V[vertex_map]``), faces are permuted and, with ``roll_corners``,
    each face's corners are rotated cyclically by a random amount (orientation is preserved).
    ``return_map=True`` also returns ``vertex_map``.
    """
    V, F = check_arrays(V, F)
    rng = np.random.default_rng(seed)
    n, m = V.shape[0], F.shape[0]
    vmap = rng.permutation(n)
    inverse = np.empty(n, dtype=np.int64)
    inverse[vmap] = np.arange(n)
    F2 = inverse[F[rng.permutation(m)]]
    if roll_corners:
        shift = rng.integers(0, 3, size=m)
        cols = (np.arange(3)[None, :] + shift[:, None]) % 3
        F2 = np.take_along_axis(F2, cols, axis=1)
    V2 = V[vmap].copy()
    return (V2, F2, vmap) if return_map else (V2, F2)
