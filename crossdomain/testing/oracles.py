"""Naive reference implementations that the compiled kernels are held to in the tests.

Each is written for being obviously right, not fast: NumPy for the per-point arithmetic (the
same operations, in the same order, as the kernels, so that results agree bit for bit) and a
Python loop over points and footprint pixels for the z-buffer.
"""

from __future__ import annotations

import numpy as np

from crossdomain.core.camera import OrthographicCamera
from crossdomain.core.zbuffer import ZBuffer

#: Same constants as the kernels (restated, not imported, so that a change shows up in a test).
NEAR_PLANE_M = 1e-6
FAR_PLANE_M = float(np.finfo(np.float32).max)


def project(camera, cam_from_world, points_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame z and pixel coordinates (u, v) of (N, 3) world points, float64 (N,) each.

    u and v are NaN beyond the camera's distortion ``valid_radius``. z <= 0 is not masked here.
    """
    p = np.asarray(points_in_world, dtype=np.float64)
    c = cam_from_world.center
    r = cam_from_world.rotation
    dx, dy, dz = p[:, 0] - c[0], p[:, 1] - c[1], p[:, 2] - c[2]
    x = r[0, 0] * dx + r[0, 1] * dy + r[0, 2] * dz
    y = r[1, 0] * dx + r[1, 1] * dy + r[1, 2] * dz
    z = r[2, 0] * dx + r[2, 1] * dy + r[2, 2] * dz
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if isinstance(camera, OrthographicCamera):
            u = 1.0 * (x / camera.m_per_px) + camera.cx
            v = 1.0 * (y / camera.m_per_px) + camera.cy
            return z, u, v
        xn, yn = x / z, y / z
        if camera.distortion is not None:
            k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(np.asarray(camera.distortion, dtype=np.float64),
                                                    (0, 8 - len(camera.distortion)))
            r2 = xn * xn + yn * yn
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
            yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
            outside = ~(r2 < camera.valid_radius ** 2)
            xd[outside] = np.nan
            yd[outside] = np.nan
            xn, yn = xd, yd
        return z, camera.fx * xn + camera.cx, camera.fy * yn + camera.cy


def pixels(camera, cam_from_world, points_in_world: np.ndarray) -> tuple[np.ndarray, ...]:
    """(rows, cols) int64 of every point's pixel, possibly outside the image (undefined where
    not ``usable``), float32 depth, and ``usable``: in front of the near plane with a finite
    pixel."""
    z, u, v = project(camera, cam_from_world, points_in_world)
    with np.errstate(invalid="ignore"):
        usable = (z > NEAR_PLANE_M) & (z <= FAR_PLANE_M) & np.isfinite(u) & np.isfinite(v) \
            & (np.abs(u) < 1e15) & (np.abs(v) < 1e15)
    cols = np.zeros(z.size, np.int64)
    rows = np.zeros(z.size, np.int64)
    cols[usable] = np.floor(u[usable] + 0.5).astype(np.int64)
    rows[usable] = np.floor(v[usable] + 0.5).astype(np.int64)
    return rows, cols, z.astype(np.float32), usable


def footprint_offsets(radius_px: int, footprint: str) -> list[tuple[int, int]]:
    """(dr, dc) pixel offsets covered by a splat of radius r."""
    r = radius_px
    return [(dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1)
            if footprint == "square" or dr * dr + dc * dc <= r * r]


def zbuffer(camera, cam_from_world, points_in_world: np.ndarray, *, radius_px: int = 0,
            footprint: str = "square") -> ZBuffer:
    """Python-loop z-buffer: every point, in index order, writes every footprint pixel that is
    inside the image when its depth is strictly smaller than the pixel's (so ties keep the
    smaller index).

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=3, height=1, fx=1.0, fy=1.0, cx=1.0, cy=0.0)
    >>> zbuffer(cam, Rigid3.identity(), np.array([[0.0, 0, 2], [0.0, 0, 1], [0.0, 0, 1]])).index.tolist()
    [[-1, 1, -1]]
    """
    height, width = camera.height, camera.width
    depth = np.full((height, width), np.inf, np.float32)
    index = np.full((height, width), -1, np.int64)
    rows, cols, z32, usable = pixels(camera, cam_from_world, points_in_world)
    offsets = footprint_offsets(radius_px, footprint)
    for i in np.flatnonzero(usable):
        d = z32[i]
        for dr, dc in offsets:
            r, c = rows[i] + dr, cols[i] + dc
            if 0 <= r < height and 0 <= c < width and d < depth[r, c]:
                depth[r, c] = d
                index[r, c] = i
    return ZBuffer(depth=depth, index=index)


def visible(camera, cam_from_world, points_in_world: np.ndarray, zbuf: ZBuffer, *, abs_tol_m: float,
            rel_tol: float) -> np.ndarray:
    """(N,) bool: inside the image and ``d <= zbuffer depth + abs_tol_m + rel_tol * d``."""
    rows, cols, z32, usable = pixels(camera, cam_from_world, points_in_world)
    out = np.zeros(rows.size, bool)
    for i in np.flatnonzero(usable):
        r, c = rows[i], cols[i]
        if 0 <= r < camera.height and 0 <= c < camera.width:
            d = float(z32[i])
            out[i] = d <= float(zbuf.depth[r, c]) + abs_tol_m + rel_tol * d
    return out

