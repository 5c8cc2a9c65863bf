"""Tests of the local method end to end: blind reading (meshmark.detection) through the watermark front."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from shapes import bumpy

from meshmark import attacks
from meshmark.balls import ball
from meshmark.carriers import local_carrier, local_carrier_signs
from meshmark.detection import Extraction, RegionBits, read_local, read_scanned, search_for
from meshmark.errors import MeshmarkError
from meshmark.params import Params
from meshmark.scan import scan_search
from meshmark.smoothing import analysis_surface
from meshmark.statistics import threshold
from meshmark.surface import geometry
from meshmark.watermark import (
    detect_arrays,
    detect_from,
    embed_arrays,
    extract_arrays,
    local_extraction,
)

PARAMS = Params(method="local", n_bits=32, local_band=(0.1, 0.25))
KEY = "test-key"


def _marked_bumpy(params: Params, payload_seed: int):
    """A 10k-vertex bumpy sphere marked with a random 32-bit payload: (V, F, W, bits, report)."""
    V, F = bumpy(5, seed=5)
    bits = np.random.default_rng(payload_seed).integers(0, 2, 32)
    W, report = embed_arrays(V, F, bits, key=KEY, params=params)
    return V, F, W, bits, report


@pytest.fixture(scope="module")
def marked():
    return _marked_bumpy(PARAMS, 7)


def test_embed_reports_only_carriers_that_read_back(marked):
    V, F, W, bits, report = marked
    assert report.method == "local" and report.strength == pytest.approx(0.1)
    assert report.n_marked_regions >= 1
    for r in report.regions:
        assert r.kind == "local" and r.marked and r.errors == 0
        assert r.bits_read_back + r.erasures == 32
    # only positions change, and by little
    assert W.shape == V.shape
    assert 0 < np.linalg.norm(W - V, axis=1).max() < 0.01 * np.linalg.norm(np.ptp(V, axis=0))


@pytest.fixture(scope="module")
def extraction(marked):
    V, F, W, bits, report = marked
    return extract_arrays(W, F, key=KEY, params=PARAMS)


def test_marked_mesh_is_detected_and_every_reported_carrier_is_found(marked, extraction):
    V, F, W, bits, report = marked
    det = detect_from(extraction, bits, PARAMS)
    assert det.detected and det.n_detected_regions >= 1
    assert all(r.kind == "local" for r in det.regions)
    ext = extraction
    diag = report.bbox_diagonal
    for rep in report.regions:
        # the same pair may be read at several reaches: the reported one is read at its own
        same = [r for r in ext.regions if r.reach == rep.reach and not r.mirrored
                and np.linalg.norm(np.subtract(r.centre, rep.centre)) < 1e-6 * diag]
        assert len(same) == 1
        read = ~same[0].erased
        assert np.array_equal(same[0].bits[read], bits[read])
    # the consensus of the carriers that read like marked ones is the payload
    assert ext.consensus_hex == report.payload


def test_every_readings_decision_is_eq_15_and_its_exact_tails(marked, extraction):
    """detect_from decides all readings at once; each one's correlation is eq. 15 over its read
    bins and its p-values are the exact tails of that reading alone."""
    from meshmark.statistics import correlation, margin_tail, null_tail_probability

    bits = marked[3]
    for payload in (bits, np.random.default_rng(4).integers(0, 2, 32)):
        det = detect_from(extraction, payload, PARAMS)
        assert len(det.regions) == len(extraction.regions) > 10
        for r, d in zip(extraction.regions, det.regions, strict=True):
            keep = ~r.erased
            want = correlation(payload[keep], r.bits[keep]) if keep.sum() > 1 else 0.0
            assert d.correlation == pytest.approx(want, abs=1e-12)
            n1, m1 = int(payload[keep].sum()), int(r.bits[keep].sum())
            p_corr = max(null_tail_probability(want, n1, int(keep.sum()) - n1),
                         null_tail_probability(want, m1, int(keep.sum()) - m1))
            assert d.p_correlation == p_corr
            assert d.p_margin == margin_tail(payload, r.margin, r.erased)


def test_unmarked_mesh_wrong_key_and_wrong_payload_are_not_detected(marked, extraction):
    V, F, W, bits, _ = marked
    assert not detect_arrays(V, F, bits, key=KEY, params=PARAMS).detected
    assert not detect_arrays(W, F, bits, key="another key", params=PARAMS).detected
    assert not detect_from(extraction, 1 - bits, PARAMS).detected
    rng = np.random.default_rng(11)
    for _ in range(20):
        assert not detect_from(extraction, rng.integers(0, 2, 32), PARAMS).detected


def test_detected_after_rotation_scaling_translation(marked):
    V, F, W, bits, _ = marked
    R = Rotation.from_euler("xyz", [0.4, -1.1, 2.0]).as_matrix()
    W2 = 3.7 * W @ R.T + np.array([5.0, -2.0, 11.0])
    assert detect_arrays(W2, F, bits, key=KEY, params=PARAMS).detected


@pytest.mark.parametrize("change", ["flip the faces", "mirror", "mirror and flip"])
def test_local_carriers_read_whatever_the_faces_orientation(marked, change):
    # a carrier's axis takes its sign from the faces' winding: flipping the faces (exporters,
    # "recalculate normals") or mirroring the mesh reverses it; the extractor reads both signs
    V, F, W, bits, report = marked
    flip_x = np.array([-1.0, 1.0, 1.0])
    W2 = W * flip_x if "mirror" in change else W
    F2 = F[:, ::-1] if "flip" in change else F
    found = read_local(W2, F2, 32, search_for(PARAMS.local_band), min_count=5, strength=0.1)
    # each pair read twice, once at each sign
    assert sum(f.mirrored for f in found) >= 0.9 * sum(not f.mirrored for f in found)
    det = detect_from(local_extraction(found, KEY, PARAMS), bits, PARAMS)
    assert det.detected
    tol = 1e-6 * np.linalg.norm(np.ptp(W, axis=0))
    turned = change != "mirror and flip"   # a mirror that fixes the winding keeps the sign
    for rep in report.regions:   # every reported carrier read right at the sign the change implies
        c = np.array(rep.centre) * (flip_x if "mirror" in change else 1.0)
        j = next(j for j, f in enumerate(found)
                 if f.mirrored == turned and np.linalg.norm(f.spec.centre - c) < tol)
        assert det.regions[j].detected and det.regions[j].correlation == pytest.approx(1.0)
        assert det.regions[j].mirrored == turned
    # unmarked: still not detected, reading both signs
    assert not detect_arrays(V * flip_x, F, bits, key=KEY, params=PARAMS).detected


def test_both_signs_of_the_axis_are_carriers_mirrored():
    V, F = bumpy(4, seed=2)
    g = geometry(analysis_surface(V, F), F)
    gm = geometry(analysis_surface(V * np.array([-1.0, 1.0, 1.0]), F), F)
    c, p, R = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.0, 0.95]), 0.35
    car = local_carrier(g, c, p, R)
    twin = local_carrier(gm, c * [-1, 1, 1], p * [-1, 1, 1], R, flip=True)
    np.testing.assert_allclose(twin.axis, car.axis * [-1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(twin.origin, car.origin * [-1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(twin.rho_range, car.rho_range, rtol=1e-12)
    flipped = local_carrier(g, c, p, R, flip=True)
    np.testing.assert_allclose(flipped.axis, -car.axis)
    assert np.dot(flipped.origin - c, car.axis) > 0 > np.dot(car.origin - c, car.axis)
    # both signs at once (what the extractor reads): the same two carriers
    for reach in (1.0, 2.0):
        one = (local_carrier(g, c, p, R / reach, reach=reach),
               local_carrier(g, c, p, R / reach, reach=reach, flip=True))
        for a, b in zip(local_carrier_signs(g, c, p, R / reach, reach=reach), one, strict=True):
            np.testing.assert_array_equal(a.vertices, b.vertices)
            np.testing.assert_array_equal(a.weights, b.weights)
            np.testing.assert_array_equal(a.origin, b.origin)
            assert a.rho_range == b.rho_range


@pytest.fixture(scope="module")
def first_carrier(marked):
    """The analysis-surface geometry of the marked mesh and the carrier spec the blind search
    finds at the first reported carrier."""
    V, F, W, bits, report = marked
    found = read_local(W, F, 32, search_for(PARAMS.local_band), min_count=5, strength=0.1)
    rep = report.regions[0]
    spec = min(found, key=lambda f: np.linalg.norm(f.spec.centre - np.array(rep.centre))).spec
    return geometry(analysis_surface(W, F), F), spec


def test_detected_after_a_crop_that_keeps_one_carrier_whole(marked, first_carrier):
    V, F, W, bits, report = marked
    # cut 25 % of the area on the side facing away from the first carrier and its partner: both
    # balls stay whole, so the carrier is exactly as embedded (the point of local carriers)
    g, spec = first_carrier
    mid = 0.5 * (spec.centre + spec.partner)
    direction = -mid / np.linalg.norm(mid)
    W2, F2, vmap = attacks.crop_plane(W, F, 0.25, direction=direction, return_map=True)
    kept = np.zeros(len(W), bool)
    kept[vmap] = True
    assert kept[ball(g, spec.centre, spec.radius)].all()
    assert kept[ball(g, spec.partner, spec.radius)].all()
    assert detect_arrays(W2, F2, bits, key=KEY, params=PARAMS).detected
    # and the same crop of the unmarked mesh is not
    V2, G2 = attacks.crop_plane(V, F, 0.25, direction=direction)
    assert not detect_arrays(V2, G2, bits, key=KEY, params=PARAMS).detected


def test_a_carrier_whose_partner_was_cut_is_found_by_the_radius_scan(marked, first_carrier):
    # cut just beyond a marked carrier's own ball, through its partner's: the pair search cannot
    # find it (its radius came from the partner), the radius scan finds it from its mark, at the
    # sign it was marked, and it reads every bit
    V, F, W, bits, report = marked
    g, spec = first_carrier
    c, R = spec.centre, spec.radius
    d = (spec.partner - c) / np.linalg.norm(spec.partner - c)
    keep = np.all((W[F] - c) @ d <= 1.1 * R, axis=1)
    W2, F2, vmap = attacks._keep_faces(W, F, keep)
    kept = np.zeros(len(W), bool)
    kept[vmap] = True
    assert kept[ball(g, c, R)].all() and not kept[ball(g, spec.partner, R)].all()
    tol = 1e-3 * R
    pairs = read_local(W2, F2, 32, search_for(PARAMS.local_band), min_count=5, strength=0.1,
                       min_capacity=160)
    assert not any(np.linalg.norm(f.spec.centre - c) < tol and abs(f.spec.radius / R - 1) < 5e-4
                   for f in pairs)
    band = PARAMS.local_band
    scanned = read_scanned(W2, F2, 32, scan_search(search_for(band), band), min_count=5,
                           strength=0.1, min_capacity=160)
    # the cut moves the analysis surface near it a little (the ball's own fixed point by 4e-4 R):
    # the scan's carrier is within 0.2 % of the embedded one
    hit = [f for f in scanned if np.linalg.norm(f.spec.centre - c) < 2e-3 * R
           and abs(f.spec.radius / R - 1) < 2e-3]
    assert hit and hit[0].scanned and not hit[0].mirrored
    ext = local_extraction(hit[:1], KEY, PARAMS)
    r = ext.regions[0]
    assert r.scanned and np.array_equal(r.bits[~r.erased], bits[~r.erased])
    det = detect_from(ext, bits, PARAMS)
    assert det.detected and det.regions[0].scanned and det.to_dict()["regions"][0]["scanned"]


def test_detection_skips_the_radius_scan_only_where_the_decision_is_made(marked):
    # after 0.1 % noise no reading looks marked (energy < 0.95), so the extraction runs the radius
    # scan; the pair search's carriers already detect the payload, so detection skips it — with
    # the same decision and every other reading's corrected p-value the same (the scan's budget
    # share is set aside either way)
    V, F, W, bits, _ = marked
    W2, _ = attacks.noise(W, F, 0.1, seed=1)
    full = detect_arrays(W2, F, bits, key=KEY, params=PARAMS, thorough=True)
    quick = detect_arrays(W2, F, bits, key=KEY, params=PARAMS)
    assert full.detected and quick.detected and quick.n_detected_regions >= 1
    assert quick.scan_skipped and not full.scan_skipped and quick.to_dict()["scan_skipped"]
    unscanned = [r for r in full.regions if not r.scanned]
    assert len(unscanned) == len(quick.regions)
    for a, b in zip(unscanned, quick.regions, strict=True):
        assert a.centre == b.centre and a.p_corrected == b.p_corrected
        assert a.detected == b.detected
    # a test that does not hold lets the scan run: the extraction is the thorough one
    ext = extract_arrays(W2, F, key=KEY, params=PARAMS, until=lambda e: False)
    assert not ext.scan_skipped and len(ext.regions) == len(full.regions)


@pytest.fixture(scope="module")
def elongated():
    """A bumpy sphere stretched 2× along x, marked: its pair carriers leave room for unpaired
    ones (on the round sphere the four pair carriers cover every stable mode)."""
    V, F = bumpy(5, seed=5)
    V = V * np.array([2.0, 1.0, 1.0])
    bits = np.random.default_rng(7).integers(0, 2, 32)
    W, report = embed_arrays(V, F, bits, key=KEY, params=PARAMS)
    return V, F, W, bits, report


def test_unpaired_carriers_are_marked_and_found_by_the_radius_scan_alone(elongated):
    # besides its pair carriers the embedder marks mean-shift modes at radii of its own choice
    # (Params.unpaired_carriers): the pair search cannot find them, the radius scan can, from
    # their own ball alone
    V, F, W, bits, report = elongated
    unpaired = [r for r in report.regions if r.paired is False]
    assert unpaired and all(r.errors == 0 and r.kind == "local" for r in unpaired)
    assert any(r.paired for r in report.regions)
    band = PARAMS.local_band
    pairs = read_local(W, F, 32, search_for(band), min_count=5, strength=0.1, min_capacity=160)
    for rep in unpaired:
        c, R = np.array(rep.centre), rep.radius
        assert not any(np.linalg.norm(f.spec.centre - c) < 1e-2 * R
                       and abs(f.spec.radius / R - 1) < 1e-2 for f in pairs)
    # keep a cap just beyond the first one's ball: the scan finds it and reads every bit
    rep = unpaired[0]
    c, R = np.array(rep.centre), rep.radius
    n = c / np.linalg.norm(c)
    keep = np.all((W[F] - c) @ n >= -1.1 * R, axis=1)
    W2, F2, vmap = attacks._keep_faces(W, F, keep)
    kept = np.zeros(len(W), bool)
    kept[vmap] = True
    assert kept[ball(geometry(analysis_surface(W, F), F), c, R)].all()
    scanned = read_scanned(W2, F2, 32, scan_search(search_for(band), band), min_count=5,
                           strength=0.1, min_capacity=160)
    hit = [f for f in scanned if np.linalg.norm(f.spec.centre - c) < 2e-3 * R
           and abs(f.spec.radius / R - 1) < 2e-3]
    assert hit and not hit[0].mirrored
    ext = local_extraction(hit[:1], KEY, PARAMS)
    r = ext.regions[0]
    assert np.array_equal(r.bits[~r.erased], bits[~r.erased])
    assert detect_from(ext, bits, PARAMS).detected
    assert detect_arrays(W2, F2, bits, key=KEY, params=PARAMS).detected
    V2, G2, _ = attacks._keep_faces(V, F, keep)
    assert not detect_arrays(V2, G2, bits, key=KEY, params=PARAMS).detected


def test_mesh_too_small_for_local_carriers_is_refused():
    m = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices: no carrier holds 64 × 5
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    bits = np.random.default_rng(0).integers(0, 2, 64)
    with pytest.raises(MeshmarkError, match="local carriers"):
        embed_arrays(V, F, bits, params=Params(method="local"))


@pytest.fixture(scope="module")
def unmarked_readings(marked):
    V, F, W, bits, _ = marked
    return read_local(V, F, 32, search_for(PARAMS.local_band), min_count=5, strength=0.1,
                      min_capacity=32 * 5)


def test_wrong_keys_and_payloads_are_never_detected(marked, unmarked_readings):
    # the search does not depend on the key: one search of the marked mesh, 100 wrong keys; and the
    # unmarked mesh against 100 random payloads
    V, F, W, bits, _ = marked
    found = read_local(W, F, 32, search_for(PARAMS.local_band), min_count=5, strength=0.1,
                       min_capacity=32 * 5)
    assert detect_from(local_extraction(found, KEY, PARAMS), bits, PARAMS).detected
    for k in range(100):
        assert not detect_from(local_extraction(found, f"wrong-{k}", PARAMS), bits, PARAMS).detected
    ext = local_extraction(unmarked_readings, KEY, PARAMS)
    rng = np.random.default_rng(3)
    for _ in range(100):
        assert not detect_from(ext, rng.integers(0, 2, 32), PARAMS).detected


def test_p_values_of_unmarked_readings_are_conservative(unmarked_readings):
    # Under the null (no mark), P(p ≤ q) ≤ q for every reading. Readings overlap and sparse bins read
    # biased bits, which the detector's two-sided null (max of the two p-values) must absorb.
    # Stated tolerance: the empirical rate at q ∈ {0.01, 0.05, 0.2} is at most 1.5·q + 0.01.
    ext = local_extraction(unmarked_readings, KEY, PARAMS)
    rng = np.random.default_rng(4)
    p = np.array([r.p_value for _ in range(20)
                  for r in detect_from(ext, rng.integers(0, 2, 32), PARAMS).regions])
    assert p.size >= 20 * 100
    for q in (0.01, 0.05, 0.2):
        assert (p <= q).mean() <= 1.5 * q + 0.01, (q, (p <= q).mean())


def test_margin_tails_of_unmarked_readings_are_exact_under_random_keys(unmarked_readings):
    # The margin test's null (every compared bit a fair coin given the reading) holds on an unmarked
    # mesh under any key: P(p ≤ q) ≤ q. Stated tolerance as above: at most 1.5·q + 0.01.
    rng = np.random.default_rng(6)
    p = np.array([r.p_margin for k in range(20)
                  for r in detect_from(local_extraction(unmarked_readings, f"k{k}", PARAMS),
                                       rng.integers(0, 2, 32), PARAMS).regions])
    assert p.size >= 20 * 100 and np.all((p > 0) & (p <= 1))
    for q in (0.01, 0.05, 0.2):
        assert (p <= q).mean() <= 1.5 * q + 0.01, (q, (p <= q).mean())


def _one_reading(bits, margin, keyed: bool) -> Extraction:
    read = (margin > 0).astype(np.int8)
    r = RegionBits(id=0, seed_vertex=-1, n_vertices=1000, bits=read,
                   erased=np.zeros(bits.size, bool), margin=margin, kind="local")
    return Extraction(method="local", n_bits=bits.size, regions=(r,), consensus=read,
                      consensus_erased=np.zeros(bits.size, bool), keyed=keyed)


def test_a_keyed_decision_adds_the_margin_test_and_an_unkeyed_one_does_not():
    params = Params(method="local", n_bits=64)
    bits = np.random.default_rng(9).integers(0, 2, 64)
    m = np.where(bits == 1, 1.0, -1.0)
    m[:22] *= -0.1           # 42 of 64 right: eq. 15 alone is far from 1e-6
    keyed = detect_from(_one_reading(bits, m, True), bits, params)
    plain = detect_from(_one_reading(bits, m, False), bits, params)
    assert plain.regions[0].p_margin is None and not plain.detected
    assert plain.regions[0].p_value == plain.regions[0].p_correlation > 1e-3
    r = keyed.regions[0]
    assert keyed.detected and r.p_value == 2 * min(r.p_correlation, r.p_margin)
    assert r.p_correlation == plain.regions[0].p_correlation


def test_a_carrier_read_at_both_signs_is_one_place():
    # read_local reads each pair at both signs of its axis: where both read the mark (a flat
    # patch, whose norms are the same from either side), they are one place on the mesh
    params = Params(method="local", n_bits=64)
    bits = np.random.default_rng(4).integers(0, 2, 64)
    m = np.where(bits == 1, 1.0, -1.0)
    one = dict(seed_vertex=-1, n_vertices=900, bits=bits.astype(np.int8),
               erased=np.zeros(64, bool), margin=m, kind="local", radius=0.2, reach=1.0)
    regions = (RegionBits(id=0, centre=(0.0, 0.0, 1.0), **one),
               RegionBits(id=1, centre=(0.0, 0.0, 1.0), mirrored=True, **one),
               RegionBits(id=2, centre=(0.0, 1.0, 0.0), **one))
    ext = Extraction(method="local", n_bits=64, regions=regions, consensus=bits.astype(np.int8),
                     consensus_erased=np.zeros(64, bool), keyed=True)
    det = detect_from(ext, bits, params)
    assert all(r.detected for r in det.regions) and det.regions[1].mirrored
    assert det.n_detected_regions == 2


def test_the_global_carrier_and_each_reach_share_the_budget_equally():
    # one global reading and 40 local ones (30 at reach 1, 10 at reach 2): three groups, a third
    # of the rate each; the global carrier's p-value is corrected × 3, not over all 41 readings
    params = Params(method="joint", n_bits=64)
    bits = np.random.default_rng(2).integers(0, 2, 64)
    rng = np.random.default_rng(3)
    read = bits.copy()
    read[:12] ^= 1                                   # 52 of 64 right
    regions = [RegionBits(id=0, seed_vertex=-1, n_vertices=9000, bits=read.astype(np.int8),
                          erased=np.zeros(64, bool), margin=np.where(read == 1, 1.0, -1.0),
                          kind="global")]
    for i in range(40):
        noise = rng.integers(0, 2, 64).astype(np.int8)
        regions.append(RegionBits(id=i + 1, seed_vertex=-1, n_vertices=900, bits=noise,
                                  erased=np.zeros(64, bool), margin=np.where(noise, 1.0, -1.0),
                                  kind="local", reach=1.0 if i < 30 else 2.0))
    ext = Extraction(method="joint", n_bits=64, regions=tuple(regions), consensus=read,
                     consensus_erased=np.zeros(64, bool))
    det = detect_from(ext, bits, params)
    g = det.regions[0]
    assert g.p_corrected == pytest.approx(3 * g.p_value, rel=1e-9)
    assert det.regions[1].p_corrected == pytest.approx(
        min(1.0, 3 * (1 - (1 - det.regions[1].p_value) ** 30)), rel=1e-9)
    assert det.regions[-1].level > det.regions[1].level      # 10 readings at reach 2, 30 at 1
    # 52 of 64 right: detected with its third of the rate, not when corrected over all readings
    assert g.detected and det.detected and det.false_positive_probability == g.p_corrected
    assert 1 - (1 - g.p_value) ** 41 > 1e-6
    assert det.threshold == pytest.approx(threshold(int(bits.sum()), 64 - int(bits.sum()), 1,
                                                    1e-6 / 3))
    # alone in a single group (method "global"), the same reading is corrected for itself only
    alone = detect_from(Extraction(method="global", n_bits=64, regions=(replace(
        regions[0], kind="region"),), consensus=read, consensus_erased=np.zeros(64, bool)),
        bits, params)
    assert alone.regions[0].p_corrected == alone.regions[0].p_value


SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


@pytest.mark.parametrize("method", ["local", "joint"])
@pytest.mark.parametrize("name", ["bunny_npm", "casting"])
def test_small_or_high_genus_real_meshes_read_back_or_refuse(name, method):
    # issue 8: a 1.8k-vertex mesh and casting (genus 9) — every reported carrier reads back and the
    # mark is detected, or embed refuses (exit 2 in the CLI); never a mark nobody can read
    path = SHARED / f"{name}.ply"
    if not path.is_file():
        pytest.skip("../shared/meshes not present")
    from meshmark.mesh import load_mesh

    mesh = load_mesh(path)
    bits = np.random.default_rng(5).integers(0, 2, 64)
    params = Params(method=method)
    try:
        W, report = embed_arrays(mesh.vertices, mesh.faces, bits, key=KEY, params=params)
    except MeshmarkError as exc:
        assert "carrier" in str(exc)
        return
    assert report.n_marked_regions >= 1
    assert all(r.errors == 0 and r.marked for r in report.regions)
    det = detect_arrays(W, mesh.faces, bits, key=KEY, params=params)
    assert det.detected and det.n_detected_regions >= 1


# --- method "joint": Cho's global carrier and the local carriers in one embedding ----------------

JOINT = Params(method="joint", n_bits=32, local_band=(0.1, 0.25))


@pytest.fixture(scope="module")
def joint_marked():
    return _marked_bumpy(JOINT, 8)


def test_joint_marks_the_global_carrier_and_local_ones(joint_marked):
    V, F, W, bits, report = joint_marked
    assert report.method == "joint" and report.strength == pytest.approx(0.2)
    kinds = [r.kind for r in report.regions]
    assert kinds.count("global") == 1 and kinds[0] == "global"
    assert kinds.count("local") >= 1
    assert all(r.marked and r.errors == 0 for r in report.regions)
    det = detect_arrays(W, F, bits, key=KEY, params=JOINT)
    assert det.detected and det.regions[0].kind == "global" and det.regions[0].detected
    assert sum(r.detected for r in det.regions if r.kind == "local") >= 1
    assert extract_arrays(W, F, key=KEY, params=JOINT).consensus_hex == report.payload
    # the global carrier reads as the global method reads it: the same correlation
    glob = detect_arrays(W, F, bits, key=KEY, params=JOINT.replace(method="global"))
    assert glob.regions[0].correlation == pytest.approx(det.regions[0].correlation)


def test_joint_survives_a_global_attack_and_a_crop(joint_marked):
    V, F, W, bits, report = joint_marked
    # noise 0.3 %: the local carriers' bins are too narrow for it, the global carrier holds
    Wn, Fn = attacks.noise(W, F, 0.3, seed=2)
    det = detect_arrays(Wn, Fn, bits, key=KEY, params=JOINT)
    assert det.detected and det.regions[0].detected
    # a crop that keeps a marked local carrier whole: the global carrier is lost, a local one holds
    rep = next(r for r in report.regions if r.kind == "local")
    found = read_local(W, F, 32, search_for(JOINT.local_band), min_count=5, strength=0.1)
    spec = min(found, key=lambda f: np.linalg.norm(f.spec.centre - np.array(rep.centre))).spec
    mid = 0.5 * (spec.centre + spec.partner)
    direction = -mid / np.linalg.norm(mid)
    W2, F2 = attacks.crop_plane(W, F, 0.25, direction=direction)
    det = detect_arrays(W2, F2, bits, key=KEY, params=JOINT)
    assert det.detected and any(r.detected for r in det.regions if r.kind == "local")
    V2, G2 = attacks.crop_plane(V, F, 0.25, direction=direction)
    assert not detect_arrays(V2, G2, bits, key=KEY, params=JOINT).detected


def test_joint_unmarked_and_wrong_keys_are_not_detected(joint_marked):
    V, F, W, bits, _ = joint_marked
    assert not detect_arrays(V, F, bits, key=KEY, params=JOINT).detected
    assert not detect_arrays(W, F, bits, key="another key", params=JOINT).detected


def test_joint_reads_the_global_carrier_as_measured_where_the_search_locks_onto_rings():
    # A subdivided cube: its vertices sit on few distinct norms (two per bin), and after 0.1 %
    # noise the range search can prefer a range that puts a ring of them on a bin edge (its mean
    # 0 or 1: a large mark energy) — with this payload, key and noise it reads 0.55. The reading
    # at the mesh's own centroid and tail-mean range still carries the mark
    # (joint._unsynchronised). Not every draw fails so: over 4 payloads × 4 noise seeds on this
    # cube both readings detected (docs/taubin.md, "Meshes made of rings").
    m = trimesh.creation.box()
    for _ in range(5):
        m = m.subdivide()
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    DEFAULT = Params()   # 64 bits
    bits = np.random.default_rng(0).integers(0, 2, 64)
    W, _ = embed_arrays(V, F, bits, key="k", params=DEFAULT)
    det = detect_arrays(*attacks.noise(W, F, 0.1, seed=2), bits, key="k", params=DEFAULT)
    synced, measured = [r for r in det.regions if r.kind == "global"]
    assert (synced.partition, measured.partition) == (0, 1)
    assert measured.detected and measured.correlation >= 0.85
    assert synced.correlation < measured.correlation - 0.2
    one = Params(sync_search=0.0, sync_centre=0.0)   # nothing searched: one reading
    assert [r.kind for r in detect_arrays(W, F, bits, key="k", params=one).regions].count("global") == 1


def test_joint_on_a_small_mesh_keeps_its_global_carrier_detected():
    # 2562 vertices: two local carriers of a quarter of the sphere each take bins of the global
    # carrier, which then reads 0.97 (detected, one bin wrong: not reported as marked). The local
    # carriers are kept (casting's crop carriers were lost when this fell back to the global
    # carrier alone); the fallback runs only when the global carrier is not detected at all.
    m = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    V = V * (1 + 0.05 * np.sin(5 * V[:, :1]) * np.cos(3 * V[:, 1:2]))
    bits = np.random.default_rng(0).integers(0, 2, 64)
    W, report = embed_arrays(V, F, bits, params=Params(method="joint"))
    assert report.n_marked_regions >= 1
    det = detect_arrays(W, F, bits, params=Params(method="joint"))
    assert det.detected
    glob = [r for r in det.regions if r.kind == "global"]   # synchronised, then as measured
    assert [r.partition for r in glob] in ([0], [0, 1])      # one where the search stayed put
    assert max(r.correlation for r in glob if r.detected) >= 0.9
