"""Small meshes built in code, shared by the tests."""

from __future__ import annotations

import numpy as np
import trimesh


def icosphere(sub=4):
    m = trimesh.creation.icosphere(subdivisions=sub)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def bumpy(sub=4, seed=3, n=12):
    """A unit sphere with ``n`` random Gaussian bumps: many distinct mean-shift modes."""
    V, F = icosphere(sub)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    amp = rng.uniform(0.15, 0.35, n)
    r = 1 + sum(a * np.exp(-np.sum((V - d) ** 2, 1) / (2 * 0.2**2)) for a, d in zip(amp, dirs,
                                                                                    strict=True))
    return V * r[:, None], F
