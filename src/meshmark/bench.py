"""The evaluation bench: the paper's Tables I–III and the watermarking benchmark grid, one command.

``meshmark bench [MESH …] [--out DIR] [--quick]`` embeds a random 64-bit payload into each mesh with
every method (``joint``, the default: Cho's global carrier and crop-resilient local carriers
embedded together; ``salient``, the paper's; ``global``, Cho et al. 2007; ``local``, the local
carriers alone), attacks the marked mesh, runs blind
extraction and writes ``results.json``, ``RESULTS.md`` and PNG plots into DIR; an ``RD.md`` already in
DIR (``benchmarks/bench_rd.py``, the rate–distortion sweep) lends RESULTS.md its equal-distortion tables.

Settings the paper does not give, stated here and in RESULTS.md:

* Table II/III "smoothing": 10 iterations of umbrella smoothing with λ = 0.03 (the benchmark's operator);
  "noise 0.1 %": uniform, ±0.1 % of the mean vertex distance to the centroid per coordinate;
  "simplification 30 %": fast-simplification quadric decimation removing 30 % of the faces;
  "cropping": a random plane cuts away 30 % of the surface area — five planes, the median reported,
  with the number of cuts where the mark was detected; "RST": random rotation, translation of
  up to ½ diagonal per axis, uniform scale in [0.5, 2].
* Payload: 64 random bits (seeded); no key (the paper's plain method); strength: the default of
  :class:`meshmark.params.Params`.
* "Detected region": a region whose correlation is significant at a whole-mesh false-positive rate of
  1e-6 (see :mod:`meshmark.statistics`); Table II reports the maximum region correlation.
* The attack seeds and payloads are fixed (``--seed``), so two runs give the same tables.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from meshmark import attacks
from meshmark.detection import detect_from
from meshmark.errors import MeshmarkError
from meshmark.mesh import atomic_write, load_mesh
from meshmark.metrics import bit_error_rate, surface_distances
from meshmark.params import METHODS, Params
from meshmark.payload import to_hex
from meshmark.regions import analyse
from meshmark.watermark import embed_arrays, extract_arrays

#: The paper's models and the shared meshes standing in for them.
PAPER_MESHES = {"Bunny": "bunny_12942v.ply", "Cow": "spot_9511v.ply", "Elephant": "elephant_12471v.ply"}

#: Table I of the paper: Hausdorff distance ×1e-3 (ours, Cho).
PAPER_TABLE_I = {"Bunny": (0.73, 0.74), "Cow": (5.8, 5.8), "Elephant": (3.5, 7.8)}
#: Table II: maximum region correlation (ours, Cho); None is the paper's "no".
PAPER_TABLE_II = {
    "Bunny": {"none": (0.94, 1), "rst": (0.94, 1), "smoothing": (0.94, 0.72), "noise": (0.94, 0.85),
              "simplification": (0.88, 0.94), "cropping": (0.94, None)},
    "Cow": {"none": (1, 1), "rst": (1, 1), "smoothing": (0.88, 0.70), "noise": (0.94, 0.97),
            "simplification": (0.94, 0.50), "cropping": (1, None)},
    "Elephant": {"none": (0.94, 1), "rst": (0.94, 1), "smoothing": (0.94, 0.88), "noise": (0.94, 0.78),
                 "simplification": (0.76, 0.90), "cropping": (0.94, None)},
}
#: Table III: number of regions where the mark is detected (ours).
PAPER_TABLE_III = {
    "Bunny": {"none": 6, "rst": 6, "smoothing": 4, "noise": 5, "simplification": 4, "cropping": 3},
    "Cow": {"none": 8, "rst": 8, "smoothing": 5, "noise": 6, "simplification": 5, "cropping": 7},
    "Elephant": {"none": 7, "rst": 7, "smoothing": 6, "noise": 7, "simplification": 5, "cropping": 5},
}

#: Random cutting planes scored for the Table II/III cropping cell (median reported).
CROP_PLANES = 5

TABLE_ATTACKS = ("none", "rst", "smoothing", "noise", "simplification", "cropping")


@dataclass(frozen=True)
class Attack:
    family: str
    strength: float | str
    apply: Callable  # (V, F, seed) -> (V', F')


def table_attacks() -> dict[str, Attack]:
    """The attacks of the paper's Tables II–III, with the settings stated in the module docstring."""
    return {
        "none": Attack("none", 0, lambda V, F, s: (V, F)),
        "rst": Attack("rst", 1, lambda V, F, s: attacks.similarity(V, F, seed=s)),
        "smoothing": Attack("smoothing", 10, lambda V, F, s: attacks.smooth(V, F, 10)),
        "noise": Attack("noise", 0.1, lambda V, F, s: attacks.noise(V, F, 0.1, seed=s)),
        "simplification": Attack("simplification", 30,
                                 lambda V, F, s: attacks.simplify(V, F, 0.30, seed=s)),
        "cropping": Attack("cropping", 30, lambda V, F, s: attacks.crop_plane(V, F, 0.30, seed=s)),
    }


