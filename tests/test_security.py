"""The attacks on the mark itself (meshmark.security): each does what it says."""

from __future__ import annotations

import numpy as np
import pytest
from shapes import bumpy

from meshmark.params import Params
from meshmark.regional import read_region
from meshmark.regions import analyse
from meshmark.security import average, flatten
from meshmark.watermark import detect_arrays, embed_arrays


def test_flatten_brings_every_bin_of_the_global_carrier_to_the_level():
    """Flattening a mesh marked with Cho's method: the detector's own (resynchronised) reading of
    the carrier is back at the level of an unmarked mesh's natural spread (median |margin| 0.2–0.3
    here, against ≥ 0.5 marked), the bits are uncorrelated with the payload and the mark is not
    detected — at a displacement below the mark's."""
    V, F = bumpy(4, seed=21)
    bits = np.random.default_rng(21).integers(0, 2, 64)
    params = Params(method="global")
    W, _ = embed_arrays(V, F, bits, key="s", params=params)

    def margins(X):
        (reg,) = analyse(X, F, params)
        r, _ = read_region(X, reg, params)
        return np.abs(r.margin[~r.erased])

    assert np.median(margins(W)) > 0.5
    A = flatten(W, F, params=params)
    assert np.median(margins(A)) < 0.4
    det = detect_arrays(A, F, bits, key="s", params=params)
    assert not det.detected and abs(det.max_correlation) < 0.4
    move = np.linalg.norm(A - W, axis=1).max()
    mark = np.linalg.norm(W - V, axis=1).max()
    assert move < mark
    np.testing.assert_array_equal(A.shape, W.shape)


def test_average_is_the_vertexwise_mean_and_refuses_mismatched_copies():
    a, b, c = (np.random.default_rng(i).normal(size=(10, 3)) for i in range(3))
    np.testing.assert_allclose(average([a, b, c]), (a + b + c) / 3)
    with pytest.raises(ValueError):
        average([a])
    with pytest.raises(ValueError):
        average([a, b[:5]])
