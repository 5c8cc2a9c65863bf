"""The README's quick start runs as pasted, from an empty directory, and its evidence report renders
(issue 14).

The quick start's bash block (``meshmark demo`` first, then the same commands on the demo's
unmarked mesh, as a user would on their own file) and its Python block run in a temporary
directory, exactly as the README prints them. Then headless Chromium opens the evidence reports:
the 3D view draws something (pixel variance), two camera angles give different pictures, and the
page says the verdict and the false-positive probability that ``meshmark detect`` printed.

Chromium (Debian's ``chromium``) is installed by ``.ci/run``, which sets MESHMARK_REQUIRE_BROWSER=1
so that a missing browser fails there instead of skipping.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _block(language: str) -> str:
    """The first ```language block of the README's "Quick start" section."""
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.search(rf"```{language}\n(.*?)```", section, re.S).group(1)


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    work = tmp_path_factory.mktemp("quickstart")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    run = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", _block("bash")], cwd=work, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    py = subprocess.run([sys.executable, "-c", _block("python")], cwd=work, env=env,
                        capture_output=True, text=True, timeout=300)
    assert py.returncode == 0, py.stderr[-2000:]
    return work, run.stdout, py.stdout


def test_the_demo_finds_the_mark_after_every_attack(quickstart):
    work, out, _ = quickstart
    rows = re.findall(r"^(none|rst|noise|smoothing|simplification|cut) +\d+ +(FOUND|not found) ",
                      out, re.M)
    assert [a for a, _ in rows] == ["none", "rst", "noise", "smoothing", "simplification", "cut"]
    assert all(v == "FOUND" for _, v in rows), rows
    for name in ("original", "marked", "rst", "noise", "smoothing", "simplification", "cut"):
        assert (work / "meshmark-demo" / f"{name}.ply").stat().st_size > 0
    assert (work / "meshmark-demo" / "report.html").stat().st_size > 0


def test_the_quick_start_detects_its_own_marks(quickstart):
    work, out, py = quickstart
    assert out.count("DETECTED") == 2          # the marked mesh, and its 30 % cut
    assert "exit 0" in out
    n_regions, read_back, detected = py.split()     # the Python block's two print lines
    assert int(n_regions) >= 2 and read_back == "True" and detected == "True"
    for name in ("marked.ply", "attacked.ply", "cut.ply", "paper.ply", "regions.ply",
                 "report.json", "evidence.html"):
        assert (work / name).stat().st_size > 0, name


# --- the evidence report in a real browser -----------------------------------------------------

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if BROWSER is None:
        if os.environ.get("MESHMARK_REQUIRE_BROWSER"):
            pytest.fail("MESHMARK_REQUIRE_BROWSER is set but no chromium is installed")
        pytest.skip("no chromium: install Debian's chromium to run the report's browser test")
    profile = tmp_path_factory.mktemp("chromium-profile")

    def run(url: str, *args: str) -> subprocess.CompletedProcess:
        cmd = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", f"--user-data-dir={profile}", *args, url]
        return subprocess.run(cmd, capture_output=True, timeout=120)

    return run


def _screenshot(browser, html: Path, fragment: str, out: Path) -> np.ndarray:
    browser(f"{html.as_uri()}#{fragment}", "--window-size=640,480", f"--screenshot={out}")
    return np.asarray(Image.open(io.BytesIO(out.read_bytes())).convert("RGB"), dtype=np.float64)


@pytest.mark.parametrize("report", ["evidence.html", "meshmark-demo/report.html"])
def test_the_report_draws_the_mesh_and_turns_it(quickstart, browser, tmp_path, report):
    work = quickstart[0]
    html = work / report
    a = _screenshot(browser, html, "yaw=0&pitch=0&only", tmp_path / "a.png")
    b = _screenshot(browser, html, "yaw=120&pitch=35&only", tmp_path / "b.png")
    assert a.shape[0] >= 400 and a.shape[1] >= 600
    # not blank: a white page has no variance; the mesh covers a good part of the canvas
    assert a.std() > 20 and (a.min(axis=2) < 200).mean() > 0.1
    assert b.std() > 20
    # another camera angle, another picture
    assert np.abs(a - b).mean() > 5


def test_the_report_states_the_verdict_and_the_false_positive_probability(quickstart, browser):
    work, out, _ = quickstart
    # `meshmark detect cut.ply ... --report evidence.html` printed its verdict line
    line = [ln for ln in out.splitlines() if ln.startswith("DETECTED")][-1]
    fpp = line.rsplit("false-positive probability ", 1)[1].strip()
    dom = browser((work / "evidence.html").as_uri(), "--dump-dom").stdout.decode()
    assert "Mark found." in dom
    assert re.search(r'data-renderer="(webgl|2d)"', dom)
    assert re.search(rf"whole-mesh false-positive probability</dt><dd>{re.escape(fpp)}<", dom), fpp
    assert "my secret" not in dom                       # the key never enters the page


def test_the_report_prints_to_pdf_with_verdict_table_and_renders(quickstart, browser, tmp_path):
    pdftotext = shutil.which("pdftotext")
    if pdftotext is None:
        if os.environ.get("MESHMARK_REQUIRE_BROWSER"):
            pytest.fail("MESHMARK_REQUIRE_BROWSER is set but pdftotext (poppler-utils) is missing")
        pytest.skip("no pdftotext: install Debian's poppler-utils to check the printed report")
    pdf = tmp_path / "report.pdf"
    browser((quickstart[0] / "evidence.html").as_uri(), "--no-pdf-header-footer",
            f"--print-to-pdf={pdf}")
    text = " ".join(subprocess.run([pdftotext, str(pdf), "-"], capture_output=True, text=True,
                                   check=True).stdout.split())
    for needle in ("Mark found.", "Carriers read", "whole-mesh false-positive probability",
                   "front", "side", "top", "back"):
        assert needle in text, needle
    images = subprocess.run(["pdfimages", "-list", str(pdf)], capture_output=True, text=True)
    if images.returncode == 0:                      # pdfimages comes with pdftotext
        assert len(images.stdout.splitlines()) - 2 >= 4   # the four renders


def test_the_catalogue_section_runs_as_pasted_and_traces_bob(quickstart):
    work = quickstart[0]
    section = README.split("## Catalogue", 1)[1].split("\n## ", 1)[0]
    script = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    run = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", script], cwd=work, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "IDENTIFIED: 'bob'" in run.stdout and "exit 0" in run.stdout
    for who in ("alice", "bob", "carol"):
        assert re.search(rf"^\s+\d+\s+original\.ply\s+{who}\s+[0-9a-f]{{16}}", run.stdout, re.M), who
    assert sorted(p.name for p in (work / "shop").glob("*.ply")) == ["original-dave.ply",
                                                                      "original-erin.ply"]
