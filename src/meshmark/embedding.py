"""Joint embedding: one displacement field that writes the payload into every carrier at once.

Local carriers overlap (a vertex may be in two or three of them), so they cannot be marked one
after another: marking one moves the norms of the others. The embedding here solves them together,
in two levels.

**Per carrier, the norm change.** For each carrier, Cho's in-bin power map (eq. 11–12,
:func:`meshmark.histogram.embed_bits`) gives the norm change ``d_j(v)`` of each of its vertices that
moves every bin mean to its target ½ ± α with the least change — monotone in-bin, so no vertex
leaves its bin, and bins already past their target are left alone.

**Per vertex, the displacement.** A vertex ``v`` in carriers ``j = 1..m`` must change its norm
``|v − o_j|`` by ``d_j``; to first order ``u_j·x = d_j`` with ``u_j`` the unit vector from the
carrier's origin. The displacement of least norm that does so (weighted by the vertex's taper in
each carrier, regularised where two constraints are nearly parallel) is a 3×3 solve per vertex:

    x = (ε·I + Σ t_j u_j u_jᵀ)⁻¹ Σ t_j d_j u_j.

With one carrier this is Cho's radial move; with up to three independent ones it meets all of them
exactly; with more it is their least-squares compromise. This is the least-norm solution of the
joint linear problem restricted to Cho's allocation of each bin's change over its vertices — the
full least-norm problem over bin means (the issue's QP) was prototyped and dropped: its step moved
hundreds of vertices across bin edges, which the power map by construction never does.

**Moves along the surface.** The norm is what the detector reads, but the surface distance (Metro)
and the look of the mesh measure only how far the *surface* moved — a vertex sliding along it
changes its norm, not the shape. So a vertex may move by the step of least cost ``xᵀPx`` that
changes its norm by d, ``P = n nᵀ + τ (I − n nᵀ)`` (n the vertex normal, τ =
``Params.tangent_cost``): a slide costs τ of a move across, the move is ``d·P⁻¹u / (uᵀP⁻¹u)``
(:func:`move_directions`), and τ = 1 is Cho's radial move. Only Cho's global carrier and the
salient/global methods' regions slide: the local carriers' joint steps stay radial, because a
slide moves the local carriers' mean-shift centres more than a move across does. Measured
(docs/crop-carriers.md "Moves along the surface"): with every move sliding at τ = 0.1, method
joint's RMS surface distance halves at the same strength, but fewer local carriers converge on
CAD-like meshes (fandisk 5 → 4, casting 3 → 1) and the crop benchmark lost 34 of 480 crops; with the
global carrier sliding and the local carriers radial, RMS falls by a third to a half and crops
stay as the radial move's. The global carrier's slides are limited to a fraction of the
vertex's smallest triangle height (:func:`clip_slides`, ``SLIDE_FRACTION``), so that no slide flips
a triangle: before the limit, τ = 0.1 flipped 20 of bimba's 17k faces (the radial move: 4), with it
1. The local carriers' radial steps are not held to that limit: clipping their along-surface part
too (it adds to the global carrier's slides) kept 1 of dragon's 3 local carriers from converging in
80 steps; unclipped, all 3 converge in 21, and bimba and casting flip no face. When sliding marks
nothing (a coarse mesh, the moves clipped to the distortion bound),
:func:`meshmark.joint.embed_carriers` embeds again radially.

**Following the geometry: a fixed point.** Moving vertices moves what the extractor measures — each
carrier's mean-shift centre, partner, radius, axis and norm range. So the embedding iterates:
measure every carrier on the current positions (on the analysis surface, the pair fixed point
re-solved from the previous one, exactly as the extractor solves it), push the bins still short of
their target, take a damped step, repeat. On the analysis surface the geometry drifts by a small
fraction of a bin width per step, so a few steps reach a mesh on which every bin of every carrier
reads its bit with margin. (Holding the geometry instead — linearised hard rows for the ball means,
axis and range in a dual solve — was prototyped, checked against finite differences and dropped:
on the raw positions it removed only the linear part of the drift, and on the analysis surface it
is not needed for the pair carriers; see docs/crop-carriers.md.)

**Unpaired carriers' modes are held.** An unpaired carrier is a mean-shift fixed point ``c`` of
``B(c, R)`` at a radius of the embedder's choice, and some are ill-conditioned: on a ridge or a
tube the shift contracts by only 0.9–0.97 per step along one direction, so a small change of the
ball's mean moves the fixed point by ``‖(I − ∂m/∂c)⁻¹‖`` = 10–30 times as much. Chased alone,
dragon's four such carriers drifted by 0.7–4.5 % of R over the steps (a bin is ~1 % of R wide),
their bins never settled, and they were dropped (a whole round repeated without them). So each
joint step also keeps every unpaired carrier's tapered ball mean where it is to first order
(:func:`mean_rows`: ``Σ_v J_v x_v = 0``, the rim band's weight change included) by the least
change to the per-vertex step in its own metric (:func:`solve_step` ``holds``: mostly along the
surface, where the bin rows leave a vertex free). The drift halves (dragon 0.7–4.5 % → 0.3–2.8 %),
dragon keeps 10 carriers instead of 8, bunny needs 26 steps instead of 52 (docs/crop-carriers.md
"Held modes"). Holding the pair carriers' two balls as well was measured and not kept: bimba's
RMS distance rose by 60 %.

**With Cho's global carrier (method "joint"): coarse before fine.** The global carrier's bins are
shells about the centroid some 3× wider than a local carrier's, and its push moves vertices by
about one *local* bin width; pushed together from the start, every global step scrambled the local
bins (measured on spot_9511v: after 14 steps no local carrier converged, all 5 dropped). So the
global carrier is marked first, alone, by Cho's fixed point (the original re-marked with the centre
and range measured on the last marked mesh, as the global method does — accumulating pushes instead
cost 33 % more RMS distortion), until every bin reads with margin ``GLOBAL_MARGIN``; then the local
carriers are pushed while the global one is *held* (bins the local moves take below
``GLOBAL_HOLD`` of its target are pushed back there, one more row in the per-vertex solve, weighted
1 − the local taper so that a local carrier's own vertices are left to it). Measured
(spot): all 5 local carriers converge, RMS surface distance 0.053 % of the diagonal against 0.051 %
for the global carrier alone. Two whole-problem alternatives were prototyped this way and dropped:
the least-norm displacement over all bin means (mobility-weighted by ``4ρ̃(1−ρ̃)``; its linear
steps pushed ρ̃ outside [0, 1] and crossed bin edges, and not even the global carrier converged),
and one amplitude per bin over Cho's pushes, cross-effects solved (local carriers still dropped).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from meshmark.balls import ball, mode_fixed_point, pair_fixed_point
from meshmark.carriers import Carrier, local_carrier
from meshmark.histogram import BinReading, embed_bits, read_bits
from meshmark.mesh import component_labels
from meshmark.smoothing import Smoother, analysis_surface
from meshmark.surface import Geometry, geometry, vertex_areas_normals

#: Method "joint": the global carrier counts as marked when every bin reads with this margin
#: (Cho's fixed point leaves some bins short of the full target, as the global method does;
#: its extraction reads them right), and while the local carriers are pushed its bins are held
#: at GLOBAL_HOLD of the target.
GLOBAL_MARGIN = 0.5
GLOBAL_HOLD = 0.6
#: At most this many of Cho's fixed-point steps for the global carrier before the local ones start.
GLOBAL_STEPS = 8


@dataclass(frozen=True)
class CarrierSpec:
    """Where a local carrier is, in a form that can be found again after the mesh moves: its pair
    fixed point ``(c, c', R)``, and the reach its bins are read over (× R,
    :func:`meshmark.carriers.local_carrier`). ``paired`` False: an *unpaired* carrier, a mean-shift
    fixed point ``c`` of ``B(c, R)`` at a radius R the embedder chose, which only the radius scan
    finds again (:mod:`meshmark.scan`; ``partner`` is then ``centre``)."""

    centre: np.ndarray
    partner: np.ndarray
    radius: float
    reach: float = 1.0
    paired: bool = True


def measure(geom: Geometry, spec: CarrierSpec, *, gamma: float, beta: float, taper_start: float,
            range_quantiles) -> tuple[Carrier | None, CarrierSpec]:
    """The carrier ``spec`` describes, measured on ``geom`` (the pair fixed point re-solved from the
    spec's, as the extractor would find it; an unpaired carrier's mean-shift fixed point re-solved
    at its radius, as the radius scan converges it). Returns ``(None, spec)`` when it is lost."""
    if not spec.paired:
        c = mode_fixed_point(geom, spec.centre, spec.radius, taper_start=taper_start)[0]
        if not np.all(np.isfinite(c)):
            return None, spec
        car = local_carrier(geom, c, c, spec.radius, taper_start=taper_start,
                            range_quantiles=range_quantiles)
        return car, CarrierSpec(c, c, spec.radius, 1.0, paired=False)
    # Newton from the previous fixed point, nearby (as the extractor finishes a proxy pair, with
    # two plain shifts first): plain shifts alone crawl there, 20 of them cost 4× the solve
    c, p, R, ok = pair_fixed_point(geom, spec.centre, spec.partner, gamma=gamma, beta=beta,
                                   taper_start=taper_start, plain=2, iters=40)
    if not ok[0]:
        return None, spec
    car = local_carrier(geom, c[0], p[0], float(R[0]), taper_start=taper_start,
                        range_quantiles=range_quantiles, reach=spec.reach)
    return car, CarrierSpec(c[0], p[0], float(R[0]), spec.reach)


def read_carrier(V, car: Carrier, n_bits: int, *, min_count: float, variant: str,
                 strength: float) -> BinReading:
    """The bins of one carrier (eq. 13), no resynchronisation."""
    return read_bits(car.norms(V), n_bits, rho_range=car.rho_range, weights=car.weights,
                     min_count=min_count, variant=variant, strength=strength)


def move_directions(u, normals, tangent_cost: float) -> np.ndarray:
    """Per vertex, the move ``w`` with ``u·w = 1`` of least cost ``wᵀPw``,
    ``P = n nᵀ + τ (I − n nᵀ)`` (n the unit vertex normal, τ = ``tangent_cost``):
    ``w = P⁻¹u / (uᵀP⁻¹u)``. Changing a vertex's norm from the carrier's origin by δ moves it by
    ``δ·w``.

    Why: Cho's radial move ``δ·u`` changes the surface by ``(n·u) δ`` across it and slides the rest
    along it. The detector reads vertex norms, which a slide changes as much as a move across;
    the surface distance (Metro's RMS and Hausdorff distance) and the face normals — what a viewer
    sees — measure mostly the move across. τ < 1 makes the across part dearer, so the move turns
    along the surface (τ → 0: all along it, where ``u`` is not normal to the surface). Measured
    with method joint on six shared meshes (docs/crop-carriers.md "Moves along the surface"): at
    τ = 0.1 the RMS halves at the same α, the correlations after noise, smoothing, quantization and
    simplification about as before. Slides are bounded: ``|w| ≤ (1 + τ) / (2√τ)`` (1.74 at
    τ = 0.1). A vertex with no normal (isolated) moves radially. ``tangent_cost`` 1 returns ``u``.
    """
    u = np.asarray(u, dtype=np.float64)
    if tangent_cost == 1.0:
        return u
    n = np.asarray(normals, dtype=np.float64)
    un = np.einsum("ij,ij->i", u, n)
    pinv_u = un[:, None] * n + (u - un[:, None] * n) / tangent_cost  # P⁻¹u (n unit or 0)
    return pinv_u / np.einsum("ij,ij->i", u, pinv_u)[:, None]


def mean_rows(geom: Geometry, c, R: float, taper_start: float):
    """``(vertices, J (r, 3, 3))``: the first-order change of the tapered ball mean ``m`` of
    ``B(c, R)`` per vertex displacement, ``δm = Σ_v J_v δv_v`` (weights ``w = a·τ(|v − c|/R)``:
    ``J_v = (w_v I + (v_v − m) ⊗ ∂w_v/∂v_v) / Σw``; the vertex areas held)."""
    idx = ball(geom, np.asarray(c, dtype=np.float64), R)
    P = geom.V[idx] - c
    d = np.linalg.norm(P, axis=1)
    s_ = d / R
    a = geom.area[idx]
    band = s_ > taper_start
    tau = np.where(band, (1.0 - s_) / (1.0 - taper_start), 1.0)
    w = a * tau
    W = w.sum()
    m = (w[:, None] * P).sum(0) / W
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(band[:, None], (-a / ((1.0 - taper_start) * R))[:, None]
                     * P / np.where(d > 0, d, 1.0)[:, None], 0.0)
    J = (w[:, None, None] * np.eye(3) + (P - m)[:, :, None] * g[:, None, :]) / W
    return idx, J


def _sorted_union(n: int, index_arrays) -> np.ndarray:
    """The distinct vertex indices (in ``[0, n)``) of ``index_arrays``, ascending: what
    ``np.unique`` of their concatenation returns, by a mask — on igea4x (2.1M vertices) the
    hash-based ``np.unique`` of each step's index arrays took 248 s of a 1 660 s embedding."""
    mask = np.zeros(n, bool)
    for idx in index_arrays:
        mask[np.asarray(idx, dtype=np.int64)] = True
    return np.flatnonzero(mask)


@njit(cache=True)
def _accumulate(M, b, at, u, t, d):
    """``M[at] += t u uᵀ``, ``b[at] += t d u`` row by row (``at`` distinct), in one pass."""
    for r in range(at.size):
        v = at[r]
        for i in range(3):
            ti = t[r] * u[r, i]
            for j in range(3):
                M[v, i, j] += ti * u[r, j]
            b[v, i] += (t[r] * d[r]) * u[r, i]


@njit(cache=True)
def _sym3_inverse(M):
    """Inverses of symmetric positive definite 3×3 matrices (n, 3, 3) by their cofactors — 50×
    ``np.linalg.inv``'s batched LU on igea's 134k vertices (0.066 s → 0.0012 s a step); ``M ⪰ εI``
    here, so no pivoting is needed (residual ``|M·M⁻¹ − I|`` 2e-11 on random ones of condition
    1e5)."""
    out = np.empty_like(M)
    for k in range(M.shape[0]):
        a, b, c = M[k, 0, 0], M[k, 0, 1], M[k, 0, 2]
        d, e, f = M[k, 1, 1], M[k, 1, 2], M[k, 2, 2]
        A = d * f - e * e
        B = c * e - b * f
        C = b * e - c * d
        s = 1.0 / (a * A + b * B + c * C)
        out[k, 0, 0] = A * s
        out[k, 0, 1] = out[k, 1, 0] = B * s
        out[k, 0, 2] = out[k, 2, 0] = C * s
        out[k, 1, 1] = (a * f - c * c) * s
        out[k, 1, 2] = out[k, 2, 1] = (b * c - a * e) * s
        out[k, 2, 2] = (a * d - b * b) * s
    return out


@njit(cache=True)
def _apply3(Minv, b):
    """``Minv[k] @ b[k]`` for every row."""
    x = np.empty_like(b)
    for k in range(b.shape[0]):
        for i in range(3):
            x[k, i] = Minv[k, i, 0] * b[k, 0] + Minv[k, i, 1] * b[k, 1] + Minv[k, i, 2] * b[k, 2]
    return x


def solve_step(n, pushes, *, eps: float = 0.02, holds=()) -> np.ndarray:
    """One linearised joint step (module doc): the per-vertex least-norm displacement.

    ``pushes``: ``(vertices, u (r,3), d (r,), t (r,))`` per carrier. Minimises
    ``Σ_v [Σ_j t_j (u_j·x_v − d_j)² + ε |x_v|²]``, a 3×3 solve per vertex:
    ``x = (εI + Σ t u uᵀ)⁻¹ Σ t d u`` (with one carrier Cho's radial move, damped by ``ε``).
    ``holds``: ``(vertices, J (r, 3, 3))`` per held ball mean (:func:`mean_rows`); then ``x`` is
    the least change to that step, in each vertex's metric ``M_v = εI + Σ t u uᵀ``, for which
    ``Σ_v J_v x_v = 0`` for every hold: ``x − M⁻¹Aᵀλ`` with ``(A M⁻¹ Aᵀ) λ = A x`` (a 3k × 3k
    solve for k holds). Returns (n, 3).
    """
    # Only the vertices some carrier pushes or holds are solved for: elsewhere M = εI and no push,
    # so x = 0 and M⁻¹ = I/ε exactly (most of a large mesh lies in no local carrier: the 3×3
    # inverses of all of igea's vertices took ~0.1 s a step). Per vertex the same solve as before.
    touched = _sorted_union(n, [p[0] for p in pushes] + [h[0] for h in holds])
    M = np.broadcast_to(eps * np.eye(3), (touched.size, 3, 3)).copy()
    bvec = np.zeros((touched.size, 3))
    for idx, u, d, t in pushes:
        _accumulate(M, bvec, np.searchsorted(touched, idx), np.ascontiguousarray(u, np.float64),
                    np.ascontiguousarray(t, np.float64), np.ascontiguousarray(d, np.float64))
    Minv = _sym3_inverse(M)
    x = _apply3(Minv, bvec)
    x_all = np.zeros((n, 3))
    if not holds:
        x_all[touched] = x
        return x_all
    # hold rows: Σ_v J_v x_v = 0 for every held ball mean, the least M-norm change to x
    # (x ← x − M⁻¹ Aᵀ λ, (A M⁻¹ Aᵀ) λ = A x)
    k = len(holds)
    G = np.zeros((3 * k, 3 * k))
    r = np.zeros(3 * k)
    Q = []
    for j, (idx, J) in enumerate(holds):
        at = np.searchsorted(touched, idx)
        Q.append(np.einsum("vij,vkj->vik", Minv[at], J))    # M⁻¹ Jᵀ, (r, 3, 3)
        r[3 * j:3 * j + 3] = np.einsum("vij,vj->i", J, x[at])
    # M⁻¹Aᵀ on the held balls' vertices only (a dense (n, 3, 3k) would be 1 GB at 2M vertices)
    support = _sorted_union(n, [idx for idx, _ in holds])
    dense = np.zeros((support.size, 3, 3 * k))
    at = [np.searchsorted(support, idx) for idx, _ in holds]
    for j in range(k):
        dense[at[j], :, 3 * j:3 * j + 3] += Q[j]
    for j, (_, J) in enumerate(holds):
        G[3 * j:3 * j + 3] = np.einsum("vij,vjk->ik", J, dense[at[j]])
    lam = np.linalg.lstsq(G, r, rcond=1e-10)[0]
    x[np.searchsorted(touched, support)] -= np.einsum("nik,k->ni", dense, lam)
    x_all[touched] = x
    return x_all


#: A vertex slides along the surface at most this fraction of its smallest incident triangle
#: height (the distance to the opposite edge), so that slides never flip a triangle: two corners
#: sliding towards each other close at most 2 × 0.3 of the height. The move across the surface is
#: not limited (it tilts a triangle, it does not flip it).
SLIDE_FRACTION = 0.3


def slide_limits(V0, F, fraction: float = SLIDE_FRACTION) -> np.ndarray:
    """Per vertex, ``fraction`` × the smallest height of its incident triangles in V0 (inf for a
    vertex of no face): how far :func:`clip_slides` lets it slide along the surface."""
    V0 = np.asarray(V0, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    out = np.full(len(V0), np.inf)
    if F.size == 0:
        return out
    P = V0[F]                                                   # (m, 3, 3)
    twice_area = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    for corner in range(3):
        a, b = P[:, (corner + 1) % 3], P[:, (corner + 2) % 3]
        opposite = np.linalg.norm(b - a, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            height = np.where(opposite > 0, twice_area / np.where(opposite > 0, opposite, 1.0), 0.0)
        np.minimum.at(out, F[:, corner], height)
    return fraction * out


def clip_slides(V, V0, normals, limits) -> np.ndarray:
    """``V`` with each vertex's displacement from ``V0`` split into its parts across the surface
    (along the vertex normal of V0) and along it, the part along shortened to ``limits``
    (:func:`slide_limits`)."""
    d = V - V0
    across = np.einsum("ij,ij->i", d, normals)[:, None] * normals
    over, slide = _shortened(d - across, limits)
    if over is None:
        return V
    V = V.copy()
    V[over] = V0[over] + across[over] + slide
    return V


def _shortened(d, limit):
    """``(over, rows)``: the rows of ``d`` longer than ``limit`` (scalar or per row) and those rows
    scaled down to it; ``(None, None)`` when none is longer. Only those rows change, so the
    callers leave every other position exactly as it was."""
    n = np.linalg.norm(d, axis=1)
    over = n > limit
    if not over.any():
        return None, None
    return over, d[over] * (np.broadcast_to(limit, n.shape)[over] / n[over])[:, None]


def clip_moves(V, V0, limit: float | None) -> np.ndarray:
    """``V`` with every vertex's displacement from ``V0`` shortened to at most ``limit``.

    The distortion bound (``Params.max_distortion``): the largest vertex displacement bounds the
    Hausdorff distance between the two surfaces — a point ``Σ bᵢvᵢ'`` of a marked triangle lies
    within ``Σ bᵢ|vᵢ' − vᵢ| ≤ limit`` of the point ``Σ bᵢvᵢ`` of the original one, and conversely —
    so clipping every step of the embedding to it bounds what Metro measures, by construction.
    ``None``: no bound.
    """
    if limit is None:
        return V
    over, d = _shortened(V - V0, limit)
    if over is None:
        return V
    V = V.copy()
    V[over] = V0[over] + d
    return V


def push(V, car: Carrier, bin_bits, strength, *, min_count: float, variant: str,
         guard: float = 0.0):
    """Norm changes that bring ``car``'s bins to their targets (eq. 11–12) from positions V, every
    norm kept ``guard`` × the bin width inside its bin (:func:`meshmark.histogram.embed_bits`)."""
    rho = car.norms(V)
    rho_new, _ = embed_bits(rho, bin_bits, strength, rho_range=car.rho_range, weights=car.weights,
                            min_count=min_count, variant=variant, guard=guard)
    d = rho_new - rho
    with np.errstate(invalid="ignore", divide="ignore"):
        u = (V[car.vertices] - car.origin) / np.where(rho > 0, rho, 1.0)[:, None]
    return d, u


@dataclass(frozen=True)
class LocalEmbedding:
    """What :func:`embed_local` reached: positions, the carriers kept (as measured on them), how
    many were dropped, and the joint steps taken over all rounds."""

    V: np.ndarray
    specs: tuple[CarrierSpec, ...]
    dropped: int
    steps: int
    geom: Geometry | None = None    # the analysis-surface geometry of V (what the extractor sees)


def _signed_margins(reading: BinReading, bin_bits) -> np.ndarray:
    """Per readable bin, its margin towards the embedded bit (≥ 1 at the target)."""
    m = np.where(bin_bits == 1, reading.margin, -reading.margin)
    return m[~reading.erased]


#: The local phase also ends when every local carrier reads with margin and the global carrier's
#: worst margin has gained less than STALL_GAIN over the last STALL_STEPS steps: where the distortion
#: bound clips its vertices it cannot reach GLOBAL_MARGIN (bunny: stuck at 0.44 from the 12th step,
#: and the loop ran 6 more steps to its budget moving nothing that mattered).
STALL_STEPS = 3
STALL_GAIN = 0.01


def _stalled(history) -> bool:
    return len(history) > STALL_STEPS and history[-1] - history[-1 - STALL_STEPS] < STALL_GAIN


def embed_local(V0, F, bin_bits, specs, *, strength: float, min_count: float, variant: str = "mean",
                gamma: float = 1.0, beta: float = 1.0, taper_start: float = 0.7,
                range_quantiles=(0.02, 0.9), smoothing: float = 1.0, max_steps: int = 14,
                accept: float = 0.5, rounds: int = 3, eps: float = 0.02,
                damping: float = 0.7, geom0: Geometry | None = None, max_move: float | None = None,
                global_carrier: Callable[[np.ndarray], Carrier] | None = None,
                global_strength: float | None = None,
                smoother: Smoother | None = None, tangent_cost: float = 1.0,
                guard: float = 0.0, trace: list | None = None, hold_unpaired: bool = True,
                progress: Callable[[str], None] | None = None) -> LocalEmbedding:
    """Write ``bin_bits`` into every local carrier of ``specs`` jointly (module doc).

    Steps: measure every carrier on the current positions (pair fixed point re-solved), stop when
    every readable bin of every carrier reads its bit with margin ≥ 0.95, else push the bins still
    short (Cho's power map), solve one joint step and take ``damping`` of it, repeat
    (``max_steps``).
    A carrier whose bins do not all reach ``accept`` by then (its fixed point drifts, or its
    demands conflict with its neighbours') is dropped and the others are marked again from the
    original positions, so that no distortion is spent on a carrier nobody will read (``rounds``).
    ``geom0``: the analysis-surface geometry of V0 if the caller has it (every round starts there);
    ``smoother``: the :class:`meshmark.smoothing.Smoother` it was computed with, to go on with.
    ``max_move``: every step is clipped to this largest vertex displacement from V0
    (:func:`clip_moves`); the following steps push the bins that clipping left short with the
    other vertices.

    ``global_carrier``: when given, ``global_carrier(V)`` measures Cho's whole-mesh carrier on
    positions V (method ``joint``), marked first at ``global_strength`` by Cho's fixed point (at
    most ``GLOBAL_STEPS``, until every bin reads with margin ``GLOBAL_MARGIN``; if it cycles, as
    many steps pushing the marked mesh's short bins to the hold, still alone), then held at
    ``GLOBAL_HOLD`` of its target in the local carriers' per-vertex solves, on the vertices outside
    them (module doc). The loop stops when every local bin reads with margin 0.95 and every global
    one with ``GLOBAL_MARGIN`` (or the global margin has stalled, ``STALL_STEPS``). The global
    carrier is never dropped. ``tangent_cost``: how the global carrier's moves turn along the surface
    (:func:`move_directions`, the normals of V0, its steps clipped to the slide limits; 1: radial);
    the local carriers' joint steps are radial and not slide-clipped (module doc).
    ``guard``: every push keeps the norms this × the bin width inside their bins (the guard band,
    :func:`meshmark.histogram.embed_bits`; ``Params.bin_guard``). ``hold_unpaired``: every step
    keeps the unpaired carriers' ball means where they are (module doc). ``progress(stage)`` is
    told each step.
    """
    V0 = np.asarray(V0, dtype=np.float64)
    # one symbolic factorisation of the smoothing step for every step of every round
    if smoother is None or not smoother.serves(F, len(V0), smoothing):
        smoother = Smoother(F, len(V0), smoothing)
    labels = component_labels(F, len(V0))   # the faces' components, for every step's diagonal
    # the surface's normals, for the global carrier's moves along it: those of V0, for every step
    # (a step moves a vertex by a small fraction of an edge, its normal by a fraction of a degree)
    sliding = global_carrier is not None and tangent_cost != 1.0
    normals = vertex_areas_normals(V0, F)[1] if sliding else None
    slides = None if normals is None else slide_limits(V0, F)

    def bounded(V, global_step: bool = False):
        """A step's positions within the distortion bound and, for the global carrier's sliding
        steps, the slide limits."""
        if global_step and sliding:
            V = clip_slides(V, V0, normals, slides)
        return clip_moves(V, V0, max_move)
    if geom0 is None:
        geom0 = geometry(analysis_surface(V0, F, smoothing, smoother=smoother), F, labels=labels)
    bin_bits = np.asarray(bin_bits)
    n_bits = bin_bits.size
    kw = dict(gamma=gamma, beta=beta, taper_start=taper_start, range_quantiles=range_quantiles)
    active = list(specs)
    dropped = 0
    total_steps = 0
    result = None
    for _ in range(rounds):
        if not active and global_carrier is None:
            break
        V = V0.copy()
        cur = list(active)
        global_done = global_carrier is None
        budget = max_steps
        cars, worst, geom = [None] * len(cur), [-np.inf] * len(cur), geom0
        held = []  # the global carrier's worst margin at each step of the local phase
        for step in range(max_steps + GLOBAL_STEPS + 1):
            if progress:
                what = "the global carrier" if not global_done else f"{len(cur)} local carriers"
                progress(f"embedding {what}: step {total_steps + 1}")
            gcar, gworst = None, np.inf
            if global_carrier is not None:
                gcar = global_carrier(V)
                gread = read_carrier(V, gcar, n_bits, min_count=min_count, variant=variant,
                                     strength=global_strength)
                sm = _signed_margins(gread, bin_bits)
                gworst = float(sm.min()) if sm.size else -np.inf
            # Coarse before fine: the global carrier's push moves vertices by about one local bin
            # width, so while it is still large the local bins are not pushed (their linearised
            # rows would be meaningless); once it reads with margin, its corrections are small.
            if not global_done and (gworst >= GLOBAL_MARGIN or step >= 2 * GLOBAL_STEPS):
                global_done = True
                budget = step + max_steps  # the local carriers get their full budget from here
            if global_done:
                # the local carriers are measured only from here: while the global one is marked
                # alone they are not pushed (measuring them cost an analysis surface per step);
                # their fixed points are then re-solved from the chosen ones, nearby
                geom = geom0 if step == 0 else geometry(
                    analysis_surface(V, F, smoothing, smoother=smoother), F, labels=labels)
                cars, worst = [], []
                for i, s in enumerate(cur):
                    car, cur[i] = measure(geom, s, **kw)
                    cars.append(car)
                    if car is None or car.vertices.size == 0:
                        worst.append(-np.inf)
                        continue
                    r = read_carrier(V, car, n_bits, min_count=min_count, variant=variant,
                                     strength=strength)
                    sm = _signed_margins(r, bin_bits)
                    worst.append(float(sm.min()) if sm.size else -np.inf)
            if trace is not None:  # per step: the global carrier's worst margin, the locals'
                trace.append((gworst, tuple(worst)))
            if global_done:
                held.append(gworst)
            if global_done and min(worst, default=np.inf) >= 0.95 and (
                    gworst >= GLOBAL_MARGIN or _stalled(held)) or step == budget:
                break
            if not global_done and step < GLOBAL_STEPS:
                # the global carrier alone: Cho's fixed point — the original marked again with the
                # centre and range measured on the last marked mesh (as the global method does);
                # pushing the marked mesh again instead piled the steps up (spot: RMS +33 %)
                d, u = push(V0, gcar, bin_bits, global_strength, min_count=0.6 * min_count,
                            variant=variant, guard=guard)
                V = V0.copy()
                V[gcar.vertices] += d[:, None] * move_directions(
                    u, None if normals is None else normals[gcar.vertices], tangent_cost)
                V = bounded(V, global_step=True)
                total_steps += 1
                continue
            # Cho's fixed point can cycle on a small mesh (2.6k vertices: the margin went −2.0,
            # −1.1, −1.9, −0.9 … for 8 steps); then, until the global phase ends, the step below
            # runs with no local carrier: the marked mesh's short global bins pushed to the hold.
            # (On the seven shared meshes the fixed point reached the margin in 2–4 steps.)
            live = [(car, strength) for car, w in zip(cars, worst, strict=True)
                    if global_done and car is not None and np.isfinite(w)]
            if gcar is not None:
                # held, not pushed again: bins that the local carriers' moves took below
                # GLOBAL_HOLD of the target are brought back there, the others left alone
                live.append((gcar, GLOBAL_HOLD * global_strength))
            # Where a local carrier holds a vertex, the global carrier's hold leaves it to the local
            # one (weight 1 − the local taper): both demands on one vertex are nearly parallel
            # where the carrier's origin lies towards the centroid, and meeting both there drove
            # the two apart (bimba: the global margin fell from 0.5 to −0.6 while one local
            # carrier was pushed, HD 0.85 %); the global bins are held by the other vertices.
            cover = np.zeros(len(V))
            for car, _ in live:
                if car is not gcar:
                    np.maximum.at(cover, car.vertices, car.taper)
            pushes = []
            for car, a in live:
                d, u = push(V, car, bin_bits, a, min_count=0.6 * min_count, variant=variant,
                            guard=guard)
                t = car.taper if car.taper is not None else 1.0 - cover[car.vertices]
                pushes.append((car.vertices, u, d, t))
            # an unpaired carrier's mode held where it is (its ball mean's first-order change
            # kept at 0, module doc): the chase alone let ill-conditioned modes drift
            holds = [mean_rows(geom, s.centre, s.radius, taper_start)
                     for car, s, w in zip(cars, cur, worst, strict=True)
                     if hold_unpaired and global_done and not s.paired and car is not None
                     and np.isfinite(w)]
            x = solve_step(len(V), pushes, eps=eps, holds=holds)
            # a damped step: overlapping carriers' full steps overshoot each other and can cycle
            # (measured on bunny and spot: full steps left 1 of 4 and 2 of 5 carriers unconverged
            # after 10 steps, 0.7 × the step none)
            V = bounded(V + damping * x)
            total_steps += 1
        ok = [w >= accept for w in worst]
        result = LocalEmbedding(
            V=V, specs=tuple(s for s, k in zip(cur, ok, strict=True) if k),
            dropped=dropped + len(ok) - sum(ok), steps=total_steps, geom=geom)
        if all(ok) or not ok:
            break
        dropped += len(ok) - sum(ok)
        active = [s for s, k in zip(active, ok, strict=True) if k]
    if result is None or (not result.specs and global_carrier is None):
        return LocalEmbedding(V=V0.copy(), specs=(), dropped=len(specs), steps=total_steps,
                              geom=geom0)
    return result


# --- what an embedding reports (every method) -------------------------------------------------


@dataclass(frozen=True)
class RegionReport:
    id: int
    seed_vertex: int
    n_vertices: int
    marked: bool
    bits_read_back: int       # bins of the final marked mesh that read their embedded bit
    erasures: int             # bins too sparse to carry a bit (neither read nor counted as errors)
    errors: int               # bins read, but not as embedded
    kind: str = "region"      # "region" (salient / global methods), "global" or "local" (joint)
    centre: tuple | None = None   # local carriers: the mean-shift centre and radius
    radius: float | None = None
    reach: float | None = None    # local carriers: the reading ball, × radius (Params.local_reach)
    paired: bool | None = None    # local carriers: False if only the radius scan finds it


@dataclass(frozen=True)
class EmbedReport:
    """What embedding did, and what the marked mesh reads back (the extractor run on it)."""

    method: str
    n_bits: int
    strength: float
    payload: str              # hex
    passes: int
    regions: tuple[RegionReport, ...]
    max_displacement: float
    bbox_diagonal: float
    n_tried: int | None = None  # local / joint: carriers embedded (reported: those that read back)
    max_distortion: float | None = None  # the bound (fraction of the diagonal) it was embedded under
    max_rms: float | None = None         # the RMS budget (fraction of the diagonal), if one was set
    rms_distance: float | None = None    # Metro's RMS surface distance reached (with a budget)
    tangent_cost: float = 1.0            # how the moves turned along the surface (1: radial)

    @property
    def n_regions(self) -> int:
        return len(self.regions)

    @property
    def n_marked_regions(self) -> int:
        return sum(r.marked for r in self.regions)

    @property
    def all_bits_read_back(self) -> bool:
        return all(r.errors == 0 for r in self.regions if r.marked)

    def to_dict(self) -> dict:
        return {
            "method": self.method, "n_bits": self.n_bits, "strength": self.strength,
            "payload": self.payload, "passes": self.passes, "n_regions": self.n_regions,
            "n_marked_regions": self.n_marked_regions,
            "all_bits_read_back": self.all_bits_read_back,
            "max_displacement": self.max_displacement,
            "max_displacement_relative": self.max_displacement / self.bbox_diagonal,
            "bbox_diagonal": self.bbox_diagonal,
            "max_distortion": self.max_distortion,
            "max_rms": self.max_rms,
            "tangent_cost": self.tangent_cost,
            "rms_distance_relative": (None if self.rms_distance is None
                                      else self.rms_distance / self.bbox_diagonal),
            "n_tried": self.n_tried if self.n_tried is not None else self.n_regions,
            "regions": [r.__dict__.copy() for r in self.regions],
        }
