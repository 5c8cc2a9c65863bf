"""Tests of meshmark.embedding: the linearised ball holds, the joint step, and the local embedding."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from meshmark.carriers import _ball_moments, analysis_surface, choose_carriers, find_pairs, geometry
from meshmark.embedding import (
    CarrierSpec,
    embed_local,
    hold_rows,
    measure,
    push,
    read_carrier,
    solve_step,
)


def bumpy(sub=4, seed=3, n=12):
    m = trimesh.creation.icosphere(subdivisions=sub)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    amp = rng.uniform(0.15, 0.35, n)
    r = 1 + sum(a * np.exp(-np.sum((V - d) ** 2, 1) / (2 * 0.2**2)) for a, d in zip(amp, dirs,
                                                                                    strict=True))
    return V * r[:, None], F


def _ball_mean(g, c, R, inner=0.7):
    lo, cell, dims, start, order = g.grid
    sw, sx, sy, sz = _ball_moments(g.V, g.area, lo, cell, dims, start, order,
                                   np.asarray(c, float), R, inner)
    return np.array([sx, sy, sz]) / sw


KW = dict(gamma=1.0, beta=1.0, taper_start=0.7, range_quantiles=(0.02, 0.9))


@pytest.fixture(scope="module")
def mesh_and_pairs():
    V, F = bumpy(5)
    g = geometry(V, F)
    c, p, R = find_pairs(g)
    order = np.argsort(-R)
    return V, F, g, c[order], p[order], R[order]


def test_hold_rows_is_the_derivative_of_the_ball_mean(mesh_and_pairs):
    # central finite differences of the real (area-, taper- and position-dependent) ball mean
    V, F, g, c, p, R = mesh_and_pairs
    rng = np.random.default_rng(0)
    rows, B = hold_rows(g, c[0], R[0], 0.7)
    x = np.zeros_like(V)
    x[rows] = rng.normal(size=(rows.size, 3))
    h = 1e-6
    plus = _ball_mean(geometry(V + h * x, F), c[0], R[0])
    minus = _ball_mean(geometry(V - h * x, F), c[0], R[0])
    fd = (plus - minus) / (2 * h)
    lin = np.einsum("kij,kj->i", B, x[rows])
    assert np.linalg.norm(lin - fd) < 1e-4 * np.linalg.norm(fd)


def test_solve_step_holds_every_ball_and_meets_single_demands(mesh_and_pairs):
    V, F, g, c, p, R = mesh_and_pairs
    spec = CarrierSpec("local", c[0], p[0], R[0])
    car, _ = measure(g, spec, **KW)
    bits = np.random.default_rng(1).integers(0, 2, 16)
    d, u = push(V, car, bits, 0.1, min_count=3, variant="mean")
    assert np.abs(d).max() > 0
    # no holds: Cho's radial move, scaled by 1/(1 + ε)
    x = solve_step(len(V), [(car.vertices, u, d, np.ones(d.size))], [], eps=0.02)
    assert np.allclose(x[car.vertices], (d / 1.02)[:, None] * u, atol=1e-15)
    # with holds: the linearised means of both balls do not move
    holds = [hold_rows(g, c[0], R[0], 0.7), hold_rows(g, p[0], R[0], 0.7)]
    x = solve_step(len(V), [(car.vertices, u, d, car.taper)], holds, eps=0.02)
    for rows, B in holds:
        moved = np.einsum("kij,kj->i", B, x[rows])
        assert np.linalg.norm(moved) < 1e-9 * np.abs(x).max()
    # and the norms still change where the power map asked them to (correlated with d)
    got = np.einsum("ij,ij->i", u, x[car.vertices])
    assert np.corrcoef(got, d)[0, 1] > 0.9


def test_embed_local_reads_back_every_bin_of_every_kept_carrier():
    V, F = bumpy(5, seed=5)
    g = geometry(analysis_surface(V, F), F)
    D = g.diagonal
    c, p, R = find_pairs(g)
    sel = choose_carriers(g, c, p, R, radius_band=(0.1, 0.25), separation=1.2)
    assert len(sel) >= 2
    specs = [CarrierSpec("local", c[i], p[i], R[i]) for i in sel[:3]]
    bits = np.random.default_rng(2).integers(0, 2, 32)
    res = embed_local(V, F, bits, specs, strength=0.1, min_count=5)
    assert len(res.specs) >= 2, f"kept {len(res.specs)} of {len(specs)}"
    assert res.V.shape == V.shape and not np.shares_memory(res.V, V)
    g2 = geometry(analysis_surface(res.V, F), F)
    for spec in res.specs:
        car, again = measure(g2, spec, **KW)
        # the spec is a fixed point of the marked mesh: the extractor lands on it
        assert np.linalg.norm(again.centre - spec.centre) < 1e-7 * D
        r = read_carrier(res.V, car, 32, min_count=5, variant="mean", strength=0.1)
        signed = np.where(bits == 1, r.margin, -r.margin)[~r.erased]
        assert (~r.erased).sum() >= 24
        assert signed.min() >= 0.5
    # unmarked, the same carriers read about half their bits wrong
    car0, _ = measure(g, specs[0], **KW)
    r0 = read_carrier(V, car0, 32, min_count=5, variant="mean", strength=0.1)
    assert 4 <= int((r0.bits != bits)[~r0.erased].sum()) <= 28
    assert np.linalg.norm(res.V - V, axis=1).max() < 0.01 * D
