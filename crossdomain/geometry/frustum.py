"""Frustum culling: which points, or which boxes of a tiled cloud, a view can see at all.

:func:`frustum_mask` is the exact per-point test (one compiled pass, the z-buffer's
arithmetic); :func:`boxes_in_frustum` is a cheap conservative test of axis-aligned boxes (tiles,
octree nodes) against the frustum's planes, so that a big survey gives each camera only the
tiles it may see. A box reported outside holds no point that :func:`frustum_mask` accepts.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_array, positive
from crossdomain.geometry.zbuffer import (NEAR_PLANE_M, check_camera, check_pose, kernel_threads, points_array,
                                          raise_nonfinite)

__all__ = ["boxes_in_frustum", "frustum_mask", "frustum_planes"]

#: Samples per image edge when the border of a distorted camera is undistorted.
_BORDER_SAMPLES = 256


def _depth_range(near_m: Any, far_m: Any) -> tuple[float, float]:
    near = positive(near_m, name="near_m")
    try:
        far = float(far_m)
    except (TypeError, ValueError):
        raise ValidationError(f"far_m: expected a number, got {far_m!r}") from None
    if not far > near:
        raise ValidationError(f"far_m: expected a value > near_m = {near}, got {far_m!r}")
    return near, far


def frustum_mask(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, points_in_world: Any, *,
                 margin_px: float = 0.0, near_m: float = NEAR_PLANE_M, far_m: float = np.inf) -> np.ndarray:
    """(N,) bool: the point projects inside the image grown by ``margin_px`` on every side,
    with camera-frame depth in ``(near_m, far_m]``.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    points_in_world : (N, 3) float64 world coordinates in metres, or a PointCloud.
    margin_px : pixels added around the image (>= 0; a splat radius keeps splats at the border).
    near_m, far_m : depth range in metres.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=4, height=4, fx=4.0, fy=4.0, cx=1.5, cy=1.5)
    >>> points = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.55, 0.0, 1.0], [0.0, 0.0, 50.0]]
    >>> frustum_mask(cam, Rigid3.identity(), points).tolist()
    [True, False, False, True]
    >>> frustum_mask(cam, Rigid3.identity(), points, margin_px=1.0, far_m=10.0).tolist()
    [True, False, True, False]
    """
    from crossdomain.geometry import _zkernels as K

    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    points = points_array(points_in_world)
    margin = positive(margin_px, name="margin_px", allow_zero=True)
    near, far = _depth_range(near_m, far_m)
    out = np.empty(points.shape[0], bool)
    view = K.view_vector(camera, cam_from_world)
    with kernel_threads(points.shape[0]):
        nonfinite = K.frustum_kernel(points, view, -0.5 - margin, camera.width - 0.5 + margin, -0.5 - margin,
                                     camera.height - 0.5 + margin, near, far, out)
    if nonfinite:
        raise_nonfinite(points)
    return out


@lru_cache(maxsize=256)
def _normalised_window(camera: PinholeCamera, margin: float) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of ``x / z``, ``y / z`` over the image grown by ``margin``."""
    u0, u1 = -0.5 - margin, camera.width - 0.5 + margin
    v0, v1 = -0.5 - margin, camera.height - 0.5 + margin
    if camera.distortion is None:
        return (u0 - camera.cx) / camera.fx, (u1 - camera.cx) / camera.fx, \
            (v0 - camera.cy) / camera.fy, (v1 - camera.cy) / camera.fy
    t = np.linspace(0.0, 1.0, _BORDER_SAMPLES)
    u, v = u0 + (u1 - u0) * t, v0 + (v1 - v0) * t
    border = np.concatenate([np.stack([u, np.full_like(u, v0)], 1), np.stack([u, np.full_like(u, v1)], 1),
                             np.stack([np.full_like(v, u0), v], 1), np.stack([np.full_like(v, u1), v], 1)])
    xy = camera.undistort(np.stack([(border[:, 0] - camera.cx) / camera.fx,
                                    (border[:, 1] - camera.cy) / camera.fy], 1))
    r = camera.valid_radius
    if np.isnan(xy).any():          # the image reaches past the one-to-one zone
        return -r, r, -r, r
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.01 * (hi - lo)          # the border curve between samples
    lo, hi = np.maximum(lo - pad, -r), np.minimum(hi + pad, r)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def frustum_planes(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, *, margin_px: float = 0.0,
                   near_m: float = NEAR_PLANE_M, far_m: float = np.inf) -> np.ndarray:
    """(P, 4) float64 planes ``(a, b, c, d)`` in the world frame, relative to the camera centre:
    a point p is inside the frustum only if ``(a, b, c) . (p - centre) + d >= 0`` for every plane.

    P is 5 (near + 4 sides), 6 with a finite ``far_m``. For a distorted camera the sides bound
    the undistorted image border (a conservative box around it).

    Examples
    --------
    >>> from crossdomain.core import OrthographicCamera, Rigid3
    >>> frustum_planes(OrthographicCamera(width=2, height=2, m_per_px=1.0, cx=0.5, cy=0.5), Rigid3.identity()).tolist()
    [[0.0, 0.0, 1.0, -1e-06], [1.0, 0.0, 0.0, 1.0], [-1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, -1.0, 0.0, 1.0]]
    """
    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    margin = positive(margin_px, name="margin_px", allow_zero=True)
    near, far = _depth_range(near_m, far_m)
    if isinstance(camera, OrthographicCamera):
        m = camera.m_per_px
        x0, x1 = (-0.5 - margin - camera.cx) * m, (camera.width - 0.5 + margin - camera.cx) * m
        y0, y1 = (-0.5 - margin - camera.cy) * m, (camera.height - 0.5 + margin - camera.cy) * m
        sides = [[1, 0, 0, -x0], [-1, 0, 0, x1], [0, 1, 0, -y0], [0, -1, 0, y1]]
    else:
        x0, x1, y0, y1 = _normalised_window(camera, margin)
        sides = [[1, 0, -x0, 0], [-1, 0, x1, 0], [0, 1, -y0, 0], [0, -1, y1, 0]]
    planes = [[0, 0, 1, -near], *sides] + ([[0, 0, -1, far]] if np.isfinite(far) else [])
    planes_cam = np.asarray(planes, dtype=np.float64)
    out = planes_cam.copy()
    out[:, :3] = planes_cam[:, :3] @ cam_from_world.rotation   # normals to the world frame: R^T n
    return out


