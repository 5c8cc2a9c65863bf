"""The evidence report: one self-contained HTML page that shows where on a suspect mesh the mark was
found, and how sure the finding is (``meshmark detect ... --report REPORT.html``; issue 14).

The page needs no network and no file beside it: the mesh (positions, faces, per-vertex colours) is
embedded as base64 in a JSON block and drawn by a small WebGL viewer of our own
(``report_assets/viewer.js``, with a 2D-canvas fallback); four static renders from
:mod:`meshmark.render` are embedded as PNG for printing and for viewers without scripts; the null
distribution is an inline SVG. Colours: every carrier (reading) gets a palette colour — saturated
where the mark was found, pale where it was not; for method ``joint`` the global carrier's
finding tints the whole surface. The key itself never enters the page, only its fingerprint
(:func:`meshmark.payload.key_fingerprint`).
"""

from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import asdict
from datetime import datetime, timezone
from importlib import resources

import numpy as np

from meshmark import __version__
from meshmark.detection import Detection, Extraction, detect_from, payload_bits
from meshmark.params import Params
from meshmark.payload import key_fingerprint, to_hex
from meshmark.render import VIEWS, png_bytes, render

#: Carrier colours (Tableau 10): the i-th carrier found gets PALETTE[i % 10].
PALETTE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]]) / 255.0
GREY = np.array([0.78, 0.78, 0.78])
GLOBAL_TINT = np.array([0.72, 0.86, 0.72])   # the whole surface, when the global carrier reads it
PALE = 0.25                                   # share of the palette colour in a carrier not found


def _asset(name: str) -> str:
    return resources.files("meshmark").joinpath("report_assets", name).read_text(encoding="utf-8")


def _order(det: Detection, others: int = 12) -> list[int]:
    """The readings shown, in display order: every one where the mark is found, then the
    ``others`` best of the rest (a blind search reads dozens of places that carry nothing)."""
    order = sorted(range(len(det.regions)),
                   key=lambda i: (not det.regions[i].detected, -det.regions[i].correlation, i))
    n_found = sum(r.detected for r in det.regions)
    return order[:n_found + others]


