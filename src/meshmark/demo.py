"""``meshmark demo``: the whole story on a mesh made in code, needing no file (issue 14).

A procedural shape — an icosphere (10 242 vertices) pushed out by twenty Gaussian bumps of random
directions, heights and widths, then stretched — stands in for a scanned asset: like the shared real
meshes it has features at several scales, so the local carriers find surface to hold the payload
(a smooth blob would give one global carrier and nothing that survives a cut). It is marked with the
default method, attacked as in the paper (rotation + translation + scale, 0.1 % noise, 10 smoothing
steps, 30 % simplification, a plane cut removing 30 % of the area), and each copy is checked
blindly. The meshes and an evidence report of the cut copy go to the output directory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from meshmark import attacks
from meshmark.mesh import atomic_write, file_sha256, mesh_from_arrays, save_mesh
from meshmark.params import Params
from meshmark.payload import parse_hex

#: The demo's payload and key (printed, so that the written files can be checked by hand).
PAYLOAD = "d3e0c0ffee5eed42"
KEY = "meshmark demo"


def demo_mesh(subdivisions: int = 5, seed: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """The demo shape: ``(V, F)`` of an icosphere with 20 Gaussian bumps, stretched 1.2 × 1 × 0.9.

    Deterministic for a given ``seed``; ``subdivisions=5`` gives 10 242 vertices.
    """
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    u = np.asarray(sphere.vertices, dtype=np.float64)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(20, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    height = 0.4 * rng.uniform(0.4, 1.0, 20)
    width = 0.2 * rng.uniform(0.6, 1.2, 20)
    # 1 − u·d is half the squared chord to the bump's direction: a Gaussian bump on the sphere
    radius = 1.0 + (height * np.exp(-(1.0 - u @ dirs.T) / width**2)).sum(axis=1)
    V = u * radius[:, None] * np.array([1.2, 1.0, 0.9])
    return V, np.asarray(sphere.faces, dtype=np.int64)


ATTACKS: dict[str, tuple[str, Callable]] = {
    "none": ("the marked mesh itself", lambda V, F: (V, F)),
    "rst": ("rotation, translation and scaling", lambda V, F: attacks.similarity(V, F, seed=1)),
    "noise": ("uniform noise, 0.1 % of the diagonal", lambda V, F: attacks.noise(V, F, 0.1, seed=1)),
    "smoothing": ("10 steps of Laplacian smoothing", lambda V, F: attacks.smooth(V, F, 10)),
    "simplification": ("30 % of the faces removed (QEM)", lambda V, F: attacks.simplify(V, F, 0.3)),
    "cut": ("a plane cut removing 30 % of the area", lambda V, F: attacks.crop_plane(V, F, 0.3, seed=1)),
}


@dataclass(frozen=True)
class DemoRow:
    attack: str
    description: str
    file: str
    n_vertices: int
    detected: bool
    max_correlation: float
    n_found: int
    n_read: int
    false_positive_probability: float
    seconds: float


def run_demo(out: Path, *, params: Params = Params(), progress: Callable[[str], None] | None = None
             ) -> tuple[list[DemoRow], dict]:
    """Make the demo mesh, mark it, attack it, detect each copy; write everything into ``out``.

    Returns the rows of the table and a summary (embedding figures, file names). Raises
    :class:`meshmark.errors.MeshmarkError` if the mark cannot be embedded.
    """
    from meshmark.detection import detect_from
    from meshmark.metrics import surface_distances
    from meshmark.report import evidence_report
    from meshmark.watermark import embed_arrays, extract_arrays

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _stage: None)
    V, F = demo_mesh()
    bits = parse_hex(PAYLOAD, params.n_bits)
    save_mesh(mesh_from_arrays(V, F), out / "original.ply")
    say("embedding")
    t0 = time.perf_counter()
    W, report = embed_arrays(V, F, bits, key=KEY, params=params)
    embed_s = time.perf_counter() - t0
    save_mesh(mesh_from_arrays(W, F), out / "marked.ply")
    distortion = surface_distances(V, F, W, F, n_samples=50_000)
    rows, cut = [], None
    for name, (description, attack) in ATTACKS.items():
        say(f"detecting after {name}")
        Va, Fa = attack(W, F)
        file = "marked.ply" if name == "none" else f"{name}.ply"
        if name != "none":
            save_mesh(mesh_from_arrays(Va, Fa), out / file)
        t = time.perf_counter()
        ext = extract_arrays(Va, Fa, key=KEY, params=params)
        det = detect_from(ext, bits, params)
        rows.append(DemoRow(name, description, file, len(Va), det.detected, det.max_correlation,
                            det.n_detected_regions, det.n_regions,
                            det.false_positive_probability, time.perf_counter() - t))
        if name == "cut":
            cut = (Va, Fa, ext)
    say("writing the evidence report")
    Va, Fa, ext = cut
    atomic_write(out / "report.html", evidence_report(
        Va, Fa, ext, bits, key=KEY, params=params, source_name="cut.ply",
        source_sha256=file_sha256(out / "cut.ply")))
    summary = {
        "payload": PAYLOAD, "key": KEY, "n_vertices": len(V), "n_faces": len(F),
        "carriers_marked": report.n_marked_regions, "embed_seconds": embed_s,
        "hausdorff_relative": distortion.hausdorff_relative,
        "rms_relative": distortion.rms_relative, "report": "report.html",
    }
    return rows, summary
