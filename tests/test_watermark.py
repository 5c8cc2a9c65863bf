"""Embed / extract / detect: round trips on real meshes, keys, false positives, distortion, bad input."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from shapes import bumpy

from meshmark import attacks
from meshmark.errors import MeshmarkError
from meshmark.mesh import load_mesh, save_mesh
from meshmark.metrics import surface_distances
from meshmark.params import Params
from meshmark.payload import parse_hex, unscramble
from meshmark.statistics import correlation, threshold
from meshmark.watermark import (
    detect_arrays,
    detect_from,
    embed,
    embed_arrays,
    extract,
    extract_arrays,
)

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
PAPER = ["bunny_12942v", "elephant_12471v", "spot_9511v"]
PAYLOAD = parse_hex("9f3a5c7e12b4d608")
needs_meshes = pytest.mark.skipif(not MESHES.is_dir(), reason="../shared/meshes not present")


@pytest.fixture(scope="module")
def marked():
    """Each paper mesh marked with both methods (computed once: embedding is the slow part)."""
    out = {}
    for name in PAPER:
        mesh = load_mesh(MESHES / f"{name}.ply")
        for method in ("salient", "global"):
            params = Params(method=method)
            out[name, method] = (mesh, *embed(mesh, PAYLOAD, params=params), params)
    return out


@needs_meshes
@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("method", ["salient", "global"])
def test_round_trip_reads_every_bit_in_every_region(marked, name, method, tmp_path):
    mesh, marked_mesh, report, params = marked[name, method]
    assert report.all_bits_read_back
    assert report.n_marked_regions == report.n_regions >= (5 if method == "salient" else 1)
    # Written to disk and read back: only positions changed.
    path = tmp_path / f"{name}.ply"
    save_mesh(marked_mesh, path)
    again = load_mesh(path)
    assert again.vertices.shape == mesh.vertices.shape
    np.testing.assert_array_equal(again.faces, mesh.faces)
    assert not np.array_equal(again.vertices, mesh.vertices)
    det = detect_from(extract(again, params=params), PAYLOAD, params)
    primary = [r for r in det.regions if r.partition == 0]
    assert len(primary) == report.n_regions
    assert all(r.correlation == pytest.approx(1.0) and r.detected for r in primary)
    assert det.detected and det.n_detected_regions == report.n_regions
    assert det.consensus == "9f3a5c7e12b4d608"


@needs_meshes
@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("method", ["salient", "global"])
def test_rotation_translation_scale_keep_every_bit(marked, name, method):
    _, marked_mesh, report, params = marked[name, method]
    V, F = attacks.similarity(marked_mesh.vertices, marked_mesh.faces, seed=7)
    det = detect_from(extract_arrays(V, F, params=params), PAYLOAD, params)
    primary = [r for r in det.regions if r.partition == 0]
    assert len(primary) == report.n_regions
    assert min(r.correlation for r in primary) == pytest.approx(1.0)


@needs_meshes
@pytest.mark.parametrize("name", PAPER)
def test_distortion_stays_below_the_papers(marked, name):
    # The paper's Bunny: HD ≈ 0.3 % of the bounding-box diagonal. Ours must stay at or below it.
    for method in ("salient", "global"):
        mesh, marked_mesh, report, _ = marked[name, method]
        d = surface_distances(mesh.vertices, mesh.faces, marked_mesh.vertices, mesh.faces,
                              n_samples=50_000)
        assert d.hausdorff_relative <= 0.003
        assert report.max_displacement / report.bbox_diagonal <= 0.003


@needs_meshes
def test_wrong_keys_read_like_chance(marked):
    """Extraction with a key is the key-less bin reading, un-permuted and un-masked; 1000 wrong keys
    must all stay below the detection threshold."""
    mesh, _, _, params = marked["bunny_12942v", "salient"]
    keyed, _ = embed_arrays(mesh.vertices, mesh.faces, PAYLOAD, key="owner-secret", params=params)
    right = detect_from(extract_arrays(keyed, mesh.faces, key="owner-secret", params=params),
                        PAYLOAD, params)
    assert right.detected and right.max_correlation == pytest.approx(1.0)
    plain = extract_arrays(keyed, mesh.faces, params=params)  # bins in bin order
    tau = threshold(int(PAYLOAD.sum()), 64 - int(PAYLOAD.sum()), len(plain.regions))
    worst = 0.0
    for i in range(1000):
        key = f"guess-{i}"
        for region in plain.regions:
            bits = unscramble(region.bits, key)
            worst = max(worst, abs(correlation(PAYLOAD, bits)))
    assert worst < tau
    # The keyed extraction path agrees with un-scrambling the plain one.
    via_key = extract_arrays(keyed, mesh.faces, key="guess-0", params=params)
    for a, b in zip(via_key.regions, plain.regions, strict=True):
        read = ~a.erased
        np.testing.assert_array_equal(a.bits[read], unscramble(b.bits, "guess-0")[read])


@needs_meshes
@pytest.mark.parametrize("name", PAPER)
def test_unmarked_meshes_are_not_detected(name):
    mesh = load_mesh(MESHES / f"{name}.ply")
    rng = np.random.default_rng(3)
    for method in ("salient", "global", "joint"):
        params = Params(method=method)
        ext = extract(mesh, params=params)
        fpp = []
        for _ in range(200):
            payload = rng.integers(0, 2, 64)
            if payload.min() == payload.max():
                continue
            det = detect_from(ext, payload, params)
            assert not det.detected
            fpp.append(det.false_positive_probability)
        # calibrated, not merely under the line: for payloads the mesh never carried the
        # whole-mesh false-positive probability is a (conservative) p-value, so values below 5 %
        # come at most about 5 % of the time (the bound allows 6 standard deviations)
        fpp = np.asarray(fpp)
        assert np.mean(fpp < 0.05) <= 0.15, (method, np.sort(fpp)[:10])
        assert np.ptp(fpp) > 0.1  # it does depend on the payload


def _bumpy_sphere(n_bumps=6, subdivisions=5, seed=0):
    """A sphere with Gaussian bumps of unequal heights and widths and a little vertex jitter: an
    exactly symmetric mesh has rings of equal norms that sit on bin edges, which no real scan has."""
    rng = np.random.default_rng(seed)
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    V = np.asarray(s.vertices, dtype=np.float64)
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    dirs = dirs + rng.normal(0, 0.1, dirs.shape)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    heights, widths = rng.uniform(0.25, 0.45, n_bumps), rng.uniform(0.2, 0.3, n_bumps)
    r = 1.0 + sum(h * np.exp(-np.sum((V - d) ** 2, axis=1) / (2 * w**2))
                  for d, h, w in zip(dirs[:n_bumps], heights, widths, strict=True))
    V = V * r[:, None] + rng.normal(0, 1e-3, V.shape)
    return V, np.asarray(s.faces, dtype=np.int64)


def test_bumpy_sphere_round_trip_with_a_key():
    V, F = _bumpy_sphere()
    params = Params(method="salient")
    V1, report = embed_arrays(V, F, PAYLOAD, key="k", params=params)
    assert report.n_regions == 6 and report.all_bits_read_back
    assert np.abs(V1 - V).max() < 0.01 * np.linalg.norm(V.max(0) - V.min(0))
    det = detect_from(extract_arrays(V1, F, key="k", params=params), PAYLOAD, params)
    assert det.n_detected_regions == 6
    assert all(r.detected for r in det.regions if r.partition == 0)
    # Vertex permutation of the marked mesh does not matter (no vertex order is used).
    V2, F2 = attacks.reorder(V1, F, seed=1)
    det2 = detect_from(extract_arrays(V2, F2, key="k", params=params), PAYLOAD, params)
    assert det2.n_detected_regions == 6


def test_unmarked_region_bits_are_not_all_equal_to_the_payload():
    V, F = _bumpy_sphere()
    ext = extract_arrays(V, F, params=Params(method="salient"))
    det = detect_from(ext, PAYLOAD, Params(method="salient"))
    assert not det.detected
    assert det.false_positive_probability > 1e-6


def test_bad_input_is_a_clear_error():
    V, F = _bumpy_sphere(subdivisions=2)
    with pytest.raises(MeshmarkError, match="too small"):
        embed_arrays(V, F, PAYLOAD)
    with pytest.raises(MeshmarkError, match="64 bits"):
        embed_arrays(V, F, PAYLOAD[:10])
    with pytest.raises(MeshmarkError, match="all bits equal"):
        embed_arrays(V, F, np.zeros(64, int))
    with pytest.raises(MeshmarkError):
        Params(strength=0.6)
    with pytest.raises(MeshmarkError):
        Params(method="nope")


def test_package_exports_the_main_api():
    import meshmark

    assert meshmark.embed is embed and meshmark.Params is Params
    with pytest.raises(AttributeError):
        meshmark.no_such_thing  # noqa: B018


@pytest.mark.parametrize("centre", ["anchor", "seed"])
def test_other_region_centres_round_trip(centre):
    V, F = _bumpy_sphere(seed=2)
    params = Params(method="salient", centre=centre)
    V1, report = embed_arrays(V, F, PAYLOAD, params=params)
    assert report.all_bits_read_back
    det = detect_from(extract_arrays(V1, F, params=params), PAYLOAD, params)
    assert all(r.correlation == pytest.approx(1.0) for r in det.regions if r.partition == 0)


def test_the_api_takes_and_gives_trimesh_and_arrays():
    import trimesh
    from shapes import bumpy

    from meshmark.watermark import detect, embed

    V, F = bumpy(sub=3)
    params = Params(method="global", n_bits=32)
    tm = trimesh.Trimesh(V, F, process=False)
    marked, _ = embed(tm, np.arange(32) % 2, key="t", params=params)
    assert isinstance(marked, trimesh.Trimesh) and np.array_equal(marked.faces, F)
    assert not np.array_equal(marked.vertices, V) and np.array_equal(tm.vertices, V)  # a copy
    assert detect(marked, np.arange(32) % 2, key="t", params=params).detected
    W, F2 = embed((V, F), np.arange(32) % 2, key="t", params=params)[0]
    assert np.allclose(W, marked.vertices) and np.array_equal(F2, F)
    with pytest.raises(MeshmarkError, match="expected a Mesh"):
        embed("bunny.ply", np.arange(32) % 2, params=params)


@pytest.mark.parametrize("method", ["joint", "global"])
def test_the_distortion_bound_holds_on_the_surface_and_is_reported(method):
    """``max_distortion``: no vertex moves further than the bound × the diagonal, so Metro's
    Hausdorff distance stays under it too; the mark is still found; unbounded, the same payload
    moves vertices further (the bound did act)."""
    from shapes import bumpy

    V, F = bumpy(4, seed=12)
    bits = np.random.default_rng(12).integers(0, 2, 64)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    free, _ = embed_arrays(V, F, bits, key="b", params=Params(method=method, max_distortion=None))
    free_move = np.linalg.norm(free - V, axis=1).max() / diag
    bound = 0.7 * free_move
    params = Params(method=method, max_distortion=bound)
    W, report = embed_arrays(V, F, bits, key="b", params=params)
    assert np.linalg.norm(W - V, axis=1).max() <= bound * diag
    assert surface_distances(V, F, W, F, n_samples=50_000).hausdorff_relative <= bound
    assert report.max_distortion == bound and report.to_dict()["max_distortion"] == bound
    assert detect_from(extract_arrays(W, F, key="b", params=params), bits, params).detected


@pytest.mark.parametrize("method", ["global"])
def test_moves_along_the_surface_cost_less_surface_distance_for_the_same_mark(method):
    """``tangent_cost`` < 1 turns the moves along the surface: at the same strength the mark is
    still found and reads every bit, while the surface (Metro's RMS) moves less than with Cho's
    radial moves — the vertex norms change as much, the shape less. (Method "joint" with it:
    the fuze test below and tests/test_embedding.py; docs/RD.md measures it on shared meshes.)"""
    from shapes import bumpy

    V, F = bumpy(4, seed=12)
    bits = np.random.default_rng(12).integers(0, 2, 64)
    rms = {}
    for tau in (1.0, 0.1):
        params = Params(method=method, tangent_cost=tau)
        W, report = embed_arrays(V, F, bits, key="t", params=params)
        assert all(r.errors == 0 for r in report.regions if r.marked)
        assert detect_from(extract_arrays(W, F, key="t", params=params), bits, params).detected
        rms[tau] = surface_distances(V, F, W, F, n_samples=50_000).rms
    assert rms[0.1] < 0.8 * rms[1.0], rms


ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


@pytest.mark.skipif(not (ASSETS / "fuze.obj").is_file(), reason="../shared/assets not present")
def test_a_coarse_mesh_is_marked_with_sliding_moves_or_else_radially(monkeypatch):
    """fuze.obj (502 vertices, the global carrier alone): the global carrier's moves slide at
    τ = 0.1 and the mark is found. Where sliding marks nothing, the embedder moves radially and
    the report says so — forced here by an embedding that fails whenever the moves slide."""
    import meshmark.joint as joint

    mesh = load_mesh(ASSETS / "fuze.obj")
    V, F = mesh.vertices, mesh.faces
    bits = np.random.default_rng(0).integers(0, 2, 64)
    W, report = embed_arrays(V, F, bits, key="distortion", params=Params(tangent_cost=0.1))
    assert report.tangent_cost == 0.1 and report.n_marked_regions >= 1
    assert detect_from(extract_arrays(W, F, key="distortion"), bits, Params()).detected
    real = joint.embed_local

    def no_slides(V0, F, *args, tangent_cost=1.0, **kw):
        res = real(V0, F, *args, tangent_cost=tangent_cost, **kw)
        return res if tangent_cost == 1.0 else res.__class__(
            V=np.array(V0, dtype=float), specs=(), dropped=len(res.specs), steps=res.steps,
            geom=res.geom)

    monkeypatch.setattr(joint, "embed_local", no_slides)
    W, report = embed_arrays(V, F, bits, key="distortion", params=Params(tangent_cost=0.1))
    assert report.tangent_cost == 1.0 and report.n_marked_regions >= 1
    assert detect_from(extract_arrays(W, F, key="distortion"), bits, Params()).detected


def test_a_bound_no_mark_fits_in_is_refused_saying_so():
    from shapes import bumpy

    V, F = bumpy(4, seed=12)
    with pytest.raises(MeshmarkError, match="distortion bound of 0.001 %"):
        embed_arrays(V, F, np.random.default_rng(1).integers(0, 2, 64), key="b",
                     params=Params(max_distortion=1e-5))


SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


# a CAD model, a genus-9 casting, and a 1.8k-vertex scan whose guard-band moves alone exceed the
# budget (0.0165 % at α 0.016, measured): every shared mesh is in bench_distortion.py and RD.md
@pytest.mark.parametrize("name, fits", [("fandisk", True), ("casting", True), ("bunny_npm", False)])
def test_the_rms_budget_is_never_exceeded(name, fits):
    """``max_rms`` (``embed --max-rms``) on real meshes: the reached RMS surface distance is within
    the budget as the embedder measures it, within sampling error (2 %) measured independently
    with other samples, and the mark is found; the strength went down to get there. Where no
    strength fits, one line says so and nothing is returned."""
    mesh = load_mesh(SHARED / f"{name}.ply")
    V, F = mesh.vertices, mesh.faces
    bits = np.random.default_rng(3).integers(0, 2, 64)
    budget = 0.00015   # 0.015 % of the diagonal (issue 12's level), ~60 % of the default's RMS
    params = Params(max_rms=budget)
    if not fits:
        with pytest.raises(MeshmarkError, match=r"does not fit the RMS budget of 0\.015 %") as info:
            embed_arrays(V, F, bits, key="rms", params=params)
        assert "\n" not in str(info.value)
        return
    W, report = embed_arrays(V, F, bits, key="rms", params=params)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    assert report.rms_distance <= budget * report.bbox_diagonal
    again = surface_distances(V, F, W, F, n_samples=200_000, seed=7).rms
    assert again <= 1.02 * budget * diag
    assert report.strength < Params().strength
    assert detect_from(extract_arrays(W, F, key="rms", params=params), bits, params).detected


def test_the_default_embedding_reports_its_rms_within_the_default_budget():
    """The default method has an RMS budget (0.06 % of the diagonal): its report gives the RMS it
    reached (first order), which Metro's sampling confirms within its error; ``max_rms=None``
    writes the same positions (the budget did not bind) and reports no RMS; Cho's ``global``
    has no budget."""
    from meshmark.mesh import surface_diagonal

    V, F = bumpy(4, seed=21)
    bits = np.random.default_rng(8).integers(0, 2, 64)
    W, report = embed_arrays(V, F, bits, key="budget")
    assert report.max_rms == Params().rms_budget[0] == 0.0006
    assert 0 < report.rms_distance <= report.max_rms * surface_diagonal(V, F)
    metro = surface_distances(V, F, W, F, n_samples=200_000, seed=4).rms
    assert report.rms_distance == pytest.approx(metro, rel=0.05)
    W2, report2 = embed_arrays(V, F, bits, key="budget", params=Params(max_rms=None))
    np.testing.assert_array_equal(W, W2)
    assert report2.rms_distance is None and report2.max_rms is None
    assert Params(method="global").rms_budget[0] is None


def test_the_default_budget_is_a_target_and_a_given_one_a_condition(monkeypatch):
    """Where lowering the strength cannot bring the RMS within the budget (forced here: every
    attempt measures over it), the default budget keeps the mark at the strength asked for and
    the report gives its RMS over the budget; the same budget given by the user refuses, one
    line, after trying lower strengths."""
    import meshmark.metrics as metrics

    V, F = bumpy(4, seed=2)
    bits = np.random.default_rng(9).integers(0, 2, 64)
    plain, _ = embed_arrays(V, F, bits, key="t", params=Params(max_rms=None))
    monkeypatch.setattr(metrics, "moved_surface_rms", lambda V0, W, F: 1.0)   # over any budget
    W, report = embed_arrays(V, F, bits, key="t")
    np.testing.assert_array_equal(W, plain)                 # the first attempt's, full strength
    assert report.strength == Params().strength and report.rms_distance == 1.0
    with pytest.raises(MeshmarkError, match=r"does not fit the RMS budget of 0\.06 %") as info:
        embed_arrays(V, F, bits, key="t", params=Params(max_rms=0.0006))
    assert "\n" not in str(info.value) and "strength" in str(info.value)


def test_key_free_readings_decide_as_the_detector_does():
    """read_carriers + decide_readings (one reading for any number of keys): the true key decides
    exactly as detect_arrays does; a wrong key does not detect."""
    from shapes import bumpy

    from meshmark.watermark import decide_readings, detect_arrays, read_carriers

    V, F = bumpy(4, seed=31)
    bits = np.random.default_rng(31).integers(0, 2, 64)
    W, _ = embed_arrays(V, F, bits, key="right")
    found = read_carriers(W, F)
    mine = decide_readings(found, "right", bits)
    theirs = detect_arrays(W, F, bits, key="right")
    assert mine.detected and theirs.detected
    assert mine.max_correlation == pytest.approx(theirs.max_correlation)
    assert mine.n_regions == theirs.n_regions
    assert not decide_readings(found, "wrong", bits).detected


def _grid_store(V, fraction):
    """Positions rounded to a grid of ``fraction`` × the diagonal: a file's coarse coordinates."""
    step = fraction * np.linalg.norm(V.max(0) - V.min(0))
    return lambda W: np.round(W / step) * step


def test_the_mark_is_verified_on_the_positions_the_file_holds():
    # float32 coordinates far from the origin keep ~1e-3 of the shape: the embedder verifies what
    # the written file holds, returns exactly that, and fails (nothing written) when it holds no
    # readable mark — instead of reporting the float64 positions it computed
    V, F = bumpy(3)
    params = Params(method="global")
    fine = _grid_store(V, 2e-5)
    W, report = embed_arrays(V, F, PAYLOAD, params=params, store=fine)
    assert report.n_marked_regions == 1 and report.all_bits_read_back
    assert np.array_equal(W, fine(W))
    assert detect_arrays(W, F, PAYLOAD, params=params).detected
    for method in ("global", "joint"):
        with pytest.raises(MeshmarkError):
            embed_arrays(V, F, PAYLOAD, params=Params(method=method), store=_grid_store(V, 1e-2))


def test_a_mesh_far_from_the_origin_is_marked_as_at_its_centre():
    # site coordinates: 10⁵ × the mesh's size from the origin. Marked and read about its own
    # centre (the ball kernels' sums of absolute positions lost carriers there: bunny 12 → 9 at
    # 10⁴, 5 at 10⁶, benchmarks/bench_far.py), the moves added to the input's coordinates,
    # centres reported where they lie
    V, F = bumpy(4)
    lo, hi = V.min(0), V.max(0)
    size = np.linalg.norm(hi - lo)
    near = V - 0.5 * (lo + hi)
    far = near + 1e5 * size * np.array([0.8, -0.5, 0.3])
    Wn, rn = embed_arrays(near, F, PAYLOAD, key="k")
    Wf, rf = embed_arrays(far, F, PAYLOAD, key="k")
    assert rf.n_marked_regions == rn.n_marked_regions >= 2
    assert [r.kind for r in rf.regions] == [r.kind for r in rn.regions]
    for a, b in zip(rn.regions, rf.regions, strict=True):
        if a.centre is not None:
            assert np.linalg.norm(np.subtract(b.centre, far[0] - near[0]) - a.centre) < 1e-6 * size
    still = np.all(Wf == far, axis=1)
    assert still.any() and np.array_equal(np.all(Wn == near, axis=1), still)
    det = detect_arrays(Wf, F, PAYLOAD, key="k")
    assert det.detected and det.n_detected_regions == detect_arrays(Wn, F, PAYLOAD,
                                                                     key="k").n_detected_regions
