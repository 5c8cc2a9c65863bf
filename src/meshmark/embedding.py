"""Joint embedding: one displacement field that writes the payload into every carrier at once.

Carriers overlap (every vertex is in the global carrier, many in two or three local ones), so they
cannot be marked one after another: marking one moves the norms of the others. The embedding here
solves them together, in two levels.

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

**Holding the geometry: a fixed point.** Moving vertices moves what the extractor measures — each
local carrier's mean-shift centre, partner and radius, the global centroid, every norm range. So
the embedding iterates: measure every carrier on the current positions (the pair fixed point
re-solved from the previous one, exactly as the extractor solves it), push the bins still short
of their target, repeat. The geometry drifts by a small fraction of a bin width per round and the
pushes shrink, so a few rounds reach a mesh on which every bin of every carrier reads its bit with
margin — measured by the same code the detector runs (:mod:`meshmark.detection`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmark.carriers import (
    Carrier,
    Geometry,
    analysis_surface,
    ball,
    geometry,
    global_carrier,
    local_carrier,
    pair_fixed_point,
    tail_weights,
)
from meshmark.histogram import BinReading, embed_bits, read_bits


@dataclass(frozen=True)
class CarrierSpec:
    """Where a carrier is, in a form that can be found again after the mesh moves.

    ``kind`` "global" needs nothing else; "local" holds the pair fixed point ``(c, c', R)``.
    """

    kind: str
    centre: np.ndarray | None = None
    partner: np.ndarray | None = None
    radius: float = float("inf")


def measure(geom: Geometry, spec: CarrierSpec, *, gamma: float, beta: float, taper_start: float,
            range_quantiles) -> tuple[Carrier | None, CarrierSpec]:
    """The carrier ``spec`` describes, measured on ``geom`` (the pair fixed point re-solved from the
    spec's, as the extractor would find it). Returns ``(None, spec)`` when the pair is lost."""
    if spec.kind == "global":
        return global_carrier(geom, range_quantiles), spec
    c, p, R, ok = pair_fixed_point(geom, spec.centre, spec.partner, gamma=gamma, beta=beta,
                                   taper_start=taper_start)
    if not ok[0]:
        return None, spec
    car = local_carrier(geom, c[0], p[0], float(R[0]), taper_start=taper_start,
                        range_quantiles=range_quantiles)
    return car, CarrierSpec("local", c[0], p[0], float(R[0]))


def read_carrier(V, car: Carrier, n_bits: int, *, min_count: float, variant: str,
                 strength: float) -> BinReading:
    """The bins of one carrier (eq. 13), no resynchronisation."""
    return read_bits(car.norms(V), n_bits, rho_range=car.rho_range, weights=car.weights,
                     min_count=min_count, variant=variant, strength=strength)


def hold_rows(geom: Geometry, c, R: float, taper_start: float):
    """Linearised motion of the tapered ball mean ``m(c, R)`` (the mean shift's map) under vertex
    displacements x: ``δm = Σ_k B_k x_k``. Returns ``(vertices, B (r, 3, 3))``.

    Three terms, all first order: the positions themselves (``a_k τ_k / W``), the taper weights of
    vertices in the rim band (``τ'`` along ``∇s``), and the lumped areas of every face touching the
    ball (``∂a_f/∂v_k = ½ n̂_f × e_k``, ``e_k`` the edge opposite k) — the last is what dominates:
    measured on the bunny, holding the positions alone left the ball mean moving as much as before.
    """
    V, F = geom.V, geom.F
    c = np.asarray(c, dtype=np.float64)
    idx = ball(geom, c, R)
    n = V.shape[0]
    s = np.linalg.norm(V[idx] - c, axis=1) / R
    tau = np.clip(np.where(s <= taper_start, 1.0, (1.0 - s) / (1.0 - taper_start)), 0.0, 1.0)
    band = (s > taper_start) & (s < 1.0)
    a = geom.area[idx]
    W = float((a * tau).sum())
    if W <= 0:
        return np.empty(0, np.int64), np.empty((0, 3, 3))
    m = (a * tau) @ V[idx] / W
    tau_all = np.zeros(n)
    tau_all[idx] = tau
    # faces touching the ball: their areas enter the weights of its vertices
    touch = np.flatnonzero((tau_all[F] > 0).any(axis=1))
    Ft = F[touch]
    P = V[Ft]                                              # (t, 3 corners, 3)
    nf = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    ln = np.linalg.norm(nf, axis=1)
    nhat = nf / np.where(ln > 0, ln, 1.0)[:, None]
    q = (tau_all[Ft][:, :, None] * (P - m)).sum(1) / (3.0 * W)   # (t, 3)
    B = np.zeros((n, 3, 3))
    for k in range(3):
        e = P[:, (k + 2) % 3] - P[:, (k + 1) % 3]
        g = 0.5 * np.cross(nhat, e)                         # ∂a_f/∂v_k
        np.add.at(B, Ft[:, k], q[:, :, None] * g[:, None, :])
    B[idx] += (a * tau / W)[:, None, None] * np.eye(3)
    if band.any():
        bi = idx[band]
        d = V[bi] - c
        grad = d / (np.linalg.norm(d, axis=1) * R)[:, None]
        coef = a[band] * (-1.0 / (1.0 - taper_start)) / W
        B[bi] += coef[:, None, None] * (V[bi] - m)[:, :, None] * grad[:, None, :]
    rows = np.unique(np.concatenate([idx, Ft.ravel()]))
    return rows, B[rows]


def _cross_matrix(a):
    """(r, 3, 3) matrices [a]× with [a]× y = a × y."""
    z = np.zeros(a.shape[0])
    return np.stack([np.stack([z, -a[:, 2], a[:, 1]], 1), np.stack([a[:, 2], z, -a[:, 0]], 1),
                     np.stack([-a[:, 1], a[:, 0], z], 1)], 1)


def axis_rows(geom: Geometry, car: Carrier, taper_start: float):
    """Linearised turn of a local carrier's axis ``n̂ = N/|N|``, ``N = Σ τ_v A⃗_v`` (the taper-weighted
    vector area, see :func:`meshmark.carriers.local_carrier`), in the two directions normal to it:
    ``t_a·δN = Σ_k B_k x_k``. The origin ``c − R n̂`` moves by R·δn̂: measured on spot, an unheld axis
    moved the origin by 0.1–0.3 of a bin width per step, enough to flip bins. Returns
    ``(vertices, B (r, 2, 3))``."""
    V, F = geom.V, geom.F
    n = V.shape[0]
    c, R = car.centre, car.radius
    tau = np.zeros(n)
    tau[car.vertices] = car.taper
    touch = np.flatnonzero((tau[F] > 0).any(axis=1))
    Ft = F[touch]
    P = V[Ft]
    tbar = tau[Ft].mean(axis=1)
    nhat = car.axis
    t1 = np.cross(nhat, [1.0, 0.0, 0.0] if abs(nhat[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    T = np.stack([t1, np.cross(nhat, t1)])                  # (2, 3)
    B = np.zeros((n, 2, 3))
    for k in range(3):
        # ∂A⃗_f/∂v_k = ½ [v_{k+2} − v_{k+1}]×
        J = 0.5 * _cross_matrix(P[:, (k + 2) % 3] - P[:, (k + 1) % 3])
        np.add.at(B, Ft[:, k], tbar[:, None, None] * np.einsum("aj,fjk->fak", T, J))
    s = np.linalg.norm(V[car.vertices] - c, axis=1) / R
    band = (s > taper_start) & (s < 1.0)
    if band.any():
        bi = car.vertices[band]
        d = V[bi] - c
        grad = d / (np.linalg.norm(d, axis=1) * R)[:, None] * (-1.0 / (1.0 - taper_start))
        B[bi] += (geom.vector_area[bi] @ T.T)[:, :, None] * grad[:, None, :]
    rows = np.unique(np.concatenate([car.vertices, Ft.ravel()]))
    return rows, B[rows]


def range_rows(V, car: Carrier, range_quantiles):
    """Linearised motion of the two tail means that are a carrier's norm range (eq. 7–8):
    ``δρ_lo = Σ take_v u_v·x_v / Σ take`` (likewise ρ_hi), the tail weights held. Returns
    ``(vertices, B (r, 2, 3))``."""
    rho = car.norms(V)
    u = (V[car.vertices] - car.origin) / np.where(rho > 0, rho, 1.0)[:, None]
    lo, hi = range_quantiles
    B = np.zeros((rho.size, 2, 3))
    for a, (q, upper) in enumerate(((lo, False), (1.0 - hi, True))):
        take = tail_weights(rho, car.weights, q, upper)
        if take.sum() > 0:
            B[:, a, :] = (take / take.sum())[:, None] * u
    return car.vertices, B


def solve_step(n, pushes, holds, *, eps: float = 0.02) -> np.ndarray:
    """One linearised joint step (module doc): per-vertex norm demands and ball holds.

    ``pushes``: ``(vertices, u (r,3), d (r,), t (r,))`` per carrier — least-squares terms
    ``t (u·x − d)²``. ``holds``: ``(vertices, B (r,q,3))`` (:func:`hold_rows`, :func:`axis_rows`,
    :func:`range_rows`), q hard rows ``Σ B x = 0`` each.
    Minimises ``Σ_v [Σ_j t_j (u_j·x_v − d_j)² + ε|x_v|²]`` subject to the holds, in the dual:
    ``x = M⁻¹(b − Cᵀλ)``, ``(C M⁻¹ Cᵀ) λ = C M⁻¹ b`` — a 3×3 block per vertex and one dense system of
    a row per held quantity. Returns (n, 3).
    """
    import scipy.sparse as sp

    M = np.broadcast_to(eps * np.eye(3), (n, 3, 3)).copy()
    bvec = np.zeros((n, 3))
    for idx, u, d, t in pushes:
        M[idx] += t[:, None, None] * u[:, :, None] * u[:, None, :]
        bvec[idx] += (t * d)[:, None] * u
    Minv = np.linalg.inv(M)
    x0 = np.einsum("nij,nj->ni", Minv, bvec)
    if not holds:
        return x0
    ri, ci, vals = [], [], []
    rows = 0
    for idx, B in holds:
        for a in range(B.shape[1]):
            for k in range(3):
                ri.append(np.full(idx.size, rows + a))
                ci.append(3 * idx + k)
                vals.append(B[:, a, k])
        rows += B.shape[1]
    C = sp.csr_matrix((np.concatenate(vals), (np.concatenate(ri), np.concatenate(ci))),
                      shape=(rows, 3 * n))
    CM = C @ _block_diag(Minv)
    K = (CM @ C.T).toarray()
    K += 1e-12 * np.trace(K) / rows * np.eye(rows)
    lam = np.linalg.solve(K, C @ x0.ravel())
    return x0 - (CM.T @ lam).reshape(n, 3)


def _block_diag(blocks):
    import scipy.sparse as sp

    n = blocks.shape[0]
    r = np.repeat(np.arange(3 * n).reshape(n, 3), 3, axis=1).ravel()
    c = np.tile(np.arange(3 * n).reshape(n, 1, 3), (1, 3, 1)).ravel()
    return sp.csr_matrix((blocks.ravel(), (r, c)), shape=(3 * n, 3 * n))


def push(V, car: Carrier, bin_bits, strength, *, min_count: float, variant: str):
    """Norm changes that bring ``car``'s bins to their targets (eq. 11–12) from positions V."""
    rho = car.norms(V)
    rho_new, _ = embed_bits(rho, bin_bits, strength, rho_range=car.rho_range, weights=car.weights,
                            min_count=min_count, variant=variant)
    d = rho_new - rho
    with np.errstate(invalid="ignore", divide="ignore"):
        u = (V[car.vertices] - car.origin) / np.where(rho > 0, rho, 1.0)[:, None]
    return d, u


@dataclass(frozen=True)
class LocalEmbedding:
    """What :func:`embed_local` reached: positions, the carriers kept, and their last reading."""

    V: np.ndarray
    specs: tuple[CarrierSpec, ...]
    carriers: tuple[Carrier, ...]
    readings: tuple[BinReading, ...]
    dropped: int
    steps: int


def _signed_margins(reading: BinReading, bin_bits) -> np.ndarray:
    """Per readable bin, its margin towards the embedded bit (≥ 1 at the target)."""
    m = np.where(bin_bits == 1, reading.margin, -reading.margin)
    return m[~reading.erased]


def embed_local(V0, F, bin_bits, specs, *, strength: float, min_count: float, variant: str = "mean",
                gamma: float = 1.0, beta: float = 1.0, taper_start: float = 0.7,
                range_quantiles=(0.02, 0.9), smoothing: float = 1.0, max_steps: int = 14,
                accept: float = 0.5, rounds: int = 3, eps: float = 0.02, damping: float = 0.7,
                holds: bool = False) -> LocalEmbedding:
    """Write ``bin_bits`` into every local carrier of ``specs`` jointly (module doc).

    Steps: measure every carrier on the current positions (pair fixed point re-solved), stop when
    every readable bin of every carrier reads its bit with margin ≥ 0.95, else push the bins still
    short (Cho's power map), solve one joint step and take ``damping`` of it (optionally with the
    linearised ``holds``), repeat (``max_steps``).
    A carrier whose bins do not all reach ``accept`` by then (its fixed point drifts, or its
    demands conflict with its neighbours') is dropped and the others are marked again from the
    original positions, so that no distortion is spent on a carrier nobody will read (``rounds``).
    """
    V0 = np.asarray(V0, dtype=np.float64)
    bin_bits = np.asarray(bin_bits)
    n_bits = bin_bits.size
    kw = dict(gamma=gamma, beta=beta, taper_start=taper_start, range_quantiles=range_quantiles)
    active = list(specs)
    dropped = 0
    total_steps = 0
    result = None
    for _ in range(rounds):
        if not active:
            break
        V = V0.copy()
        cur = list(active)
        for step in range(max_steps + 1):
            geom = geometry(analysis_surface(V, F, smoothing), F)
            cars, readings, worst = [], [], []
            for i, s in enumerate(cur):
                car, cur[i] = measure(geom, s, **kw)
                cars.append(car)
                if car is None or car.vertices.size == 0:
                    readings.append(None)
                    worst.append(-np.inf)
                    continue
                r = read_carrier(V, car, n_bits, min_count=min_count, variant=variant,
                                 strength=strength)
                readings.append(r)
                sm = _signed_margins(r, bin_bits)
                worst.append(float(sm.min()) if sm.size else -np.inf)
            if min(worst) >= 0.95 or step == max_steps:
                break
            pushes, rows = [], []
            for car, s, w in zip(cars, cur, worst, strict=True):
                if car is None or not np.isfinite(w):
                    continue
                d, u = push(V, car, bin_bits, strength, min_count=0.6 * min_count, variant=variant)
                pushes.append((car.vertices, u, d, car.taper))
                if holds:
                    rows += [hold_rows(geom, s.centre, s.radius, taper_start),
                             hold_rows(geom, s.partner, beta * s.radius, taper_start),
                             axis_rows(geom, car, taper_start), range_rows(V, car, range_quantiles)]
            # a damped step: overlapping carriers' full steps overshoot each other and can cycle
            # (measured on bunny and spot: full steps left 1 of 4 and 2 of 5 carriers unconverged
            # after 10 steps, 0.7 × the step none)
            V = V + damping * solve_step(len(V), pushes, rows, eps=eps)
            total_steps += 1
        ok = [w >= accept for w in worst]
        result = LocalEmbedding(
            V=V, specs=tuple(s for s, k in zip(cur, ok, strict=True) if k),
            carriers=tuple(c for c, k in zip(cars, ok, strict=True) if k),
            readings=tuple(r for r, k in zip(readings, ok, strict=True) if k),
            dropped=dropped + len(ok) - sum(ok), steps=total_steps)
        if all(ok):
            break
        dropped += len(ok) - sum(ok)
        active = [s for s, k in zip(active, ok, strict=True) if k]
    if result is None or not result.specs:
        return LocalEmbedding(V=V0.copy(), specs=(), carriers=(), readings=(),
                              dropped=len(specs), steps=total_steps)
    return result
