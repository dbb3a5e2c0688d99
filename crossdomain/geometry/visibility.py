"""Which points a view sees, and where: per-point pixels and the z-buffer depth test.

Same conventions as :mod:`crossdomain.geometry.zbuffer` (OpenCV pixel centres, camera-frame z
as float32 depth, points beyond the distortion's valid radius ignored). Outputs are aligned with
the input points: no row is ever dropped.

Default tolerances of :func:`visible`: a point counts as seen when its depth ``d`` is at most
``zbuffer_depth + 0.05 m + 0.01 d``. The absolute term covers the noise of a surveyed surface
(TLS / photogrammetry, a few cm); the relative term covers the depth spread of one surface
within one pixel's footprint, which grows with distance: a pixel of a 1000 px focal length at
45 degrees incidence spans ``d / 1000`` in depth, a 3x3 splat three times that, so 1 % of the
depth also accepts grazing surfaces. The toolkit's label transfer (``transfer.view_votes``)
uses the same values.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import positive
from crossdomain.core.zbuffer import ZBuffer
from crossdomain.geometry.zbuffer import (check_camera, check_pose, check_radius, kernel_threads, points_array,
                                          raise_nonfinite, zbuffer_arrays)

__all__ = ["Projection", "project_points", "visible"]


class Projection(NamedTuple):
    """Per-point result of :func:`project_points`, aligned with the input points.

    Attributes
    ----------
    rows, cols : (N,) int32 pixel of each point, -1 where not ``valid``.
    depth : (N,) float32 camera-frame z in metres of every point (also those outside the image
        or behind the camera, where it is <= 0).
    valid : (N,) bool, the point is in front of the camera and its pixel is inside the image.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> p = project_points(cam, Rigid3.identity(), [[0.0, 0.0, 2.0], [0.0, 0.0, -1.0]])
    >>> p.rows[p.valid].tolist(), p.cols[p.valid].tolist(), int(p.valid.sum())
    ([1], [2], 1)
    """

    rows: np.ndarray
    cols: np.ndarray
    depth: np.ndarray
    valid: np.ndarray


def project_points(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3,
                   points_in_world: Any) -> Projection:
    """Pixel and depth of every point, in the z-buffer's arithmetic (so a point that owns a
    z-buffer pixel finds it here, bit for bit).

    Parameters
    ----------
    camera : PinholeCamera (OpenCV distortion allowed) or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    points_in_world : (N, 3) float64 world coordinates in metres, or a PointCloud.

    Returns
    -------
    Projection
        ``rows``, ``cols`` (N,) int32 (-1 where not valid), ``depth`` (N,) float32 metres,
        ``valid`` (N,) bool. Look labels up with ``label_image[rows[valid], cols[valid]]``.

    Raises
    ------
    ValidationError
        A wrong camera or pose type, points not (N, 3) or with NaN / inf.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> p = project_points(cam, Rigid3.identity(), [[0.0, 0.0, 2.0], [0.0, 0.0, -1.0], [9.0, 0.0, 1.0]])
    >>> p.rows.tolist(), p.cols.tolist(), p.depth.tolist(), p.valid.tolist()
    ([1, -1, -1], [2, -1, -1], [2.0, -1.0, 1.0], [True, False, False])
    """
    from crossdomain.geometry import _zkernels as K

    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    points = points_array(points_in_world)
    n = points.shape[0]
    rows = np.empty(n, np.int32)
    cols = np.empty(n, np.int32)
    depth = np.empty(n, np.float32)
    valid = np.empty(n, bool)
    with kernel_threads(n):
        nonfinite = K.project_kernel(points, K.view_vector(camera, cam_from_world), camera.width, camera.height,
                                     rows, cols, depth, valid)
    if nonfinite:
        raise_nonfinite(points)
    return Projection(rows, cols, depth, valid)


def visible(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, points_in_world: Any, *,
            zbuffer: ZBuffer | None = None, radius_px: int = 0, footprint: str = "square",
            abs_tol_m: float = 0.05, rel_tol: float = 0.01) -> np.ndarray:
    """Per point: is it the surface the view sees at its own pixel?

    A point with float32 depth ``d`` at pixel ``(r, c)`` is visible when it is in front of the
    camera, inside the image, and ``d <= zbuffer.depth[r, c] + abs_tol_m + rel_tol * d``. With
    zero tolerances exactly the points that own their pixel (and exact depth ties) pass.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    points_in_world : (N, 3) float64 world coordinates in metres, or a PointCloud.
    zbuffer : a z-buffer of the same camera (usually of the same points, possibly splatted);
        computed from ``points_in_world`` with ``radius_px`` / ``footprint`` when None.
    radius_px, footprint : splat of the z-buffer computed here (see ``zbuffer``); must stay at
        the default 0 when ``zbuffer`` is given.
    abs_tol_m : absolute depth tolerance in metres (>= 0).
    rel_tol : depth tolerance as a fraction of the point's depth (>= 0).

    Returns
    -------
    (N,) bool, aligned with ``points_in_world``.

    Raises
    ------
    ValidationError
        Bad camera, pose or points (as ``zbuffer``), a ``zbuffer`` whose size is not the
        camera's, ``radius_px`` together with ``zbuffer``, negative tolerances.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=3, height=3, fx=2.0, fy=2.0, cx=1.0, cy=1.0)
    >>> points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 5.0], [0.0, 0.0, 1.02]])
    >>> visible(cam, Rigid3.identity(), points).tolist()
    [True, False, True]
    >>> visible(cam, Rigid3.identity(), points, abs_tol_m=0.0, rel_tol=0.0).tolist()
    [True, False, False]
    """
    from crossdomain.geometry import _zkernels as K

    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    points = points_array(points_in_world)
    abs_tol = positive(abs_tol_m, name="abs_tol_m", allow_zero=True)
    rel = positive(rel_tol, name="rel_tol", allow_zero=True)
    if zbuffer is None:
        radius, footprint = check_radius(radius_px, footprint)
        depth, _ = zbuffer_arrays(camera, cam_from_world, points, radius, footprint)
    else:
        if not isinstance(zbuffer, ZBuffer):
            raise ValidationError(f"zbuffer: expected a ZBuffer, got {type(zbuffer).__name__}")
        if zbuffer.shape != (camera.height, camera.width):
            raise ValidationError(f"zbuffer: shape {zbuffer.shape} disagrees with the camera's "
                                  f"{camera.width}x{camera.height} (expected {(camera.height, camera.width)})")
        if radius_px != 0:
            raise ValidationError(f"radius_px: the given zbuffer was already rasterised; pass radius_px={radius_px!r} "
                                  "to zbuffer() instead")
        depth = np.ascontiguousarray(zbuffer.depth, dtype=np.float32)
    out = np.empty(points.shape[0], bool)
    with kernel_threads(points.shape[0]):
        nonfinite = K.visible_kernel(points, K.view_vector(camera, cam_from_world), camera.width, camera.height,
                                     depth.reshape(-1), abs_tol, rel, out)
    if nonfinite:
        raise_nonfinite(points)
    return out
