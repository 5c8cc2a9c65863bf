"""The embed / extract / detect / bench command line: exit codes, JSON contract, files never half-written."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshmark.cli import main
from meshmark.mesh import load_mesh

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
SMALL = MESHES / "bunny_npm.ply"
PAYLOAD = "9f3a5c7e12b4d608"
pytestmark = pytest.mark.skipif(not SMALL.is_file(), reason="../shared/meshes not present")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def marked(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "marked.ply"
    report = out.with_suffix(".json")
    before = _sha(SMALL)
    code = main(["embed", str(SMALL), str(out), "--payload", PAYLOAD, "--key", "k",
                 "--report", str(report), "--quiet"])
    assert code == 0
    assert _sha(SMALL) == before  # the input is never touched
    return out, json.loads(report.read_text())


def test_embed_writes_only_new_positions(marked):
    out, report = marked
    a, b = load_mesh(SMALL), load_mesh(out)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.vertices.shape == b.vertices.shape and not np.array_equal(a.vertices, b.vertices)
    assert report["all_bits_read_back"] and report["payload"] == PAYLOAD
    assert report["max_displacement_relative"] < 0.003
    assert report["tangent_cost"] == 0.1   # the default: the global carrier slides


def test_tangent_cost_is_an_embed_option_the_report_states(tmp_path):
    out, rep = tmp_path / "g.ply", tmp_path / "g.json"
    assert main(["embed", str(SMALL), str(out), "--payload", PAYLOAD, "--method", "global",
                 "--tangent-cost", "0.5", "--report", str(rep), "--quiet"]) == 0
    assert json.loads(rep.read_text())["tangent_cost"] == 0.5
    # the detector needs no setting: the moves' direction is the embedder's business
    assert main(["detect", str(out), "--payload", PAYLOAD, "--method", "global", "--quiet"]) == 0


def test_a_float32_file_far_from_the_origin_holds_the_mark_embed_reports(tmp_path):
    # float32 at 10⁴ × the mesh's size from the origin keeps ~1e-3 of its size, as much as the
    # mark moves vertices: verified on the float64 positions, the embedding exited 0 saying every
    # bit read back and the written file was not detected (correlation −0.17). It is verified on
    # what the file holds now: exit 0 means the written file carries a detectable mark.
    import trimesh
    from shapes import bumpy

    V, F = bumpy(3)
    src, out = tmp_path / "far.ply", tmp_path / "far-marked.ply"
    trimesh.Trimesh(V + 1e4 * np.linalg.norm(V.max(0) - V.min(0)), F, process=False).export(src)
    assert b"property float x" in src.read_bytes()[:300]
    code = main(["embed", str(src), str(out), "--payload", PAYLOAD, "--method", "global",
                 "--quiet"])
    assert code in (0, 2)
    if code == 0:
        assert main(["detect", str(out), "--payload", PAYLOAD, "--method", "global",
                     "--quiet"]) == 0
    else:
        assert not out.exists()


def test_extract_and_detect_json(marked, capsys):
    out, _ = marked
    assert main(["extract", str(out), "--key", "k", "--json", "--quiet"]) == 0
    ext = json.loads(capsys.readouterr().out)
    # One region on this small mesh: bits whose bin is too sparse are erasures (read as 0).
    want = int(PAYLOAD, 16)
    got = int(ext["consensus"], 16)
    assert ext["consensus_erasures"] <= 12
    assert bin(want ^ got).count("1") <= ext["consensus_erasures"]
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "k", "--json", "--quiet"]) == 0
    det = json.loads(capsys.readouterr().out)
    for field in ("detected", "max_correlation", "n_detected_regions", "n_regions", "threshold",
                  "false_positive_probability", "consensus", "regions"):
        assert field in det
    assert det["detected"] is True and det["max_correlation"] == pytest.approx(1.0)
    assert det["false_positive_probability"] < 1e-6
    region = det["regions"][0]
    assert {"id", "seed_vertex", "n_vertices", "bits", "erasures", "correlation"} <= set(region)


def test_detect_says_no_for_another_payload_or_key(marked, capsys):
    out, _ = marked
    assert main(["detect", str(out), "--payload", "0123456789abcdef", "--key", "k", "--quiet"]) == 1
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "other", "--quiet"]) == 1
    assert "not detected" in capsys.readouterr().out


def test_message_payload_round_trip(tmp_path, capsys):
    out = tmp_path / "m.ply"
    assert main(["embed", str(SMALL), str(out), "--message", "(c) ACME", "--method", "global",
                 "--quiet"]) == 0
    assert main(["detect", str(out), "--message", "(c) ACME", "--method", "global", "--quiet"]) == 0


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--payload", "123"], "hex digits"),
        (["--payload", "zz3a5c7e12b4d608"], "not hexadecimal"),
        (["--message", "far too long a message"], "at most 8"),
        (["--payload", PAYLOAD, "--strength", "0.9"], "strength"),
    ],
)
def test_bad_embed_arguments_exit_2_and_write_nothing(tmp_path, capsys, args, needle):
    out = tmp_path / "out.ply"
    assert main(["embed", str(SMALL), str(out), *args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_refuses_to_overwrite_the_input(tmp_path, capsys):
    src = tmp_path / "in.ply"
    src.write_bytes(SMALL.read_bytes())
    before = _sha(src)
    assert main(["embed", str(src), str(src), "--payload", PAYLOAD, "--quiet"]) == 2
    assert "input" in capsys.readouterr().err
    assert _sha(src) == before and sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]


def test_unwritable_output_directory(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (tmp_path / "missing" / "o.ply", blocker / "o.ply"):
        assert main(["embed", str(SMALL), str(out), "--payload", PAYLOAD, "--quiet"]) == 2
        assert "directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize("subdivisions, reason", [
    (2, "too small"),                        # 162 vertices: too few for 64 bits
    (3, "same distance from the centre"),    # 642: enough, but all at one norm — nothing to write
])
def test_a_sphere_is_refused_saying_why(subdivisions, reason, tmp_path, capsys):
    import trimesh

    from meshmark.mesh import mesh_from_arrays, save_mesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    src = tmp_path / "ball.ply"
    save_mesh(mesh_from_arrays(s.vertices, s.faces), src)
    out = tmp_path / "o.ply"
    assert main(["embed", str(src), str(out), "--payload", PAYLOAD, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert reason in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_subprocess_error_is_one_line_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "meshmark.cli", "detect", str(tmp_path / "nope.ply"), "--payload",
         PAYLOAD], capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


RD_REPORT = """# Rate–distortion: robustness at equal distortion