def grid_attacks(quick: bool) -> list[Attack]:
    """The benchmark grid (Wang, Lavoué et al. 2010); ``quick`` keeps two strengths per family."""
    noise = (0.1, 0.5) if quick else (0.05, 0.1, 0.3, 0.5)
    smooth = (10, 50) if quick else (5, 10, 30, 50)
    quant = (10, 8) if quick else (11, 10, 9, 8, 7)
    simpl = (30, 70) if quick else (10, 30, 50, 70)
    subdiv = ("midpoint",) if quick else ("midpoint", "loop")
    crop = (10, 50) if quick else (10, 30, 50)
    out = []
    out += [Attack("noise", a, lambda V, F, s, a=a: attacks.noise(V, F, a, seed=s)) for a in noise]
    out += [Attack("smoothing", n, lambda V, F, s, n=n: attacks.smooth(V, F, n)) for n in smooth]
    out += [Attack("quantization", b, lambda V, F, s, b=b: attacks.quantize(V, F, b)) for b in quant]
    out += [Attack("simplification", p, lambda V, F, s, p=p: attacks.simplify(V, F, p / 100, seed=s))
            for p in simpl]
    out += [Attack("subdivision", k, lambda V, F, s, k=k: attacks.subdivide(V, F, scheme=k))
            for k in subdiv]
    out += [Attack("cropping", p, lambda V, F, s, p=p: attacks.crop_plane(V, F, p / 100, seed=s))
            for p in crop]
    return out


def _score(V, F, payload, params: Params) -> dict:
    t0 = time.perf_counter()
    try:
        ext = extract_arrays(V, F, params=params)
    except MeshmarkError as exc:  # an attack left too little to read: scored as not detected
        return {"max_correlation": 0.0, "n_detected_regions": 0, "n_regions": 0,
                "detected": False, "false_positive_probability": 1.0, "ber_best_region": 1.0,
                "ber_consensus": 1.0, "seconds": time.perf_counter() - t0,
                "unreadable": str(exc)}
    det = detect_from(ext, payload, params)
    best = max(det.regions, key=lambda r: r.correlation, default=None)
    ber_best = 1.0
    if best is not None:
        reg = next(r for r in ext.regions if r.id == best.id)
        ber_best = bit_error_rate(payload, reg.bits, reg.erased)
    return {
        "max_correlation": det.max_correlation,
        "n_detected_regions": det.n_detected_regions,
        "n_regions": sum(r.partition == 0 for r in det.regions),  # the default partition
        "detected": det.detected,
        "false_positive_probability": det.false_positive_probability,
        "ber_best_region": ber_best,
        "ber_consensus": bit_error_rate(payload, ext.consensus),
        "seconds": time.perf_counter() - t0,
    }


