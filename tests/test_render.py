"""meshmark.render: the rasteriser against hand-placed triangles, and the PNG writer against Pillow."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from meshmark.render import png_bytes, render, rotation


def _quad(z, colour):
    """A square in the plane z (corners ±1), two triangles, one colour."""
    V = np.array([[-1, -1, z], [1, -1, z], [1, 1, z], [-1, 1, z]], float)
    return V, np.array([[0, 1, 2], [0, 2, 3]]), np.tile(colour, (4, 1))


def test_rotation_is_proper_and_follows_the_viewer_convention():
    for yaw, pitch in [(0, 0), (30, -20), (90, 0), (180, 45)]:
        R = rotation(yaw, pitch)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    # the camera looks down −z: yaw 90 turns the side that faced it (+z) to the right (+x), and
    # pitch 90 turns the top (+y) towards it — the "side" and "top" views (same matrix in viewer.js)
    assert np.allclose(rotation(90, 0) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(rotation(0, 90) @ [0, 1, 0], [0, 0, 1])


def test_a_square_fills_the_fitted_frame_with_its_colour():
    V, F, C = _quad(0.0, [1.0, 0.0, 0.0])
    img = render(V, F, C, width=100, height=80)
    assert img.shape == (80, 100, 3) and img.dtype == np.uint8
    red = (img[..., 0] > 200) & (img[..., 1] < 30)
    # fitted to 92 % of the shorter side: a 74-pixel square in the middle, white around it
    assert 70 * 70 <= red.sum() <= 76 * 76
    assert red[40, 50] and not red[2, 2] and (img[2, 2] == 255).all()


def test_the_nearer_surface_hides_the_farther_one():
    Va, Fa, Ca = _quad(0.0, [1.0, 0.0, 0.0])
    Vb, Fb, Cb = _quad(0.5, [0.0, 0.0, 1.0])    # nearer the camera (which looks down −z)
    Vb[:, :2] *= 0.5
    V, F, C = np.vstack([Va, Vb]), np.vstack([Fa, Fb + 4]), np.vstack([Ca, Cb])
    for faces in (F, F[::-1]):                   # whatever the drawing order
        img = render(V, faces, C, width=64, height=64)
        assert img[32, 32, 2] > 200 and img[32, 32, 0] < 30      # blue in front
        assert img[32, 8, 0] > 200 and img[32, 8, 2] < 30        # red around it


def test_shading_darkens_faces_seen_edge_on():
    V, F, C = _quad(0.0, [1.0, 1.0, 1.0])
    facing = render(V, F, C, width=32, height=32)[16, 16]
    tilted = render(V, F, C, width=32, height=32, yaw=70)[16, 16]
    assert facing.min() >= 250 and tilted.max() < facing.min()


@pytest.mark.parametrize("shape", [(1, 1), (7, 13), (64, 48)])
def test_png_round_trips_through_pillow(shape):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    decoded = np.asarray(Image.open(io.BytesIO(png_bytes(img))).convert("RGB"))
    assert np.array_equal(decoded, img)