def boxes_in_frustum(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, lower: Any, upper: Any,
                     *, margin_px: float = 0.0, near_m: float = NEAR_PLANE_M, far_m: float = np.inf) -> np.ndarray:
    """(M,) bool: False for axis-aligned world boxes that certainly lie outside the frustum.

    Conservative: a box is rejected only when it lies entirely on the outer side of one frustum
    plane, so some boxes near the frustum's edges are kept although no point of theirs is seen.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    lower, upper : (M, 3) float64 box corners in world metres (``lower <= upper``).
    margin_px, near_m, far_m : as :func:`frustum_mask`.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=4, height=4, fx=4.0, fy=4.0, cx=1.5, cy=1.5)
    >>> lower = np.array([[-0.1, -0.1, 1.0], [-0.1, -0.1, -3.0], [5.0, 0.0, 1.0]])
    >>> boxes_in_frustum(cam, Rigid3.identity(), lower, lower + 0.2).tolist()
    [True, False, False]
    """
    lo = as_array(lower, name="lower", shape=(None, 3))
    hi = as_array(upper, name="upper", shape=(lo.shape[0], 3))
    if (lo > hi).any():
        row = int(np.flatnonzero((lo > hi).any(axis=1))[0])
        raise ValidationError(f"lower, upper: expected lower <= upper, row {row} is not")
    planes = frustum_planes(camera, cam_from_world, margin_px=margin_px, near_m=near_m, far_m=far_m)
    centre = cam_from_world.center
    a = planes[:, None, :3]                                     # (P, 1, 3)
    best = np.maximum(a * (lo - centre), a * (hi - centre)).sum(axis=2) + planes[:, None, 3]   # (P, M)
    return (best >= 0).all(axis=0)
