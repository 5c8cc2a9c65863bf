"""Embed, extract and detect — the front for every method.

The default ``method="joint"`` (and ``"local"``) is :mod:`meshmark.joint`: local carriers
(:mod:`meshmark.carriers`) with Cho's whole-mesh carrier, embedded jointly
(:mod:`meshmark.embedding`) and verified with the blind reader (:mod:`meshmark.detection`). The
paper's ``"salient"`` method and Cho's ``"global"`` are :mod:`meshmark.regional` (regions from
:mod:`meshmark.regions`, a closed-loop embedding). The decision for every method is
:func:`meshmark.detection.detect_from`. This module checks the input, welds seams
(:mod:`meshmark.seams`), applies the RMS budget, routes to the method and takes meshes of several
types; nothing else.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from meshmark.detection import (
    MIN_DETECTABLE_BITS,
    Detection,
    Extraction,
    detect_from,
    local_extraction,
    payload_bits,
)
from meshmark.embedding import EmbedReport, RegionReport
from meshmark.errors import MeshmarkError
from meshmark.joint import decide_readings, embed_carriers, extract_carriers, read_carriers
from meshmark.mesh import Mesh, check_arrays, stored_vertices, surface_diagonal
from meshmark.params import Params
from meshmark.payload import scramble
from meshmark.regional import embed_regions, extract_regions, whole_capacity
from meshmark.regions import Progress, Region, analyse
from meshmark.seams import weld
from meshmark.statistics import threshold

__all__ = ["MIN_DETECTABLE_BITS", "Detection", "EmbedReport", "Extraction", "Region", "RegionReport",
           "analyse", "decide_readings", "decides", "detect", "detect_arrays", "detect_from", "embed",
           "embed_arrays", "extract", "extract_arrays", "local_extraction", "read_carriers"]


def far_origin(V) -> np.ndarray | None:
    """The centre of ``V``'s bounding box when it lies farther from the origin than
    :data:`FAR` × the box's diagonal, else None: such a mesh (a scan in site coordinates) is
    marked and read about that centre. The method is invariant to translation, but its sums are
    not: the ball kernels add area-weighted absolute positions, whose rounding grows with the
    distance from the origin — at 10⁴ × its size a mean-shift fixed point is known to ~1e-9 of its
    radius, coarser than the Newton steps' tolerance, and bunny_12942v kept 9 of its 12 carriers
    (5 at 10⁶; ``python benchmarks/bench_far.py`` at commit e02bce3). Every shared mesh and asset lies within
    3 × its diagonal of the origin, and is marked where it lies, as before."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    o = 0.5 * (lo + hi)
    return o if np.linalg.norm(o) > FAR * np.linalg.norm(hi - lo) else None


#: :func:`far_origin`'s distance, × the diagonal: the rounding of absolute positions reaches the
#: kernels' tolerances (1e-12 of a radius, ~1e-13 of the diagonal, summed over hundreds of
#: vertices) at ~30–100 × the diagonal; far below that nothing is gained and the marks of the
#: shared meshes would change to rounding (bimba and fandisk lie 2.7 and 2.0 × theirs away).
FAR = 10.0


def _moved_centre(region, o):
    """A report's region with its carrier centre (if any) moved by ``o``."""
    c = getattr(region, "centre", None)
    return region if c is None else replace(region, centre=tuple(float(x) for x in np.add(c, o)))


