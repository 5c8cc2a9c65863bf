"""Robustness: the default method's mark survives each attack family on a real mesh (issue 13).

One marked spot_9511v (the default ``joint``, a random payload and key) is shared by every test; each
attack is applied at a modest strength and the mark must be detected, with the best carrier's
correlation above a floor a little under what ``meshmark bench --quick`` measures (docs/RESULTS.md:
1.00 after noise 0.1 %, 10 smoothing steps, 10-bit quantization and a 10 % crop, 0.97 after 30 %
simplification and 8-bit quantization, 0.94 after midpoint subdivision; 9 bits, between the grid's
8 and 10, read 1.00 when this test was written). A regression that loses the mark under one attack
fails here, not only in the bench.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from meshmark import attacks
from meshmark.params import Params
from meshmark.watermark import detect_arrays, embed_arrays

MESH = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "spot_9511v.ply"
pytestmark = pytest.mark.skipif(not MESH.is_file(), reason="../shared/meshes not present")
KEY = "robustness-test"


@pytest.fixture(scope="module")
def marked():
    from meshmark.mesh import load_mesh

    mesh = load_mesh(MESH)
    bits = np.random.default_rng(11).integers(0, 2, 64)
    W, report = embed_arrays(mesh.vertices, mesh.faces, bits, key=KEY, params=Params())
    assert report.n_marked_regions >= 2  # the global carrier and at least one local one
    return mesh.vertices, mesh.faces, W, bits


ATTACKS = {
    "noise 0.1 %": (lambda V, F: attacks.noise(V, F, 0.1, seed=5), 0.9),
    "smoothing 10": (lambda V, F: attacks.smooth(V, F, 10), 0.9),
    "quantization 9 bits": (lambda V, F: attacks.quantize(V, F, 9), 0.9),
    "simplification 30 %": (lambda V, F: attacks.simplify(V, F, 0.3), 0.85),
    "midpoint subdivision": (lambda V, F: attacks.subdivide(V, F), 0.85),
    "plane crop 10 %": (lambda V, F: attacks.crop_plane(V, F, 0.1, seed=2), 0.9),
    "similarity": (lambda V, F: attacks.similarity(V, F, seed=4), 0.99),
    # what pipelines do outside the bench grid (benchmarks/bench_pipeline.py: 1.00 on spot for each)
    "triangle soup": (lambda V, F: attacks.unweld(V, F), 0.99),
    "edge flips 20 %": (lambda V, F: attacks.flip_edges(V, F, 0.2, seed=3), 0.95),
    "vertex clustering 100": (lambda V, F: attacks.cluster(V, F, 100), 0.95),
    "Taubin smoothing 1": (lambda V, F: attacks.taubin(V, F, 1), 0.9),
}


@pytest.mark.parametrize("name", list(ATTACKS))
def test_mark_survives(marked, name):
    _, F, W, bits = marked
    attack, floor = ATTACKS[name]
    Va, Fa = attack(W, F)
    det = detect_arrays(Va, Fa, bits, key=KEY)
    assert det.detected, name
    assert max(r.correlation for r in det.regions) >= floor, name


def test_the_same_crop_of_the_unmarked_mesh_is_not_detected(marked):
    V, F, _, bits = marked
    Va, Fa = attacks.crop_plane(V, F, 0.1, seed=2)
    assert not detect_arrays(Va, Fa, bits, key=KEY).detected
