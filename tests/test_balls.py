"""Tests of meshmark.balls: tapered-ball membership, capacities, mean shift (plain and Newton) and
the ball mean's Jacobian, against brute force, symmetry and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from shapes import bumpy, icosphere

from meshmark.balls import ball, ball_capacities, mean_shift, mode_fixed_point
from meshmark.carriers import local_carrier
from meshmark.surface import geometry


@pytest.mark.parametrize("R", [0.05, 0.3, 1.5, 5.0])
def test_ball_matches_brute_force(R):
    V, F = bumpy()
    g = geometry(V, F)
    for c in (V[0], V[500], np.array([0.1, -0.2, 0.3])):
        brute = np.flatnonzero(np.linalg.norm(V - c, axis=1) < R)
        assert np.array_equal(ball(g, c, R), brute)


def test_ball_capacities_are_the_carriers_capacities_and_the_balls_sizes():
    V, F = bumpy()
    g = geometry(V, F)
    rng = np.random.default_rng(3)
    C = V[rng.choice(len(V), 12, replace=False)] + 0.01 * rng.normal(size=(12, 3))
    R = rng.uniform(0.05, 0.8, 12)
    cap, count = ball_capacities(g, C, R, taper_start=0.7)
    for k in range(12):
        car = local_carrier(g, C[k], C[k] + R[k], float(R[k]), taper_start=0.7)
        assert cap[k] == pytest.approx(car.capacity, rel=1e-12)
        assert count[k] == ball(g, C[k], R[k]).size
    # an empty ball holds nothing
    cap, count = ball_capacities(g, [[10.0, 10.0, 10.0]], [0.1])
    assert cap[0] == 0.0 and count[0] == 0


def test_mean_shift_on_a_sphere_moves_only_radially():
    # On a sphere every direction is alike: the tapered-ball centroid around a point lies on the
    # radial line through it, below the surface, at a depth that does not depend on the direction.
    V, F = icosphere(5)
    g = geometry(V, F)
    starts = np.array([[0.05, 0.0, 1.0], [0.0, -0.08, 1.0], [0.6, 0.6, 0.5], [-1.0, 0.1, 0.0]])
    C = mean_shift(g, starts, 0.6, tol=1e-12, iters=2000)
    assert np.all(np.isfinite(C))
    u = starts / np.linalg.norm(starts, axis=1)[:, None]
    r = np.linalg.norm(C, axis=1)
    assert np.abs(np.einsum("ij,ij->i", C / r[:, None], u) - 1).max() < 1e-3
    assert np.ptp(r) < 2e-3 and 0.85 < r.min() and r.max() < 0.99


@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_ball_jacobian_matches_finite_differences(offset):
    """The one-pass ∂m/∂c, ∂m/∂R of the tapered ball mean (Newton's steps in the pair search)
    against central differences of the mean itself — also on a mesh far from the origin, where
    sums of raw positions would cancel."""
    from meshmark.balls import _ball_jacobian, _ball_moments

    V, F = bumpy(4, seed=3)
    g = geometry(V + offset, F)
    lo, cell, dims, start, order = g.grid
    c, R, inner = g.V[17] + 0.05, 0.6, 0.7
    m, Jc, JR = np.empty(3), np.empty((3, 3)), np.empty(3)
    assert _ball_jacobian(g.V, g.area, lo, cell, dims, start, order, c, R, inner, m, Jc, JR)

    def mean(c, R):
        sw, sx, sy, sz = _ball_moments(g.V, g.area, lo, cell, dims, start, order, c, R, inner)
        return np.array([sx, sy, sz]) / sw

    np.testing.assert_allclose(m, mean(c, R), rtol=0, atol=1e-12 * (1 + offset))
    h = 1e-6
    num_c = np.column_stack([(mean(c + h * e, R) - mean(c - h * e, R)) / (2 * h) for e in np.eye(3)])
    num_R = (mean(c, R + h) - mean(c, R - h)) / (2 * h)
    np.testing.assert_allclose(Jc, num_c, atol=2e-4)
    np.testing.assert_allclose(JR, num_R, atol=2e-4)
    assert np.abs(Jc).max() > 1e-2 and np.abs(JR).max() > 1e-2   # not trivially zero


def test_mean_shift_of_an_empty_ball_is_nan():
    V, F = icosphere(3)
    g = geometry(V, F)
    assert np.all(np.isnan(mean_shift(g, np.array([[10.0, 0, 0]]), 0.5)))


def test_mode_fixed_point_is_the_mean_shift_fixed_point():
    # Newton lands where plain shifts converge, from starts a small step away
    V, F = bumpy(4)
    g = geometry(V, F)
    R = 0.15 * g.diagonal
    c0 = mean_shift(g, V[::97], R, tol=1e-13, iters=5000)
    c0 = c0[np.all(np.isfinite(c0), axis=1)]
    rng = np.random.default_rng(1)
    starts = c0 + 1e-3 * R * rng.normal(size=c0.shape)
    c = mode_fixed_point(g, starts, R)
    ok = np.all(np.isfinite(c), axis=1)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(c[ok], c0[ok], atol=1e-9 * R)
    again = mean_shift(g, c[ok], R, iters=1)
    assert np.abs(again - c[ok]).max() < 1e-11 * R