def carrier_colours(V, F, det: Detection, others: int = 12
                    ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Per-vertex colours showing the readings of ``det`` on the suspect mesh ``(V, F)``: every
    one where the mark is found, and the ``others`` best of the rest (see :func:`_order`).

    Returns ``(colours, swatch)``: (n, 3) floats in [0, 1], and each reading's colour by index.
    Local carriers are their balls B(c, R); salient regions their geodesic Voronoi cells (Fast
    Marching from the seeds of their partition); the global carrier is the whole surface.
    Readings are painted from the weakest to the strongest, so where carriers overlap the best
    finding shows.
    """
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    colours = np.tile(GREY, (n, 1))
    order = _order(det, others)
    swatch: dict[int, np.ndarray] = {}
    found = [i for i in order if det.regions[i].detected]
    for rank, i in enumerate(order):
        r = det.regions[i]
        if r.kind == "global":
            swatch[i] = GLOBAL_TINT if r.detected else GREY
            continue
        base = PALETTE[(found.index(i) if r.detected else rank) % len(PALETTE)]
        swatch[i] = base if r.detected else PALE * base + (1 - PALE) * GREY
    if any(r.kind == "global" and r.detected for r in det.regions):
        colours[:] = GLOBAL_TINT
    labels: dict[int, np.ndarray] = {}
    for i in reversed(order):   # weakest first: the strongest finding is painted last
        r = det.regions[i]
        if r.kind == "local" and r.centre is not None:
            inside = np.linalg.norm(V - np.asarray(r.centre), axis=1) <= r.radius
        elif r.kind == "region" and r.seed_vertex >= 0:
            if r.partition not in labels:
                labels[r.partition] = _cells(V, F, det, r.partition)
            seeds, lab = labels[r.partition]
            inside = lab == seeds.index(r.seed_vertex)
        else:
            continue
        if r.detected or r.partition == 0:
            colours[inside] = swatch[i]
    return colours, swatch


def _cells(V, F, det: Detection, partition: int):
    from meshmark.geodesic import fast_marching

    seeds = sorted({r.seed_vertex for r in det.regions
                    if r.partition == partition and r.seed_vertex >= 0})
    _, label = fast_marching(V, F, seeds)
    return seeds, label


def _display_mesh(V, F, colours, max_faces: int):
    """The mesh the viewer draws: simplified (colours carried by the nearest vertex) past
    ``max_faces``, centred and scaled into the unit ball."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    note = ""
    if len(F) > max_faces:
        import fast_simplification
        from scipy.spatial import cKDTree

        Vs, Fs = fast_simplification.simplify(V, F.astype(np.int32), 1.0 - max_faces / len(F))
        colours = colours[cKDTree(V).query(Vs)[1]]
        note = f"; shown simplified from {len(F)} to {len(Fs)} faces"
        V, F = np.asarray(Vs, dtype=np.float64), np.asarray(Fs, dtype=np.int64)
    P = V - 0.5 * (V.min(0) + V.max(0))
    P /= max(float(np.linalg.norm(P, axis=1).max()), 1e-300)
    return P, F, colours, note


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def null_tail_svg(n1: int, n0: int, level: float, rate: float, observed: float,
                  tau: float, width: int = 640, height: int = 300) -> str:
    """The null distribution of one reading's correlation (eq. 15) as an inline SVG: the exact
    chance P(C ≥ c) that fair random bits (an unmarked carrier) correlate at least c with a payload
    of n1 ones and n0 zeros, on a log scale; the level one reading must reach for the whole-mesh
    ``rate`` (``level``, :attr:`meshmark.detection.RegionDetection.level`), the threshold τ and
    the observed best correlation."""
    from meshmark.statistics import null_tail

    values, tail = null_tail(int(n1), int(n0))
    floor = min(-20.0, math.floor(math.log10(max(float(tail[-1]), 1e-300))) - 1)
    left, right, top, bottom = 62, 16, 14, 44
    pw, ph = width - left - right, height - top - bottom

    def x(c):
        return left + (c + 1.0) / 2.0 * pw

    def y(p):
        lp = math.log10(max(p, 10.0 ** floor))
        return top + (-lp) / (-floor) * ph

    steps = []
    for c, p in zip(values, tail, strict=True):
        steps.append(f"{x(c):.1f},{y(p):.1f}")
    parts = [f'<svg role="img" viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
             'xmlns="http://www.w3.org/2000/svg" aria-labelledby="null-title">',
             '<title id="null-title">Null distribution of a reading\'s correlation</title>',
             f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#d0d7de"/>']
    for e in range(0, int(floor) - 1, -5):
        parts.append(f'<line x1="{left - 4}" x2="{left}" y1="{y(10.0 ** e):.1f}" y2="{y(10.0 ** e):.1f}" '
                     f'stroke="#57606a"/><text x="{left - 6}" y="{y(10.0 ** e) + 4:.1f}" '
                     f'text-anchor="end">1e{e}</text>')
    for c in (-1.0, -0.5, 0.0, 0.5, 1.0):
        parts.append(f'<line x1="{x(c):.1f}" x2="{x(c):.1f}" y1="{top + ph}" y2="{top + ph + 4}" '
                     f'stroke="#57606a"/><text x="{x(c):.1f}" y="{top + ph + 17}" '
                     f'text-anchor="middle">{c:g}</text>')
    parts.append(f'<text x="{left + pw / 2}" y="{height - 6}" text-anchor="middle">correlation c '
                 '(eq. 15)</text>')
    parts.append(f'<text transform="translate(14 {top + ph / 2}) rotate(-90)" text-anchor="middle">'
                 'P(C ≥ c), unmarked</text>')
    parts.append(f'<polyline points="{" ".join(steps)}" fill="none" stroke="#0969da" '
                 'stroke-width="2"/>')
    parts.append(f'<line x1="{left}" x2="{left + pw}" y1="{y(level):.1f}" y2="{y(level):.1f}" '
                 'stroke="#57606a" stroke-dasharray="5 4"/>'
                 f'<text x="{left + 6}" y="{y(level) - 5:.1f}">level per reading {level:.2g} '
                 f'(whole-mesh rate {rate:g}, shared over every reading)</text>')
    if math.isfinite(tau):
        parts.append(f'<line x1="{x(tau):.1f}" x2="{x(tau):.1f}" y1="{top}" y2="{top + ph}" '
                     f'stroke="#57606a" stroke-dasharray="2 3"/><text x="{x(tau) - 4:.1f}" '
                     f'y="{top + ph - 8}" text-anchor="end">τ = {tau:.3f}</text>')
    parts.append(f'<line x1="{x(observed):.1f}" x2="{x(observed):.1f}" y1="{top}" y2="{top + ph}" '
                 f'stroke="#cf222e" stroke-width="2.5"/><text x="{x(observed) - 4:.1f}" y="{top + 14}" '
                 f'text-anchor="end" fill="#cf222e">observed {observed:.3f}</text>')
    parts.append("</svg>")
    return "\n".join(parts)


def _rest_note(det: Detection, shown: list[int]) -> str:
    shown = set(shown)
    rest = [r for i, r in enumerate(det.regions) if i not in shown]
    if not rest:
        return f"All {det.n_regions} readings are shown."
    best = max(r.correlation for r in rest)
    return (f"{len(rest)} more readings are not shown (none found; the best correlates "
            f"{best:.3f}). Every reading counts in the correction.")


def _fmt_p(p: float) -> str:
    return "< 1e-300" if p == 0.0 else f"{p:.3g}"


def evidence_report(V, F, extraction: Extraction, payload, *, key: str | None,
                    params: Params = Params(), source_name: str = "", source_sha256: str = "",
                    created: datetime | None = None, max_display_faces: int = 300_000,
                    traced: dict | None = None) -> str:
    """The HTML evidence report of reading ``payload`` from the suspect mesh ``(V, F)``.

    Parameters
    ----------
    V, F : arrays
        The suspect mesh, as read.
    extraction : Extraction
        Its blind extraction (:func:`meshmark.watermark.extract_arrays` under ``key``).
    payload : hex str or bit array
        The payload looked for.
    key : str or None
        The key the extraction used; only its fingerprint is written.
    source_name, source_sha256 : str
        The suspect file's name and the SHA-256 of its bytes.
    traced : dict, optional
        For ``meshmark trace``: ``recipient``, ``asset``, ``mark_id``, ``n_registered`` and the
        false-positive probability corrected for the registered payloads (``trace_fpp``).
    """
    bits = payload_bits(payload, params)
    det = detect_from(extraction, bits, params)
    created = created or datetime.now(timezone.utc)
    colours, swatch = carrier_colours(V, F, det)
    P, Fd, Cd, note = _display_mesh(V, F, colours, max_display_faces)
    mesh_json = json.dumps({
        "positions": _b64(P.astype("<f4")), "faces": _b64(Fd.astype("<u4")),
        "colours": _b64(np.clip(np.round(Cd * 255), 0, 255).astype(np.uint8)),
    })
    figures = []
    for name, (yaw, pitch) in VIEWS.items():
        png = png_bytes(render(V, F, colours, width=480, height=360, yaw=yaw, pitch=pitch))
        figures.append(f'<figure><img alt="{name} view of the suspect mesh, carriers coloured" '
                       f'src="data:image/png;base64,{base64.b64encode(png).decode()}">'
                       f"<figcaption>{name}</figcaption></figure>")
    renders = "\n".join(figures)
    global_found = any(r.kind == "global" and r.detected for r in det.regions)
    tint = "; the green tint is the whole-surface (global) carrier, which reads the mark"

    order = _order(det)
    best = max(range(len(det.regions)), key=lambda i: det.regions[i].correlation, default=None)
    n_found = sum(r.detected for r in det.regions)
    hex_payload = to_hex(bits)
    if det.detected:
        cls, word = "found", "Mark found"
        sentence = (
            f"The payload <code>{hex_payload}</code> was read from this mesh: the mark is found in "
            f"{n_found} of the {det.n_regions} carriers read ("
            + (f"best correlation {det.max_correlation:.3f} ≥ τ = {det.threshold:.3f}"
               if det.max_correlation >= det.threshold else
               f"best correlation {det.max_correlation:.3f}, below τ = {det.threshold:.3f}, but "
               "the bits agree where their bins hold their margins: the margin test")
            + "). The chance that a mesh without "
            f"this mark scores as well is {_fmt_p(det.false_positive_probability)} — the decision "
            f"rule allows {params.false_positive_rate:g}.")
    else:
        cls, word = "absent", "Mark not found"
        sentence = (
            f"The payload <code>{hex_payload}</code> was not read from this mesh: the best of the "
            f"{det.n_regions} carriers read correlates {det.max_correlation:.3f}, below τ = "
            f"{det.threshold:.3f}; an unmarked mesh scores as well with probability "
            f"{_fmt_p(det.false_positive_probability)}. This does not show that the mesh was never "
            "marked: an attack can destroy a mark.")

    rows = []
    for i in order:
        r = det.regions[i]
        rgb = ",".join(str(int(round(255 * v))) for v in swatch.get(i, GREY))
        where = (f"ball at ({', '.join(f'{v:.4g}' for v in r.centre)}), radius {r.radius:.4g}"
                 + (", read mirrored" if r.mirrored else "")
                 + (", found by the radius scan (its partner ball cut)" if r.scanned else "")
                 if r.centre is not None else
                 "whole surface" if r.kind == "global" else f"seed vertex {r.seed_vertex}"
                 + (f", partition {r.partition}" if r.partition else ""))
        rows.append(
            f'<tr class="{"hit" if r.detected else ""}"><td><span class="swatch" '
            f'style="background:rgb({rgb})"></span>{r.id}</td><td class="text">{r.kind}</td>'
            f'<td class="text">{html.escape(where)}</td><td>{r.n_vertices}</td><td>{r.erasures}</td>'
            f"<td>{r.correlation:.3f}</td><td>{_fmt_p(r.p_value)}</td>"
            f"<td>{_fmt_p(r.p_corrected)}</td>"
            f'<td class="text">{"found" if r.detected else "–"}</td></tr>')

    if best is not None:
        keep = ~extraction.regions[best].erased
        read, n1 = int(keep.sum()), int(bits[keep].sum())
        plot = null_tail_svg(n1, read - n1, det.regions[best].level, params.false_positive_rate,
                             det.regions[best].correlation, det.threshold)
        plot_note = (f"The curve is for carrier {det.regions[best].id}, the best reading: {read} of "
                     f"{params.n_bits} bits read ({n1} of the payload's ones among them), the "
                     "others too sparse to read. Each reading's p-value is the larger of this tail "
                     "and the one with the read bits fixed and the payload random.")
    else:
        plot, plot_note = "<p>No carrier could be read.</p>", ""

    if traced:
        who = (f" It was issued to <strong>{html.escape(traced['recipient'])}</strong> (asset "
               f"{html.escape(traced['asset'])}, mark {traced['mark_id']}); over the "
               f"{traced['n_registered']} payloads registered under this key, the chance of so "
               f"good a match by accident is {_fmt_p(traced['trace_fpp'])}.")
        sentence += who if det.detected else (
            f" It is the best of the {traced['n_registered']} payloads registered under this key "
            f"(issued to {html.escape(traced['recipient'])}).")
    facts = {
        "verdict": word, "payload looked for": hex_payload,
        "consensus read": det.consensus,
        "key fingerprint": key_fingerprint(key) + ("" if key is None else
                                                   " (HMAC-SHA256 of the key; the key is not stored)"),
        "method": params.method, "carriers read": str(det.n_regions),
        "carriers where the mark is found": str(n_found),
        "best correlation": f"{det.max_correlation:.4f}", "threshold τ": f"{det.threshold:.4f}",
        "whole-mesh false-positive probability": _fmt_p(det.false_positive_probability),
        "false-positive rate of the decision": f"{params.false_positive_rate:g}",
        **({"recipient (traced)": traced["recipient"], "asset": traced["asset"],
            "registered payloads": str(traced["n_registered"]),
            "false-positive probability over the registry": _fmt_p(traced["trace_fpp"])}
           if traced else {}),
        "suspect file": source_name or "(arrays)", "suspect SHA-256": source_sha256 or "–",
        "suspect mesh": f"{len(V)} vertices, {len(F)} faces",
        "meshmark version": __version__,
        "report time (UTC)": created.astimezone(timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
    }
    facts_html = "\n".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>"
                           for k, v in facts.items())
    params_json = html.escape(json.dumps(asdict(params), default=str))
    title = f"meshmark evidence report — {html.escape(source_name or 'suspect mesh')}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="meshmark {__version__}">
<title>{title}</title>
<style>{_asset("report.css")}</style></head>
<body>
<header><h1>{title}</h1>
<p class="note">Blind watermark detection (salient-point / local-carrier method with Cho's
histogram watermark), {facts["report time (UTC)"]} UTC.</p></header>
<section class="verdict {cls}" id="verdict" aria-live="polite">
<p><span class="word" id="verdict-word">{word}.</span> {sentence}</p></section>
<section id="viewer-section"><h2>Where the mark is</h2>
<div id="viewer-wrap"><canvas id="viewer" aria-label="interactive 3D view of the suspect mesh"></canvas></div>
<p id="viewer-status">The interactive view needs JavaScript; the renders below show the same colours.</p>
<p class="note">Each carrier has its colour (table below): saturated where the mark was found, pale
where it was not{tint if global_found else ""}{html.escape(note)}.</p>
</section>
<section><h2>Renders</h2><div class="renders">{renders}</div></section>
<section><h2>Carriers read</h2>
<table><thead><tr><th>carrier</th><th class="text">kind</th><th class="text">where</th>
<th>vertices</th><th>erased bits</th><th>correlation</th><th>p-value</th><th>whole-mesh p</th>
<th class="text">mark</th></tr></thead><tbody>
{"".join(rows)}
</tbody></table>
<p class="note">{_rest_note(det, order)}</p>
<p class="note">p-value: the exact chance that an unmarked carrier correlates at least as well
(fair random bits); whole-mesh p: the same corrected for all {det.n_regions} readings — the
rate's budget split equally between the whole-surface carrier and the local carriers of each
reach, Šidák within each. A carrier is "found" when its whole-mesh p is at most
{params.false_positive_rate:g}.</p></section>
<section><h2>How sure</h2>{plot}<p class="note">{html.escape(plot_note)}</p></section>
<section><h2>Facts</h2><dl class="facts">{facts_html}</dl>
<h3>Parameters</h3><pre>{params_json}</pre></section>
<script type="application/json" id="mesh-data">{mesh_json}</script>
<script>{_asset("viewer.js")}</script>
</body></html>
"""