def embed_arrays(V, F, payload, *, key: str | None = None, params: Params = Params(),
                 progress: Progress = None, store=None) -> tuple[np.ndarray, EmbedReport]:
    """Watermark vertex positions (the paper's embedding, §II.B.3).

    Parameters
    ----------
    V : (n, 3) float — original positions (not modified).
    F : (m, 3) int — triangles.
    payload : (N,) bits — ``params.n_bits`` of them (see :func:`meshmark.payload.parse_hex`).
    key : str, optional — secret key; None is the paper's plain method.
    params : Params

    Returns
    -------
    V_marked : (n, 3) float64 — only positions of marked regions change; vertices at exactly the
        same position (seams) are welded for the embedding and move identically
        (:mod:`meshmark.seams`).
    report : EmbedReport

    ``store``: ``V -> V`` as the output file will hold it (:func:`meshmark.mesh.stored_vertices`:
    float32 coordinates, quantized glTF accessors); the mark is verified on, and the positions
    returned are, what it gives — what a file holds is what the report describes.
    """
    V0, F = check_arrays(V, F)
    o = far_origin(V0)
    if o is not None:
        # marked about the mesh's own centre, the moves added to the input's positions (a vertex
        # that does not move keeps its coordinates bit for bit); centres reported where they lie
        Vc = V0 - o
        cstore = None if store is None else (lambda W: store(V0 + (W - Vc)) - o)
        Wc, report = embed_arrays(Vc, F, payload, key=key, params=params, progress=progress,
                                  store=cstore)
        W = V0 + (Wc - Vc)
        return (W if store is None else store(W)), replace(report, regions=tuple(
            _moved_centre(r, o) for r in report.regions))
    bits = payload_bits(payload, params)
    n1 = int(bits.sum())
    if not np.isfinite(threshold(n1, params.n_bits - n1, 1, params.false_positive_rate)):
        raise MeshmarkError(
            f"a {params.n_bits}-bit payload cannot be detected at the false-positive rate "
            f"{params.false_positive_rate:g} even when every bit reads right: use at least "
            f"{MIN_DETECTABLE_BITS} bits")
    if params.rms_budget[0] is not None:
        return _embed_within_rms(V0, F, payload, key, params, progress, store)
    welded = weld(V0, F)
    if welded.faces.size == 0:
        raise MeshmarkError("mesh has zero surface area (its faces collapse when coincident "
                            "vertices are welded)")
    if not welded.identity:
        wstore = None
        if store is not None:
            # each welded vertex as its first input vertex is stored
            first = np.empty(welded.vertices.shape[0], dtype=np.int64)
            first[welded.index[::-1]] = np.arange(welded.index.size)[::-1]

            def wstore(W):
                return store(welded.unweld(W))[first]
        marked, report = _embed_welded(welded.vertices, welded.faces, payload, key, params, progress,
                                       wstore)
        regions = tuple(replace(r, seed_vertex=welded.input_vertex(r.seed_vertex))
                        for r in report.regions)
        return welded.unweld(marked), replace(report, regions=regions)
    return _embed_welded(V0, F, payload, key, params, progress, store)


#: ``max_rms``: at most this many embeddings, each at the strength the last one's RMS suggests,
#: and none below MIN_STRENGTH (bins pushed by less than 1 % of their width do not survive reading)
RMS_ATTEMPTS = 4


MIN_STRENGTH = 0.01


def _embed_within_rms(V0, F, payload, key, params: Params, progress: Progress, store=None):
    """Embed within the RMS budget (``params.rms_budget``): the RMS surface distance grows about in
    proportion to the strength α (the power map's moves are) over a floor (the guard band's moves
    are not), so an attempt that measures over the budget is repeated at ``α × 0.97 × budget /
    RMS``, later ones where the line through the last two attempts meets 0.97 × budget; the first
    within it is kept, its RMS in the report. The RMS is Metro's to first order
    (:func:`meshmark.metrics.moved_surface_rms`, a few milliseconds), of the positions as stored.
    The budget can only lower α (the default is already the largest the boosts allow). A budget the
    user set is a condition: fails, nothing written, when the mark at the strength the budget allows
    is not found by blind detection or does not fit. The method's default budget is a target: where
    it cannot be met, the mark is written at the strength asked for, the report giving its RMS over
    the budget. A failure at the strength asked for is reported as it is (the budget had no part in
    it)."""
    from meshmark.metrics import moved_surface_rms

    limit, strict = params.rms_budget
    diag = surface_diagonal(V0, F)
    budget = limit * diag
    strength = float(params.strength)
    first = last = None
    for attempt in range(1, RMS_ATTEMPTS + 1):
        if progress and attempt > 1:
            progress(f"embedding within the RMS budget (attempt {attempt}, strength {strength:.3g})")
        p = params.replace(strength=strength, max_rms=None)
        try:
            W, report = embed_arrays(V0, F, payload, key=key, params=p, progress=progress,
                                     store=store)
        except MeshmarkError as exc:
            if attempt == 1:
                raise
            if not strict:
                break
            raise MeshmarkError(
                f"the mark does not fit the RMS budget of {100 * limit:g} % of the "
                f"diagonal: at strength {strength:.3g} {exc}") from None
        rms = moved_surface_rms(V0, W, F)
        report = replace(report, max_rms=limit, rms_distance=rms)
        if rms <= budget:
            return W, report
        first = first or (W, report)
        reached = (f"at strength {strength:.3g} the RMS is "
                   f"{100 * rms / diag:.3g} %")
        # the RMS is about affine in α (the guard band's moves do not scale with it): a secant
        # through the last two attempts, proportional from the first
        if last is None or not rms < last[1]:
            step = strength * 0.97 * budget / rms
        else:
            slope = (last[1] - rms) / (last[0] - strength)
            step = strength - (rms - 0.97 * budget) / slope
        last = (strength, rms)
        strength = min(step, 0.97 * strength)
        if strength < MIN_STRENGTH:
            reached += f"; meeting the budget would need a strength below {MIN_STRENGTH:g}"
            break
    if not strict:
        return first
    raise MeshmarkError(
        f"the mark does not fit the RMS budget of {100 * limit:g} % of the diagonal "
        f"({reached}); nothing written")