Generated by `python benchmarks/bench_rd.py` (commit abc1234, 2026-12-22, 2 cores).

## Correlation at equal RMS distortion (interpolated)

### RMS = 0.01 % of the diagonal

| mesh | method | noise 0.3 % |
|---|---|---|
| bunny | joint | 0.98 |

## Every point of the sweep

| method | α 0.03 |
"""


def test_rate_distortion_section_takes_the_equal_distortion_tables_only():
    from meshmark.bench import rate_distortion_section

    section = rate_distortion_section(RD_REPORT)
    assert section[0].startswith("## Rate–distortion")
    assert "Generated by `python benchmarks/bench_rd.py` (commit abc1234" in section[2]
    assert "#### RMS = 0.01 % of the diagonal" in section   # one level down
    assert "| bunny | joint | 0.98 |" in section
    assert not any("Every point" in x or "α 0.03" in x for x in section)
    assert rate_distortion_section("# no tables here\n") == []


def test_bench_writes_tables_and_plots(tmp_path):
    from meshmark.bench import run_bench

    # the default and Cho's: every table and plot, at half the time of all four methods; a
    # rate–distortion report beside lends its equal-distortion tables
    (tmp_path / "RD.md").write_text(RD_REPORT)
    results = run_bench([SMALL], tmp_path, quick=True, plots=True, methods=("joint", "global"))
    md = (tmp_path / "RESULTS.md").read_text()
    assert "Table I" in md and "Table II" in md and "Table III" in md
    assert "## Rate–distortion" in md and "| bunny | joint | 0.98 |" in md and "α 0.03" not in md
    saved = json.loads((tmp_path / "results.json").read_text())
    run = saved["meshes"][0]
    assert set(run["methods"]) == {"joint", "global"}
    for entry in run["methods"].values():
        assert entry["table"]["none"]["max_correlation"] == pytest.approx(1.0)
        assert entry["table"]["none"]["detected"]
        assert len(entry["grid"]) >= 10
    assert (tmp_path / "robustness.png").stat().st_size > 1000
    assert results["plots"]


def test_salient_and_regions_commands(tmp_path, capsys):
    assert main(["salient", str(SMALL), "--json"]) == 0
    pts = json.loads(capsys.readouterr().out)["points"]
    assert len(pts) >= 2 and {"index", "position", "adf"} <= set(pts[0])
    out = tmp_path / "regions.ply"
    assert main(["regions", str(SMALL), "--json", "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_unreached_vertices"] == 0
    assert sum(r["n_vertices"] for r in info["regions"]) == info["n_vertices"]
    coloured = load_mesh(out)
    colours = coloured.vertex_attributes["color"]
    assert len(np.unique(colours[:, :3], axis=0)) == info["n_regions"]
    np.testing.assert_array_equal(coloured.faces, load_mesh(SMALL).faces)


def test_embed_local_that_cannot_mark_exits_2_and_writes_nothing(tmp_path):
    # 642 vertices cannot hold 64 bits in any local carrier: one line, exit 2, no file
    import trimesh

    from meshmark.mesh import Mesh, save_mesh

    m = trimesh.creation.icosphere(subdivisions=3)
    src = tmp_path / "tiny.ply"
    save_mesh(Mesh(vertices=np.asarray(m.vertices, float), faces=np.asarray(m.faces)), src)
    out = tmp_path / "out.ply"
    proc = subprocess.run(
        [sys.executable, "-m", "meshmark.cli", "embed", str(src), str(out), "--payload", PAYLOAD,
         "--method", "local", "--quiet"], capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("meshmark: error: ") and proc.stderr.count("\n") == 1
    assert "local carriers" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["tiny.ply"]


def test_embed_and_detect_local_on_a_real_mesh(tmp_path, capsys):
    src = MESHES / "spot_9511v.ply"
    out, rep = tmp_path / "spot_local.ply", tmp_path / "report.json"
    assert main(["embed", str(src), str(out), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--report", str(rep), "--quiet"]) == 0
    report = json.loads(rep.read_text())
    assert report["method"] == "local" and report["all_bits_read_back"]
    assert report["n_marked_regions"] >= 1
    assert all(r["kind"] == "local" and r["errors"] == 0 for r in report["regions"])
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--json", "--quiet"]) == 0
    det = json.loads(capsys.readouterr().out)
    assert det["detected"] and {r["kind"] for r in det["regions"]} == {"local"}
    # rotated, scaled and moved (crops: tests/test_detection.py and benchmarks/bench_crop.py)
    rst = tmp_path / "rst.ply"
    assert main(["attack", str(out), str(rst), "--rst", "--seed", "3", "--quiet"]) == 0
    assert main(["detect", str(rst), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--quiet"]) == 0
    capsys.readouterr()
    # 0.1 % noise keeps it (bench --quick: correlation 0.90 on spot)
    noisy = tmp_path / "noisy.ply"
    assert main(["attack", str(out), str(noisy), "--noise", "0.1", "--seed", "3", "--quiet"]) == 0
    assert main(["detect", str(noisy), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--json", "--quiet"]) == 0
    quick = json.loads(capsys.readouterr().out)
    # nothing there reads like a whole marked carrier, so the radius scan would run; detect skips
    # it once the other carriers decided, --thorough runs it: the same verdict
    assert main(["detect", str(noisy), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--json", "--quiet", "--thorough"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert quick["scan_skipped"] and not full["scan_skipped"]
    assert quick["n_regions"] == sum(not r["scanned"] for r in full["regions"])
    # mirrored, or its faces flipped: the carriers' axes turn over, the extractor reads both signs
    for flag in (["--mirror", "y"], ["--flip-faces"]):
        turned = tmp_path / "turned.ply"
        assert main(["attack", str(out), str(turned), *flag, "--quiet"]) == 0
        assert main(["detect", str(turned), "--payload", PAYLOAD, "--key", "k", "--method",
                     "local", "--quiet"]) == 0
    # the unmarked original is not detected (exit 1)
    assert main(["detect", str(src), "--payload", PAYLOAD, "--key", "k", "--method", "local",
                 "--quiet"]) == 1


@pytest.mark.parametrize("command", ["info", "salient", "regions"])
def test_every_command_accepts_quiet(command, capsys):
    # issue 11: the README says every command takes --quiet
    assert main([command, str(SMALL), "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)


@pytest.mark.parametrize("method", ["joint", "salient", "global", "local"])
def test_zero_area_mesh_is_one_line_without_warnings(method, tmp_path):
    # issue 11: the error was right but numpy RuntimeWarnings came with it
    src = tmp_path / "flat.ply"
    src.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                   "end_header\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n")
    for args in (["embed", str(src), str(tmp_path / "o.ply")], ["detect", str(src)]):
        proc = subprocess.run(
            [sys.executable, "-m", "meshmark.cli", *args, "--payload", PAYLOAD, "--method", method],
            capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2
        assert proc.stderr == "meshmark: error: mesh has zero surface area\n"
    assert not (tmp_path / "o.ply").exists()


def test_detect_on_a_mesh_too_small_to_read_says_so(tmp_path):
    # issue 11: it answered "not detected" (exit 1) from bins too sparse to mean anything
    import trimesh

    src = tmp_path / "tiny.ply"
    trimesh.creation.icosphere(subdivisions=1).export(src)
    for command in (["detect", str(src), "--payload", PAYLOAD], ["extract", str(src)]):
        for method in ("joint", "salient"):
            proc = subprocess.run([sys.executable, "-m", "meshmark.cli", *command, "--method",
                                   method], capture_output=True, text=True, timeout=120)
            assert proc.returncode == 2
            assert proc.stderr.startswith("meshmark: error: mesh too small to read")
            assert proc.stderr.count("\n") == 1


def test_detect_writes_an_evidence_report(marked, tmp_path, capsys):
    out, _ = marked
    page = tmp_path / "evidence.html"
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "k", "--quiet",
                 "--report", str(page)]) == 0
    text = page.read_text(encoding="utf-8")
    assert "Mark found." in text and _sha(out) in text and '"k"' not in text
    assert list(tmp_path.iterdir()) == [page]                 # no temporary file left behind
    # a wrong payload: the page says so, and detect still exits 1
    assert main(["detect", str(out), "--payload", "0123456789abcdef", "--key", "k", "--quiet",
                 "--report", str(page)]) == 1
    assert "Mark not found." in page.read_text(encoding="utf-8")


@pytest.mark.parametrize("where", ["directory", "missing-dir", "input"])
def test_bad_report_paths_exit_2_before_any_work(marked, tmp_path, capsys, where):
    out, _ = marked
    before = _sha(out)
    target = {"directory": tmp_path, "missing-dir": tmp_path / "no" / "r.html", "input": out}[where]
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "k", "--quiet",
                 "--report", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("meshmark: error: ") and err.count("\n") == 1
    assert _sha(out) == before and not (tmp_path / "no").exists()


def test_a_failing_report_write_leaves_no_file(marked, tmp_path, capsys, monkeypatch):
    import os

    out, _ = marked
    page = tmp_path / "evidence.html"
    page.write_text("old report")

    def fail(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    assert main(["detect", str(out), "--payload", PAYLOAD, "--key", "k", "--quiet",
                 "--report", str(page)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert page.read_text() == "old report" and list(tmp_path.iterdir()) == [page]


def test_demo_refuses_an_output_that_is_a_file(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("mine")
    assert main(["demo", "--out", str(target), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("meshmark: error: ")
    assert target.read_text() == "mine"


def test_detect_says_when_the_margin_test_found_what_no_correlation_reached():
    # the headline quotes eq. 15's threshold; a mark found below it must say what found it
    from meshmark.cli.marking import _by_margins
    from meshmark.detection import Detection

    def det(found, corr):
        return Detection(detected=found, max_correlation=corr, n_detected_regions=int(found),
                         n_regions=40, threshold=0.66, false_positive_probability=1e-8,
                         consensus="0" * 16, regions=())

    assert "margin test" in _by_margins(det(True, 0.61))
    assert _by_margins(det(True, 0.8)) == "" and _by_margins(det(False, 0.61)) == ""


@pytest.mark.parametrize("command", ["detect", "extract"])
def test_no_radius_scan_turns_the_scan_off_and_nothing_else(command):
    from meshmark.cli import build_parser
    from meshmark.cli.common import _params

    extra = ["--payload", "9f3a5c7e12b4d608"] if command == "detect" else []
    parser = build_parser()
    on = _params(parser.parse_args([command, "x.ply", *extra]))
    off = _params(parser.parse_args([command, "x.ply", *extra, "--no-radius-scan"]))
    assert on.radius_scan and not off.radius_scan
    assert off.replace(radius_scan=True) == on
