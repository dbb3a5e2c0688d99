"""Depth images: raw sensor integers to metres and back, and depth pixels to 3D points.

A depth image here is (H, W) float32 in metres holding the camera-frame **z** of the surface
seen at each pixel (not the distance along the ray). Pixels without a measurement are NaN after
:func:`depth_from_uint16`; the unprojection treats 0, negative, NaN and inf all as "no
measurement", so images from any source (a sensor's 0, a z-buffer's +inf) work unchanged.

Sensors store depth as uint16 in a unit of their own; the unit is always named, as a number of
units per metre: ``depth_units_per_m=1000.0`` for millimetres (Redwood, Kinect, RealSense),
``5000.0`` for TUM RGB-D's fifths of a millimetre.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.camera import Camera, OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import positive

__all__ = ["UINT16_INVALID", "depth_from_uint16", "depth_to_uint16", "unproject_depth", "unproject_depth_valid"]

#: The raw value that means "no measurement" in a uint16 depth image.
UINT16_INVALID = 0

_UINT16_MAX = np.iinfo(np.uint16).max


def _depth_units(depth_units_per_m: Any) -> float:
    return positive(depth_units_per_m, name="depth_units_per_m")


def depth_from_uint16(depth_raw: Any, *, depth_units_per_m: float) -> np.ndarray:
    """Raw integer depth (H, W) -> depth in metres (H, W) float32, NaN where the raw value is 0.

    Parameters
    ----------
    depth_raw : (H, W) unsigned or signed integer array (uint16 as read from a PNG), values
        in 0..65535; 0 means no measurement.
    depth_units_per_m : raw units per metre: 1000.0 for millimetres, 5000.0 for TUM RGB-D.

    Returns
    -------
    (H, W) float32 metres, ``raw / depth_units_per_m``; NaN where ``raw == 0``.

    Raises
    ------
    ValidationError
        Not 2-D, not an integer dtype (a float image is probably metres already), negative
        values, or a non-positive ``depth_units_per_m``.

    Examples
    --------
    >>> depth_from_uint16(np.array([[0, 1500], [65535, 1]], dtype=np.uint16), depth_units_per_m=1000.0).tolist()
    [[nan, 1.5], [65.53500366210938, 0.0010000000474974513]]
    """
    units = _depth_units(depth_units_per_m)
    raw = np.asarray(depth_raw)
    if raw.ndim != 2:
        raise ValidationError(f"depth_raw: expected shape (H, W), got shape {raw.shape}")
    if not np.issubdtype(raw.dtype, np.integer):
        raise ValidationError(
            f"depth_raw: expected an integer image (uint16 sensor units), got dtype {raw.dtype}; "
            "a float image is probably in metres already")
    if raw.size and (int(raw.min()) < 0 or int(raw.max()) > _UINT16_MAX):
        raise ValidationError(f"depth_raw: expected values in 0..{_UINT16_MAX}, got {raw.min()}..{raw.max()}")
    depth = (raw.astype(np.float64) / units).astype(np.float32)
    depth[raw == UINT16_INVALID] = np.nan
    return depth


def depth_to_uint16(depth_m: Any, *, depth_units_per_m: float, saturate: bool = True) -> np.ndarray:
    """Depth in metres (H, W) -> raw uint16 (H, W) in units of ``1 / depth_units_per_m`` metres.

    Rounding is to the nearest unit (half to even). NaN, inf, zero and negative depths become
    0 (no measurement). A valid depth never becomes 0: depths below half a unit are written as 1.
    Depths beyond 65535 units (65.535 m in millimetres) are written as 65535 when ``saturate``
    is true, else they raise.

    Parameters
    ----------
    depth_m : (H, W) float array, metres.
    depth_units_per_m : raw units per metre (1000.0 for millimetres).
    saturate : clip depths beyond the uint16 range to 65535 (True) or raise (False).

    Returns
    -------
    (H, W) uint16.

    Examples
    --------
    >>> d = np.array([[1.0004, 1.0006, np.nan, np.inf], [0.0, -1.0, 0.0001, 70.0]])
    >>> depth_to_uint16(d, depth_units_per_m=1000.0).tolist()
    [[1000, 1001, 0, 0], [0, 0, 1, 65535]]
    """
    units = _depth_units(depth_units_per_m)
    try:
        d = np.asarray(depth_m, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"depth_m: cannot convert to a float image ({exc})") from None
    if d.ndim != 2:
        raise ValidationError(f"depth_m: expected shape (H, W), got shape {d.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        valid = np.isfinite(d) & (d > 0)
        rounded = np.rint(np.where(valid, d * units, 0.0))
        too_far = rounded > _UINT16_MAX
    if too_far.any() and not saturate:
        r, c = np.argwhere(too_far)[0]
        raise ValidationError(
            f"depth_m: {int(too_far.sum()):,} depths exceed the uint16 range "
            f"({_UINT16_MAX / units:g} m at {units:g} units per metre), first {d[r, c]:g} m at "
            f"(row {r}, col {c}); pass saturate=True to clip them")
    raw = np.clip(rounded, 1, _UINT16_MAX)
    raw[~valid] = UINT16_INVALID
    return raw.astype(np.uint16)


def _max_depth(max_depth_m: Any) -> float:
    try:
        v = float(max_depth_m)
    except (TypeError, ValueError):
        raise ValidationError(f"max_depth_m: expected a number of metres, got {max_depth_m!r}") from None
    if not v > 0:
        raise ValidationError(f"max_depth_m: expected a depth > 0 in metres (inf for no limit), got {max_depth_m!r}")
    return v


def _check_depth_image(depth_m: Any, camera: Camera) -> np.ndarray:
    if not isinstance(camera, (PinholeCamera, OrthographicCamera)):
        raise ValidationError(f"camera: expected a PinholeCamera or OrthographicCamera, got {type(camera).__name__}")
    d = np.asarray(depth_m)
    if np.issubdtype(d.dtype, np.integer):
        raise ValidationError(
            f"depth_m: expected depth in metres (float), got dtype {d.dtype}; convert raw sensor "
            "units with depth_from_uint16(depth_raw, depth_units_per_m=...) first")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValidationError(f"depth_m: expected a float image in metres, got dtype {d.dtype}")
    if d.ndim != 2:
        raise ValidationError(f"depth_m: expected shape (H, W), got shape {d.shape}")
    camera.check_image(d, name="depth_m")
    return d


def unproject_depth(depth_m: Any, camera: Camera, *, cam_from_world: Rigid3 | None = None,
                    max_depth_m: float = float("inf")) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel of a depth image -> a 3D point, aligned with the pixels (row-major).

    Pixel (row r, col c) is at ``(u, v) = (c, r)`` (pixel centres at integers) and gives
    ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy`` (after undistortion when the camera has
    distortion), as Open3D's ``create_from_depth_image``.

    Parameters
    ----------
    depth_m : (H, W) float32 or float64, camera-frame z in metres; 0, negative, NaN and inf
        mean no measurement.
    camera : PinholeCamera or OrthographicCamera of the image (its size must be W x H).
    cam_from_world : pose of the view; when given, points are returned in the world frame
        (``cam_from_world.inverse().apply(points_in_cam)``), the inverse of
        ``zbuffer(camera, cam_from_world, points_in_world)``.
    max_depth_m : depths beyond it (strictly greater) count as no measurement.

    Returns
    -------
    points : (H * W, 3) float64, row ``r * W + c`` for pixel (r, c): ``points_in_cam``, or
        ``points_in_world`` with ``cam_from_world``; NaN where not valid.
    valid : (H * W,) bool, pixels that gave a point.

    Raises
    ------
    ValidationError
        An integer image (raw sensor units: convert first), not (H, W), a size that disagrees
        with the camera, or a bad ``max_depth_m``.

    Examples
    --------
    >>> cam = PinholeCamera(width=3, height=2, fx=2.0, fy=2.0, cx=1.0, cy=0.5)
    >>> depth = np.array([[2.0, 0.0, 2.0], [np.nan, 4.0, np.inf]], dtype=np.float32)
    >>> points, valid = unproject_depth(depth, cam)
    >>> valid.tolist()
    [True, False, True, False, True, False]
    >>> points[valid].tolist()
    [[-1.0, -0.5, 2.0], [1.0, -0.5, 2.0], [0.0, 1.0, 4.0]]
    """
    d = _check_depth_image(depth_m, camera)
    max_depth_m = _max_depth(max_depth_m)
    h, w = d.shape
    z = d.astype(np.float64).ravel()
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0) & (z <= max_depth_m)
    idx = np.flatnonzero(valid)
    uv = np.stack([idx % w, idx // w], axis=1).astype(np.float64)
    points_valid = camera.unproject(uv, z[idx])
    got = np.isfinite(points_valid).all(axis=1)  # a distorted pixel may have no undistorted position
    if not got.all():
        valid[idx[~got]] = False
        idx, points_valid = idx[got], points_valid[got]
    if cam_from_world is not None:
        if not isinstance(cam_from_world, Rigid3):
            raise ValidationError(f"cam_from_world: expected a Rigid3, got {type(cam_from_world).__name__}")
        points_valid = cam_from_world.inverse().apply(points_valid)
    points = np.full((h * w, 3), np.nan)
    points[idx] = points_valid
    return points, valid


def unproject_depth_valid(depth_m: Any, camera: Camera, *, cam_from_world: Rigid3 | None = None,
                          max_depth_m: float = float("inf")) -> tuple[np.ndarray, np.ndarray]:
    """The valid pixels of a depth image -> their 3D points and their pixel (row, col).

    Same as :func:`unproject_depth` with the invalid rows left out.

    Returns
    -------
    points : (M, 3) float64, ``points_in_cam`` (or ``points_in_world`` with ``cam_from_world``).
    pixel_rc : (M, 2) int64, (row, col) of each point's pixel, in row-major order.

    Examples
    --------
    >>> cam = PinholeCamera(width=3, height=2, fx=2.0, fy=2.0, cx=1.0, cy=0.5)
    >>> depth = np.array([[2.0, 0.0, 0.0], [0.0, 4.0, 0.0]], dtype=np.float32)
    >>> points, pixel_rc = unproject_depth_valid(depth, cam, cam_from_world=Rigid3(np.eye(3), [0, 0, -1.0]))
    >>> points.tolist(), pixel_rc.tolist()
    ([[-1.0, -0.5, 3.0], [0.0, 1.0, 5.0]], [[0, 0], [1, 1]])
    """
    points, valid = unproject_depth(depth_m, camera, cam_from_world=cam_from_world, max_depth_m=max_depth_m)
    idx = np.flatnonzero(valid)
    w = np.shape(depth_m)[1]
    return points[idx], np.stack([idx // w, idx % w], axis=1).astype(np.int64)