def _embed_welded(V0, F, payload, key, params: Params, progress: Progress, store=None):
    bits = payload_bits(payload, params)
    bin_bits = scramble(bits, key)
    if params.method in ("local", "joint"):
        return embed_carriers(V0, F, bits, bin_bits, key, params, progress, store=store)
    return embed_regions(V0, F, bits, bin_bits, key, params, progress, store=store)


# --- extraction and detection ------------------------------------------------------------------------


def extract_arrays(V, F, *, key: str | None = None, params: Params = Params(),
                   progress: Progress = None, until=None) -> Extraction:
    """Blind extraction (eq. 13) from every region of a suspect mesh.

    Besides the regions of the default number of salient points (``partition == 0``), the regions of
    the top n points for every n in ``params.alternative_counts`` are read too, when they differ: a
    crop removes some salient points and can promote others, which changes the Voronoi cells of the
    survivors; one of the alternative partitions often restores them. Detection corrects for every
    region read. The consensus is voted by the default partition only.

    ``until`` (methods "local" and "joint"): a test of an extraction; once the readings before the
    radius scan pass it, the scan is skipped (:func:`meshmark.joint.extract_carriers`).
    """
    V, F = check_arrays(V, F)
    o = far_origin(V)
    if o is not None:
        ext = extract_arrays(V - o, F, key=key, params=params, progress=progress, until=until)
        return replace(ext, regions=tuple(_moved_centre(r, o) for r in ext.regions))
    welded = weld(V, F)     # seams: one surface point, several vertices (meshmark.seams)
    if welded.faces.size == 0:
        raise MeshmarkError("mesh has zero surface area (its faces collapse when coincident "
                            "vertices are welded)")
    V, F = welded.vertices, welded.faces
    _check_readable(V, F, params)
    if params.method in ("local", "joint"):
        ext = extract_carriers(V, F, key, params, progress, until=until)
    else:
        ext = extract_regions(V, F, key, params, progress)
    if welded.identity:
        return ext
    return replace(ext, regions=tuple(replace(r, seed_vertex=welded.input_vertex(r.seed_vertex))
                                      for r in ext.regions))


def _check_readable(V, F, params: Params) -> None:
    """A suspect too small for any carrier of the payload cannot be read at all: say so (an error)
    rather than answer "not detected" from bins too sparse to mean anything. The whole mesh's
    effective vertex count bounds every region's and carrier's."""
    held = whole_capacity(V, F, params)
    if held < params.min_capacity:
        raise MeshmarkError(
            f"mesh too small to read a {params.n_bits}-bit mark: {int(held)} effective vertices, "
            f"a carrier needs at least {params.min_capacity}; nothing could be read")


