"""Whole-process time and peak memory of ``meshmark embed`` and ``detect``, from 13k to 2M vertices.

    python benchmarks/bench_scale.py [--sizes bunny,dragon,igea,igea4x] [--repeat 3]
                                     [--eigsh-max 200000] [--method joint] [--timeout 1800]

For each mesh — bunny_12942v (13k), dragon (50k), igea (134k) from ../shared/meshes and
``igea4x``, igea twice midpoint-subdivided here (2.1M vertices) — runs as separate processes, as a
user would: ``meshmark embed`` (a random 64-bit payload and a key), ``meshmark detect`` on the
marked file, and ``meshmark detect`` on the marked file after 0.1 % uniform noise; and beside them
one plain process that loads the mesh, builds the cotan stiffness and mass and solves
``scipy.sparse.linalg.eigsh(k=100)`` in shift-invert mode (SuperLU, scipy's default) — the cost of
one spectral analysis, the unit the issue compares against (not run above ``--eigsh-max``
vertices). Printed: the median wall time over ``--repeat`` runs (after one warm-up run, so that
numba's kernel cache is loaded, not compiled), the peak RSS of the process (``wait4``), the ratio
to the eigsh process, whether embed reported every carrier read back with 0 wrong bins, and whether
detect found the mark, unattacked and after noise. A process still running after ``--timeout``
seconds is killed and reported so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"

EIGSH = """
import sys, numpy as np, scipy.sparse as sp
from scipy.sparse.linalg import eigsh
from meshmark.mesh import load_mesh
from meshmark.spectral import cotan_stiffness, lumped_mass
m = load_mesh(sys.argv[1])
Q = cotan_stiffness(m.vertices, m.faces); D = lumped_mass(m.vertices, m.faces).tocsc()
d = D.diagonal(); D = sp.diags(np.maximum(d, 1e-12 * d.sum() / d.size), format="csc")
eigsh((-Q).tocsc(), k=100, M=D, sigma=-0.05 / d.sum(), which="LM")
"""


TIMEOUT = [1800.0]


def timed(cmd: list[str]) -> tuple[float, float, int, str]:
    """Wall seconds, peak RSS (MB), exit code (-9: killed at the timeout) and stdout of one
    process."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    timer = threading.Timer(TIMEOUT[0], proc.kill)
    timer.start()
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    return time.perf_counter() - t, usage.ru_maxrss / 1024.0, proc.returncode, out


def median_run(cmd: list[str], repeat: int):
    runs = [timed(cmd) for _ in range(repeat)]
    times = sorted(r[0] for r in runs)
    return times[len(times) // 2], max(r[1] for r in runs), runs[-1][2], runs[-1][3]


def make_mesh(name: str, work: Path) -> Path:
    if name != "igea4x":
        return SHARED / f"{name}.ply"
    from meshmark.attacks import subdivide
    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh

    path = work / "igea4x.ply"
    mesh = load_mesh(SHARED / "igea.ply")
    save_mesh(mesh_from_arrays(*subdivide(*subdivide(mesh.vertices, mesh.faces))), path)
    return path


def noisy_copy(src: Path, dst: Path, seed: int) -> None:
    from meshmark.attacks import noise
    from meshmark.mesh import load_mesh, save_mesh

    mesh = load_mesh(src)
    V, _ = noise(mesh.vertices, mesh.faces, 0.1, seed=seed)
    save_mesh(mesh.with_vertices(V), dst)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="bunny_12942v,dragon,igea,igea4x")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--eigsh-max", type=int, default=200_000)
    ap.add_argument("--method", default="joint")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per process")
    args = ap.parse_args()
    TIMEOUT[0] = args.timeout
    exe = [sys.executable, "-m", "meshmark.cli"]
    payload = "".join(f"{b:x}" for b in np.random.default_rng(1).integers(0, 16, 16))
    key = "bench-scale"
    print(f"method {args.method}; median of {args.repeat} whole processes after a warm-up; "
          f"peak RSS per process\n")
    print(f"{'mesh':14} {'V':>9} {'eigsh(k=100)':>14} {'embed':>16} {'detect':>16} "
          f"{'detect noisy':>16} {'embed/eigsh':>11} {'read back':>9} {'detected':>8} "
          f"{'after 0.1 % noise':>17}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in args.sizes.split(","):
            src = make_mesh(name, work)
            from meshmark.mesh import load_mesh

            n = load_mesh(src).vertices.shape[0]
            out = work / f"{name}_marked.ply"
            noisy = work / f"{name}_noisy.ply"
            embed = exe + ["embed", str(src), str(out), "--payload", payload, "--key", key,
                           "--method", args.method, "--quiet",
                           "--report", str(work / "report.json")]
            detect = exe + ["detect", str(out), "--payload", payload, "--key", key, "--method",
                            args.method, "--quiet", "--json"]
            rep = 1 if n > 1_000_000 else args.repeat
            if n <= 1_000_000:
                timed(embed)  # warm-up: numba's cache (the large mesh runs once, after the others)
            t_e, m_e, rc_e, _ = median_run(embed, rep)
            if rc_e != 0:
                what = f"killed after {t_e:.0f} s" if rc_e == -9 else f"exited {rc_e}"
                print(f"{name:14} {n:>9} embed {what} (peak RSS {m_e:.0f} MB)", flush=True)
                continue
            report = json.loads((work / "report.json").read_text())
            regions = report.get("regions", [])
            clean = bool(regions) and all(r.get("errors", 1) == 0 for r in regions)
            t_d, m_d, rc_d, det = median_run(detect, rep)
            noisy_copy(out, noisy, seed=3)
            t_n, m_n, rc_n, _ = median_run(
                [a if a != str(out) else str(noisy) for a in detect], rep)
            if n <= args.eigsh_max:
                t_s, m_s, _, _ = median_run([sys.executable, "-c", EIGSH, str(src)], rep)
                eig = f"{t_s:6.1f} s {m_s:5.0f} MB"
                ratio = f"{t_e / t_s:11.2f}"
            else:
                eig, ratio = f"{'not run':>14}", f"{'-':>11}"
            print(f"{name:14} {n:>9} {eig} {t_e:6.1f} s {m_e:5.0f} MB {t_d:6.1f} s {m_d:5.0f} MB "
                  f"{t_n:6.1f} s {m_n:5.0f} MB {ratio} {'yes' if clean else 'NO':>9} "
                  f"{'yes' if rc_d == 0 else 'NO':>8} {'yes' if rc_n == 0 else 'NO':>17}",
                  flush=True)


if __name__ == "__main__":
    main()
