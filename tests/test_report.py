"""meshmark.report: the evidence page, on extractions built by hand on an icosphere.

(The page in a real browser is checked in tests/test_quickstart.py.)
"""

from __future__ import annotations

import base64
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from shapes import icosphere

from meshmark.detection import Extraction, RegionBits, detect_from
from meshmark.params import Params
from meshmark.payload import key_fingerprint
from meshmark.report import GLOBAL_TINT, GREY, PALETTE, carrier_colours, evidence_report, null_tail_svg
from meshmark.statistics import reading_level, threshold

N = 64
BITS = np.random.default_rng(3).integers(0, 2, N).astype(np.int8)


def _reading(i, bits, *, kind="local", centre=None, radius=None, seed=-1, partition=0, erased=0):
    e = np.zeros(N, bool)
    e[:erased] = True
    return RegionBits(id=i, seed_vertex=seed, n_vertices=500, bits=np.where(e, 0, bits).astype(np.int8),
                      erased=e, margin=np.where(bits > 0, 1.0, -1.0), kind=kind, partition=partition,
                      centre=centre, radius=radius)


def _extraction(regions):
    return Extraction(method="joint", n_bits=N, regions=tuple(regions),
                      consensus=BITS.copy(), consensus_erased=np.zeros(N, bool))


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)


def _case(noise_seed=0):
    rng = np.random.default_rng(noise_seed)
    return [
        _reading(0, rng.integers(0, 2, N), kind="global"),                      # not found
        _reading(1, BITS, centre=(1.0, 0.0, 0.0), radius=0.5, erased=10),        # found
        _reading(2, rng.integers(0, 2, N), centre=(-1.0, 0.0, 0.0), radius=0.5),  # not found
    ]


def test_colours_mark_the_found_carrier_saturated_and_the_rest_pale(sphere):
    V, F = sphere
    det = detect_from(_extraction(_case()), BITS)
    assert [r.detected for r in det.regions] == [False, True, False]
    colours, swatch = carrier_colours(V, F, det)
    east = np.linalg.norm(V - [1, 0, 0], axis=1) <= 0.5
    west = np.linalg.norm(V - [-1, 0, 0], axis=1) <= 0.5
    assert np.allclose(colours[east], PALETTE[0])            # the first carrier found
    assert np.allclose(colours[west], swatch[2])
    assert np.all(np.abs(swatch[2] - GREY) < np.abs(PALETTE[0] - GREY).max())  # paler
    assert np.allclose(colours[~east & ~west], GREY)          # the global carrier did not read it


def test_a_found_global_carrier_tints_the_whole_surface(sphere):
    V, F = sphere
    regions = [_reading(0, BITS, kind="global"), *_case()[1:]]
    colours, _ = carrier_colours(V, F, detect_from(_extraction(regions), BITS))
    outside = np.linalg.norm(V - [1, 0, 0], axis=1) > 0.5
    outside &= np.linalg.norm(V - [-1, 0, 0], axis=1) > 0.5
    assert np.allclose(colours[outside], GLOBAL_TINT)


def test_salient_regions_are_coloured_by_their_geodesic_cells(sphere):
    V, F = sphere
    north, south = int(np.argmax(V[:, 2])), int(np.argmin(V[:, 2]))
    regions = [_reading(0, BITS, kind="region", seed=north),
               _reading(1, 1 - BITS, kind="region", seed=south)]
    colours, swatch = carrier_colours(V, F, detect_from(_extraction(regions), BITS))
    assert np.allclose(colours[V[:, 2] > 0.1], swatch[0])      # the northern cell: found
    assert np.allclose(colours[V[:, 2] < -0.1], swatch[1])


def test_null_plot_is_valid_svg_with_the_observed_and_threshold_lines():
    tau = threshold(32, 32, 10)
    svg = null_tail_svg(32, 32, reading_level(10, 1, 1e-6), 1e-6, 0.9, tau)
    root = ET.fromstring(svg)
    texts = " ".join(t.text or "" for t in root.iter("{http://www.w3.org/2000/svg}text"))
    assert "observed 0.900" in texts and f"τ = {tau:.3f}" in texts
    (curve,) = root.iter("{http://www.w3.org/2000/svg}polyline")
    ys = [float(p.split(",")[1]) for p in curve.get("points").split()]
    assert ys == sorted(ys)                                    # a tail: falls as c grows


def test_the_page_holds_the_verdict_the_numbers_and_the_mesh_but_not_the_key(sphere):
    V, F = sphere
    ext = _extraction(_case())
    det = detect_from(ext, BITS)
    page = evidence_report(V, F, ext, BITS, key="top secret", params=Params(), source_name="s.ply",
                           source_sha256="ab" * 32)
    assert "Mark found." in page and "top secret" not in page
    assert key_fingerprint("top secret") in page
    assert f"{det.false_positive_probability:.3g}" in page and f"{det.threshold:.3f}" in page
    assert "ab" * 32 in page and "s.ply" in page
    assert page.count('<img alt="') == 4
    data = json.loads(re.search(r'<script type="application/json" id="mesh-data">(.*?)</script>',
                                page, re.S).group(1))
    P = np.frombuffer(base64.b64decode(data["positions"]), "<f4").reshape(-1, 3)
    T = np.frombuffer(base64.b64decode(data["faces"]), "<u4").reshape(-1, 3)
    assert P.shape == V.shape and np.array_equal(T, F)
    assert np.linalg.norm(P, axis=1).max() == pytest.approx(1.0, abs=1e-6)   # in the unit ball


def test_a_page_without_the_mark_says_so(sphere):
    V, F = sphere
    rng = np.random.default_rng(9)
    ext = _extraction([_reading(0, rng.integers(0, 2, N), kind="global")])
    page = evidence_report(V, F, ext, BITS, key=None)
    assert "Mark not found." in page and "does not show that the mesh was never marked" in page


def test_large_meshes_are_shown_simplified(sphere):
    V, F = icosphere(4)
    page = evidence_report(V, F, _extraction(_case()), BITS, key=None, max_display_faces=1000)
    data = json.loads(re.search(r'id="mesh-data">(.*?)</script>', page, re.S).group(1))
    n_faces = len(base64.b64decode(data["faces"])) // 12
    assert n_faces <= 1100 and f"shown simplified from {len(F)} to {n_faces} faces" in page