def decides(payload, params: Params = Params()):
    """The test :func:`extract_arrays` takes as ``until`` when detecting ``payload``: the
    readings so far detect it (:func:`detect_from`)."""
    return lambda ext: detect_from(ext, payload, params).detected


def detect_arrays(V, F, payload, *, key: str | None = None, params: Params = Params(),
                  progress: Progress = None, thorough: bool = False) -> Detection:
    """Is ``payload`` in (V, F)? :func:`detect_from` of :func:`extract_arrays`.

    The radius scan runs only if the readings before it do not already detect the payload (its
    readings could add carriers to the list, never change the decision); ``thorough`` runs it
    whenever the extraction would (every carrier listed, as :func:`extract_arrays` gives)."""
    until = None if thorough else decides(payload, params)
    return detect_from(extract_arrays(V, F, key=key, params=params, progress=progress,
                                      until=until), payload, params)


# --- Mesh-level API ------------------------------------------------------------------------------


def _arrays(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) of a :class:`meshmark.mesh.Mesh`, a ``trimesh.Trimesh`` or a ``(V, F)`` pair."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    if isinstance(mesh, tuple | list) and len(mesh) == 2:
        return np.asarray(mesh[0], dtype=np.float64), np.asarray(mesh[1], dtype=np.int64)
    raise MeshmarkError(f"expected a Mesh, a trimesh.Trimesh or a (V, F) pair, not "
                        f"{type(mesh).__name__}")


def _with_vertices(mesh, V):
    if hasattr(mesh, "with_vertices"):               # meshmark.mesh.Mesh: file structure kept
        return mesh.with_vertices(V)
    if type(mesh).__module__.split(".")[0] == "trimesh":
        out = mesh.copy()                            # visuals, metadata and face order kept
        out.vertices = V
        return out
    return V, np.asarray(mesh[1])


def embed(mesh, payload, *, key: str | None = None, params: Params = Params(),
          progress: Progress = None, target=None):
    """Watermark a mesh; returns ``(marked_mesh, EmbedReport)``, the marked mesh of the type given.

    ``mesh``: a :class:`meshmark.mesh.Mesh` (vertex order, faces, attributes and file structure
    kept for :func:`meshmark.mesh.save_mesh`), a ``trimesh.Trimesh`` (a copy with new vertices; the
    Trimesh should be loaded with ``process=False``, or trimesh may have merged or reordered its
    vertices), or a ``(V, F)`` pair. Only vertex positions change.

    ``target``: the path the marked ``Mesh`` will be saved to (default: the file it was loaded
    from, i.e. its own format): the mark is verified on the positions that file will hold
    (:func:`meshmark.mesh.stored_vertices`), and those are returned.
    """
    V, F = _arrays(mesh)
    store = None
    if isinstance(mesh, Mesh):
        where = target if target is not None else (
            mesh.source.path if mesh.source is not None else None)
        if where is not None:
            def store(W):
                return stored_vertices(mesh.with_vertices(W), where)
    W, report = embed_arrays(V, F, payload, key=key, params=params, progress=progress,
                             store=store)
    return _with_vertices(mesh, W), report


def extract(mesh, *, n_bits: int | None = None, key: str | None = None,
            params: Params = Params(), progress: Progress = None, until=None) -> Extraction:
    """Blind extraction from a mesh (a ``Mesh``, ``trimesh.Trimesh`` or ``(V, F)`` pair; ``until``
    as for :func:`extract_arrays`)."""
    if n_bits is not None and n_bits != params.n_bits:
        params = params.replace(n_bits=n_bits)
    V, F = _arrays(mesh)
    return extract_arrays(V, F, key=key, params=params, progress=progress, until=until)


def detect(mesh, payload, *, key: str | None = None, params: Params = Params(),
           progress: Progress = None, thorough: bool = False) -> Detection:
    """Is ``payload`` in this mesh (a ``Mesh``, ``trimesh.Trimesh`` or ``(V, F)`` pair)? (see
    :func:`detect_arrays`)."""
    V, F = _arrays(mesh)
    return detect_arrays(V, F, payload, key=key, params=params, progress=progress,
                         thorough=thorough)
