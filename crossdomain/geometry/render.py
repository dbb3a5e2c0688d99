"""Images rendered from a cloud through the z-buffer: colour, label and depth images.

Each pixel shows the nearest point (the z-buffer's ``index``; splats with ``radius_px`` close the
gaps of sparse clouds); pixels no point reaches get ``background``. No shading, no interpolation:
a pixel carries exactly one point's value, so a label rendered and looked up again through
:func:`~crossdomain.geometry.visibility.project_points` comes back unchanged.

Empty pixels: colour ``(0, 0, 0)``, label ``-1`` (unlabelled), depth ``0.0`` (the convention of
depth sensors and Open3D depth images; pass ``background=np.inf`` for the z-buffer's).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.zbuffer import check_camera, check_pose, check_radius, points_array, zbuffer_arrays

__all__ = ["render_colors", "render_depth", "render_labels"]


def _index_image(camera, cam_from_world, cloud_or_points, radius_px, footprint) -> tuple[np.ndarray, np.ndarray, int]:
    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    points = points_array(cloud_or_points, name="cloud_or_points")
    radius, footprint = check_radius(radius_px, footprint)
    depth, index = zbuffer_arrays(camera, cam_from_world, points, radius, footprint, name="cloud_or_points")
    return depth, index, points.shape[0]


def _field(cloud_or_points: Any, values: Any, field: str, argname: str) -> np.ndarray:
    if values is not None:
        return np.asarray(values)
    if isinstance(cloud_or_points, PointCloud) and field in cloud_or_points.fields:
        return cloud_or_points.fields[field]
    raise ValidationError(f"{argname}: required unless cloud_or_points is a PointCloud with a {field!r} field")


def _gather(values: np.ndarray, index: np.ndarray, background: np.ndarray) -> np.ndarray:
    hit = index >= 0
    out = np.empty(index.shape + values.shape[1:], values.dtype)
    out[...] = background
    out[hit] = values[index[hit]]
    return out


def render_colors(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, cloud_or_points: Any,
                  colors: Any = None, *, radius_px: int = 0, footprint: str = "square",
                  background: Any = (0, 0, 0)) -> np.ndarray:
    """RGB image of the nearest point per pixel.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    cloud_or_points : PointCloud or (N, 3) float64 world coordinates in metres.
    colors : (N, 3) uint8 RGB (integers 0..255 accepted); None takes the cloud's ``colors``.
    radius_px, footprint : splat (see ``zbuffer``).
    background : RGB of empty pixels.

    Returns
    -------
    (H, W, 3) uint8.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.0, cy=0.0)
    >>> render_colors(cam, Rigid3.identity(), [[0.0, 0.0, 1.0]], [[255, 0, 0]]).tolist()
    [[[255, 0, 0], [0, 0, 0]]]
    """
    _, index, n = _index_image(camera, cam_from_world, cloud_or_points, radius_px, footprint)
    colors = _field(cloud_or_points, colors, "colors", "colors")
    if colors.shape != (n, 3):
        raise ValidationError(f"colors: expected shape ({n}, 3), got {colors.shape}")
    if colors.dtype != np.uint8:
        if not np.issubdtype(colors.dtype, np.integer):
            raise ValidationError(f"colors: expected uint8 RGB 0..255, got dtype {colors.dtype} "
                                  "(convert floats with (c * 255).round().astype(np.uint8))")
        if colors.size and (colors.min() < 0 or colors.max() > 255):
            raise ValidationError(f"colors: values outside 0..255 (min {colors.min()}, max {colors.max()})")
        colors = colors.astype(np.uint8)
    bg = np.asarray(background)
    if bg.shape != (3,) or not np.issubdtype(bg.dtype, np.integer) or bg.min() < 0 or bg.max() > 255:
        raise ValidationError(f"background: expected three integers 0..255, got {background!r}")
    return _gather(colors, index, bg.astype(np.uint8))


def render_labels(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, cloud_or_points: Any,
                  labels: Any = None, *, radius_px: int = 0, footprint: str = "square",
                  background: int = -1) -> np.ndarray:
    """Label image of the nearest point per pixel.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    cloud_or_points : PointCloud or (N, 3) float64 world coordinates in metres.
    labels : (N,) integer labels (converted to int32); None takes the cloud's ``labels``.
    radius_px, footprint : splat (see ``zbuffer``).
    background : label of empty pixels (-1, unlabelled).

    Returns
    -------
    (H, W) int32.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=3, height=1, fx=1.0, fy=1.0, cx=1.0, cy=0.0)
    >>> render_labels(cam, Rigid3.identity(), [[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]], [7, 3], radius_px=1).tolist()
    [[3, 3, 3]]
    """
    _, index, n = _index_image(camera, cam_from_world, cloud_or_points, radius_px, footprint)
    labels = _field(cloud_or_points, labels, "labels", "labels")
    if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValidationError(f"labels: expected ({n},) integers, got shape {labels.shape} {labels.dtype}")
    info = np.iinfo(np.int32)
    if labels.size and (labels.min() < info.min or labels.max() > info.max):
        raise ValidationError("labels: values outside the int32 range")
    if isinstance(background, bool) or not isinstance(background, (int, np.integer)) \
            or not info.min <= background <= info.max:
        raise ValidationError(f"background: expected an int32 label, got {background!r}")
    return _gather(labels.astype(np.int32, copy=False), index, np.int32(background))


def render_depth(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, cloud_or_points: Any,
                 *, radius_px: int = 0, footprint: str = "square", background: float = 0.0) -> np.ndarray:
    """Depth image (camera-frame z in metres) of the nearest point per pixel.

    Parameters
    ----------
    camera : PinholeCamera or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    cloud_or_points : PointCloud or (N, 3) float64 world coordinates in metres.
    radius_px, footprint : splat (see ``zbuffer``); a splatted pixel has its point's depth.
    background : depth of empty pixels: 0.0 (depth-sensor convention) or ``np.inf``.

    Returns
    -------
    (H, W) float32 metres.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.0, cy=0.0)
    >>> render_depth(cam, Rigid3.identity(), [[0.0, 0.0, 1.5]]).tolist()
    [[1.5, 0.0]]
    """
    depth, index, _ = _index_image(camera, cam_from_world, cloud_or_points, radius_px, footprint)
    try:
        bg = float(background)
    except (TypeError, ValueError):
        raise ValidationError(f"background: expected a number, got {background!r}") from None
    if np.isnan(bg):
        raise ValidationError("background: expected a number, got NaN")
    if bg != np.inf:
        depth[index < 0] = bg
    return depth