def bench_mesh(path: Path, *, quick: bool, seed: int = 0, progress=None,
               base: Params | None = None, methods=METHODS) -> dict:
    """Everything the bench measures on one mesh, every method (a method that cannot mark the
    mesh is recorded as ``{"not_marked": reason}``)."""
    mesh = load_mesh(path)
    V0, F0 = mesh.vertices, mesh.faces
    rng = np.random.default_rng(seed)
    payload = rng.integers(0, 2, 64).astype(np.int8)
    n_samples = 100_000 if quick else 400_000
    result = {"mesh": str(path), "name": path.name, "n_vertices": len(V0), "n_faces": len(F0),
              "payload": to_hex(payload), "methods": {}}
    for method in methods:
        params = (base or Params()).replace(method=method)
        t0 = time.perf_counter()
        try:
            V1, report = embed_arrays(V0, F0, payload, params=params)
        except MeshmarkError as exc:  # e.g. a mesh too small for local carriers: say so, go on
            result["methods"][method] = {"not_marked": str(exc)}
            continue
        t_embed = time.perf_counter() - t0
        dist = surface_distances(V0, F0, V1, F0, n_samples=n_samples, seed=seed)
        entry = {
            "embed_seconds": t_embed,
            "embed": report.to_dict(),
            "hausdorff": dist.hausdorff,
            "hausdorff_relative": dist.hausdorff_relative,
            "rms_relative": dist.rms_relative,
            "max_displacement_relative": report.max_displacement / report.bbox_diagonal,
            "table": {}, "grid": [],
        }
        for name, att in table_attacks().items():
            if progress:
                progress(f"{path.name} {method} table:{name}")
            if name == "cropping":
                # One random plane is a lottery (a cut may or may not spare a region's neighbours):
                # score CROP_PLANES planes and report the median, and how many cuts were detected.
                runs = [_score(*att.apply(V1, F0, seed + 1 + k), payload, params)
                        for k in range(CROP_PLANES)]
                entry["table"][name] = {
                    **runs[int(np.argsort([r["max_correlation"] for r in runs])[len(runs) // 2])],
                    "detected_cuts": sum(r["detected"] for r in runs), "cuts": len(runs),
                    "correlations": [r["max_correlation"] for r in runs],
                }
                continue
            V2, F2 = att.apply(V1, F0, seed + 1)
            entry["table"][name] = _score(V2, F2, payload, params)
        for att in grid_attacks(quick):
            if progress:
                progress(f"{path.name} {method} {att.family} {att.strength}")
            V2, F2 = att.apply(V1, F0, seed + 2)
            entry["grid"].append({"family": att.family, "strength": att.strength,
                                  **_score(V2, F2, payload, params)})
        result["methods"][method] = entry
    return result


# --- output -----------------------------------------------------------------------------------------


def _marked(run: dict):
    """(method, entry) for the methods that could mark this mesh."""
    return [(m, e) for m, e in run["methods"].items() if "not_marked" not in e]


def _fmt(x, nd=2):
    return "–" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))


def _paper_name(path_name: str) -> str | None:
    return next((k for k, v in PAPER_MESHES.items() if v == path_name), None)


def _correlation_cell(s: dict, pn: str | None, method: str, attack: str) -> str:
    """Table II cell: our maximum region correlation, the paper's beside it for its meshes."""
    cell = f"{s['max_correlation']:.2f}"
    if "cuts" in s:
        cell += f" [{s['detected_cuts']}/{s['cuts']} cuts detected]"
    if pn and method not in ("local", "joint"):  # the paper has no local carriers
        p = PAPER_TABLE_II[pn][attack][0 if method == "salient" else 1]
        cell += f" (paper {_fmt(p) if p is not None else 'no'})"
    return cell


def _detected_cell(s: dict, pn: str | None, method: str, attack: str) -> str:
    """Table III cell: detected / found regions (the paper reports its own method only)."""
    cell = f"{s['n_detected_regions']}/{s['n_regions']}"
    if pn and method == "salient":
        cell += f" (paper {PAPER_TABLE_III[pn][attack]})"
    return cell


def _attack_table(runs: list[dict], cell) -> list[str]:
    """Header and rows of a per-attack table: one row per mesh and method, one
    ``cell(stats, paper_name, method, attack)`` per attack of :data:`TABLE_ATTACKS`."""
    lines = ["| mesh | method | " + " | ".join(TABLE_ATTACKS) + " |",
             "|---|---|" + "---:|" * len(TABLE_ATTACKS)]
    for run in runs:
        pn = _paper_name(run["name"])
        for method, e in _marked(run):
            cells = [cell(e["table"][a], pn, method, a) for a in TABLE_ATTACKS]
            lines.append(f"| {run['name']} | {method} | " + " | ".join(cells) + " |")
    return lines


def rate_distortion_section(rd_markdown: str) -> list[str]:
    """The equal-distortion tables of a rate–distortion report (``benchmarks/bench_rd.py``'s
    RD.md, issue 12) as a section of RESULTS.md: its generation line and its "Correlation at equal
    RMS distortion" tables, headings one level down; the sweep's every point stays in RD.md.
    Empty when the report has no such tables."""
    lines = rd_markdown.splitlines()
    try:
        start = next(i for i, x in enumerate(lines) if x.startswith("## Correlation at equal RMS"))
    except StopIteration:
        return []
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    made = next((x for x in lines if x.startswith("Generated by")), "")
    body = ["#" + x if x.startswith("### ") else x for x in lines[start + 1:end]]
    return ["## Rate–distortion — correlation at equal RMS distortion", "",
            f"From [RD.md](RD.md), every point of the sweep there. {made}".rstrip(), *body]


def render_markdown(results: dict, rate_distortion: str | None = None) -> str:
    """RESULTS.md from results.json (generated, never edited by hand), with the equal-distortion
    tables of ``rate_distortion`` (an RD.md's text) when given."""
    runs = results["meshes"]
    lines = [
        "# meshmark bench results",
        "",
        f"Generated by `{results['command']}` on {results['date']} "
        f"({results['total_seconds']:.0f} s on this machine). Do not edit by hand.",
        "",
        "Settings the paper leaves open: smoothing = 10 umbrella iterations, λ = 0.03; noise = uniform "
        "±0.1 % of the mean vertex distance to the centroid; simplification = fast-simplification QEM "
        "removing 30 % of faces; cropping = a random plane cutting away 30 % of the surface area, "
        f"{CROP_PLANES} planes, the median run reported (and the number of cuts detected); RST = "
        "random rotation, translation up to ½ diagonal, scale in [0.5, 2]. Payload: 64 random bits, no "
        "key. A region is *detected* when its correlation is significant at a whole-mesh false-positive "
        "rate of 1e-6. Paper values are printed beside ours as `paper`.",
        "",
        *[f"Not marked: {run['name']} with `{m}` — {e['not_marked']}" for run in runs
          for m, e in run["methods"].items() if "not_marked" in e],
        "",
        "## Table I — distortion (Hausdorff distance, Metro-style sampling)",
        "",
        "| mesh | method | HD | HD / diagonal | HD ×1e-3 paper (ours, Cho) | max displacement / diag |",
        "|---|---|---:|---:|---|---:|",
    ]
    for run in runs:
        pn = _paper_name(run["name"])
        for method, e in _marked(run):
            paper = (PAPER_TABLE_I.get(pn, (None, None))[0 if method == "salient" else 1]
                     if pn and method not in ("local", "joint") else None)
            lines.append(f"| {run['name']} | {method} | {e['hausdorff']:.3g} | "
                         f"{100 * e['hausdorff_relative']:.3f} % | {_fmt(paper)} | "
                         f"{100 * e['max_displacement_relative']:.3f} % |")
    lines += ["", "## Table II — maximum region correlation after each attack", ""]
    lines += _attack_table(runs, _correlation_cell)
    lines += ["", "## Table III — regions where the mark is detected (detected / found)", ""]
    lines += _attack_table(runs, _detected_cell)
    lines += ["", "## Benchmark grid — best-region correlation / consensus BER", ""]
    lines += ["| mesh | method | attack | strength | max corr | detected regions | BER (consensus) |",
              "|---|---|---|---:|---:|---:|---:|"]
    for run in runs:
        for method, e in _marked(run):
            for g in e["grid"]:
                lines.append(f"| {run['name']} | {method} | {g['family']} | {g['strength']} | "
                             f"{g['max_correlation']:.2f} | {g['n_detected_regions']}/{g['n_regions']} | "
                             f"{g['ber_consensus']:.3f} |")
    lines += ["", "## Timing", "", "| mesh | vertices | method | embed (s) | extract, no attack (s) |",
              "|---|---:|---|---:|---:|"]
    for run in runs:
        for method, e in _marked(run):
            lines.append(f"| {run['name']} | {run['n_vertices']} | {method} | {e['embed_seconds']:.2f} | "
                         f"{e['table']['none']['seconds']:.2f} |")
    if rate_distortion:
        lines += ["", *rate_distortion_section(rate_distortion)]
    lines += ["", "## Plots", ""]
    for p in results.get("plots", []):
        lines.append(f"![{p}]({p})")
    lines.append("")
    return "\n".join(lines)


def _plots(results: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    families = sorted({g["family"] for r in results["meshes"] for _, e in _marked(r)
                       for g in e["grid"]})
    fig, axes = plt.subplots(2, (len(families) + 1) // 2, figsize=(4 * ((len(families) + 1) // 2), 7))
    for ax, fam in zip(np.ravel(axes), families, strict=False):
        for run in results["meshes"]:
            for method, e in _marked(run):
                pts = [g for g in e["grid"] if g["family"] == fam]
                xs = list(range(len(pts))) if isinstance(pts[0]["strength"], str) else \
                    [g["strength"] for g in pts]
                ax.plot(xs, [g["max_correlation"] for g in pts],
                        marker="o", linestyle="-" if method == "salient" else "--",
                        label=f"{run['name'].split('.')[0]} {method}")
                if isinstance(pts[0]["strength"], str):
                    ax.set_xticks(xs, [g["strength"] for g in pts])
        ax.set_title(fam)
        ax.set_ylim(-0.3, 1.05)
        ax.set_ylabel("max region correlation")
        ax.grid(alpha=0.3)
    for ax in np.ravel(axes)[len(families):]:
        ax.axis("off")
    np.ravel(axes)[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "robustness.png", dpi=90)
    plt.close(fig)
    names.append("robustness.png")
    for run in results["meshes"]:
        mesh = load_mesh(Path(run["mesh"]))
        regions = analyse(mesh.vertices, mesh.faces, Params(method="salient"))
        label = np.full(len(mesh.vertices), -1)
        for r in regions:
            label[r.vertices] = r.id
        V = mesh.vertices - mesh.vertices.mean(0)
        # Look along the axis of least extent so the silhouette is the largest.
        _, _, vt = np.linalg.svd(V - V.mean(0), full_matrices=False)
        P = V @ vt.T
        fig = plt.figure(figsize=(5, 5))
        ax = fig.add_subplot(111, projection="3d")
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=label, cmap="tab10", s=1.5, linewidths=0)
        seeds = np.array([r.seed_vertex for r in regions])
        ax.scatter(P[seeds, 0], P[seeds, 1], P[seeds, 2], c="k", s=40, marker="*")
        ax.view_init(elev=90, azim=-90)
        ax.set_axis_off()
        ax.set_title(f"{run['name']}: {len(regions)} regions")
        name = f"regions_{Path(run['name']).stem}.png"
        fig.savefig(out / name, dpi=90, bbox_inches="tight")
        plt.close(fig)
        names.append(name)
    return names


def default_meshes(shared: Path | None = None) -> list[Path]:
    """The three paper meshes in ../shared/meshes (next to the working directory or the package)."""
    candidates = [shared] if shared else [
        Path.cwd().parent / "shared" / "meshes",
        Path(__file__).resolve().parents[3] / "shared" / "meshes",
    ]
    for c in candidates:
        if c and all((c / f).is_file() for f in PAPER_MESHES.values()):
            return [c / f for f in PAPER_MESHES.values()]
    raise MeshmarkError("no meshes given and the paper meshes were not found in ../shared/meshes")


def run_bench(meshes: list[Path], out: Path, *, quick: bool, seed: int = 0, command: str = "",
              params: Params | None = None,
              progress=None, plots: bool = True, methods=METHODS) -> dict:
    """Run the bench on ``meshes`` and write results.json, RESULTS.md and plots into ``out``."""
    for m in meshes:   # every mesh readable before anything is created or run
        load_mesh(Path(m))
    if out.exists() and not out.is_dir():
        raise MeshmarkError(f"{out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = [bench_mesh(Path(m), quick=quick, seed=seed, progress=progress, base=params,
                       methods=methods) for m in meshes]
    results = {"command": command or "meshmark bench", "quick": quick, "seed": seed,
               "date": time.strftime("%Y-%m-%d"), "meshes": runs,
               "params": (params or Params()).to_dict()}
    results["total_seconds"] = time.perf_counter() - t0
    if plots:
        if progress:
            progress("plots")
        results["plots"] = _plots(results, out)
    atomic_write(out / "results.json", json.dumps(results, indent=2, default=float))
    rd = out / "RD.md"   # the rate–distortion run's report, if one was written beside
    atomic_write(out / "RESULTS.md",
                 render_markdown(results, rd.read_text(encoding="utf-8") if rd.is_file() else None))
    return results
