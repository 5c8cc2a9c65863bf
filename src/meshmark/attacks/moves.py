"""Attacks that move vertices and keep the faces: similarity, noise, smoothing, quantization, stretch,
mirror."""

from __future__ import annotations

import numpy as np

from meshmark.attacks._common import _whole_number, umbrella_operator
from meshmark.errors import MeshmarkError
from meshmark.mesh import check_arrays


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
    n_it = _whole_number(iterations, "smoothing iterations")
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


def taubin(V, F, iterations, *, lam=0.5, mu=-0.53):
    """Taubin's λ|μ smoothing (SIGGRAPH 1995) with the umbrella operator: each iteration a shrinking
    step ``v ← v + λ (mean(N(v)) − v)`` and an inflating one with μ < −λ, so the surface loses its
    high frequencies but not its volume. The defaults (λ 0.5, μ −0.53, as MeshLab's "Taubin
    Smooth" filter; 10 iterations there) are far stronger per step than the benchmark's λ = 0.03:
    what an artist's "smooth" button does, not a small perturbation. Returns new (V', F')."""
    V, F = check_arrays(V, F)
    n_it = _whole_number(iterations, "Taubin smoothing iterations")
    lam, mu = float(lam), float(mu)
    if not (np.isfinite(lam) and np.isfinite(mu) and 0 < lam <= 1 and -1 <= mu < -lam):
        raise MeshmarkError(f"Taubin smoothing needs 0 < lam <= 1 and -1 <= mu < -lam, got lam {lam}, "
                            f"mu {mu}")
    W, has_nb = umbrella_operator(V.shape[0], F)
    X = V.copy()
    for _ in range(n_it):
        for step in (lam, mu):
            # vertices without neighbours stay put (their umbrella is themselves)
            X = X + step * np.where(has_nb[:, None], W @ X - X, 0.0)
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
