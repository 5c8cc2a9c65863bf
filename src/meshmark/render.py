"""Static renders of a coloured mesh: a small z-buffer rasteriser and a PNG writer.

The evidence report (:mod:`meshmark.report`) shows the suspect mesh interactively in WebGL and, as
a fallback that prints and that any viewer shows, as PNG images from several directions. Those
images are made here, with no graphics library: a numba loop fills each projected triangle's
pixels behind a depth test (Lambert shading of the face normal, a headlight), and the image is
encoded as an 8-bit RGB PNG with :mod:`zlib`. A 20k-face mesh renders at 640 × 480 in a few
milliseconds once compiled.
"""

from __future__ import annotations

import struct
import zlib

import numba
import numpy as np

#: The report's four views: (yaw, pitch) in degrees.
VIEWS = {"front": (0.0, 0.0), "side": (90.0, 0.0), "top": (0.0, 89.0), "back": (180.0, 0.0)}


def rotation(yaw: float, pitch: float) -> np.ndarray:
    """Camera rotation for a turn of ``yaw`` degrees about the vertical (y) axis, then ``pitch``
    about the horizontal (x) axis; the camera looks down −z at the rotated mesh."""
    a, b = np.radians(yaw), np.radians(pitch)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return Rx @ Ry


@numba.njit(cache=True)
def _fill(P, F, shade, colour, img, depth):  # pragma: no cover - compiled
    h, w = depth.shape
    for f in range(F.shape[0]):
        i, j, k = F[f, 0], F[f, 1], F[f, 2]
        x0, y0, z0 = P[i, 0], P[i, 1], P[i, 2]
        x1, y1, z1 = P[j, 0], P[j, 1], P[j, 2]
        x2, y2, z2 = P[k, 0], P[k, 1], P[k, 2]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0:
            continue
        lo_x = max(int(np.floor(min(x0, x1, x2))), 0)
        hi_x = min(int(np.ceil(max(x0, x1, x2))), w - 1)
        lo_y = max(int(np.floor(min(y0, y1, y2))), 0)
        hi_y = min(int(np.ceil(max(y0, y1, y2))), h - 1)
        for y in range(lo_y, hi_y + 1):
            py = y + 0.5
            for x in range(lo_x, hi_x + 1):
                px = x + 0.5
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = w0 * z0 + w1 * z1 + w2 * z2
                if z <= depth[y, x]:
                    continue
                depth[y, x] = z
                for c in range(3):
                    v = (w0 * colour[i, c] + w1 * colour[j, c] + w2 * colour[k, c]) * shade[f]
                    img[y, x, c] = min(255.0, max(0.0, v * 255.0))


def render(V, F, colours=None, *, width: int = 640, height: int = 480, yaw: float = 0.0,
           pitch: float = 0.0, background=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Render a triangle mesh to an ``(height, width, 3)`` uint8 image (orthographic, fitted).

    Parameters
    ----------
    V, F : (n, 3) float and (m, 3) int arrays
        The mesh.
    colours : (n, 3) float array in [0, 1], optional
        Per-vertex colours, interpolated across faces (default light grey).
    yaw, pitch : float
        View direction in degrees (see :func:`rotation`); :data:`VIEWS` names the report's views.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    colours = (np.full((len(V), 3), 0.8) if colours is None
               else np.ascontiguousarray(colours, dtype=np.float64))
    R = rotation(yaw, pitch)
    Q = (V - 0.5 * (V.min(0) + V.max(0))) @ R.T
    extent = np.abs(Q[:, :2]).max() or 1.0
    scale = 0.92 * min(width, height) / (2.0 * extent)
    P = np.empty_like(Q)
    P[:, 0] = 0.5 * width + scale * Q[:, 0]
    P[:, 1] = 0.5 * height - scale * Q[:, 1]     # image rows go down
    P[:, 2] = Q[:, 2]                            # larger z is nearer the camera
    n = np.cross(Q[F[:, 1]] - Q[F[:, 0]], Q[F[:, 2]] - Q[F[:, 0]])
    nz = n[:, 2] / np.maximum(np.linalg.norm(n, axis=1), 1e-300)
    shade = 0.25 + 0.75 * np.abs(nz)             # two-sided headlight: open meshes show inside too
    img = np.empty((height, width, 3))
    img[:] = np.asarray(background, dtype=np.float64) * 255.0
    depth = np.full((height, width), -np.inf)
    _fill(np.ascontiguousarray(P), F, shade, colours, img, depth)
    return img.round().astype(np.uint8)


def png_bytes(img: np.ndarray) -> bytes:
    """Encode an ``(h, w, 3)`` uint8 image as PNG (8-bit RGB, no filtering, zlib level 6)."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w, _ = img.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, 3 * w)], axis=1).tobytes()

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(
            ">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
            + chunk(b"IEND", b""))
