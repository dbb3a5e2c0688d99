"""Camera parameter types: the pinhole camera with OpenCV distortion and the orthographic camera.

Conventions, fixed here once for the whole toolkit:

- Camera frame: OpenCV's, x right, y down, z forward (depth = z in metres).
- Pixel coordinates (u, v) = (column, row), OpenCV's: the *centre* of the top-left pixel is
  (0, 0), so pixel (row r, col c) covers u in [c - 0.5, c + 0.5). COLMAP puts that centre at
  (0.5, 0.5); the COLMAP converters add/subtract the half pixel at that boundary only.
- Distortion: OpenCV's coefficient order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, applied to
  normalised coordinates ``(x / z, y / z)`` before the focal lengths and principal point.
  Beyond the radius where the model stops being one-to-one (:attr:`PinholeCamera.valid_radius`)
  the polynomial folds back and would put far off-axis points into the image; there the camera
  projects NaN and unprojects NaN.

Both cameras map points *in the camera frame* to pixels; poses (``cam_from_world``) are separate
:class:`~crossdomain.core.rigid.Rigid3` objects, so one camera serves many views.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from crossdomain.core import _distortion
from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_array, as_points, positive, positive_int

#: Kernel codes for :meth:`PinholeCamera.as_array` / :meth:`OrthographicCamera.as_array`.
MODEL_PINHOLE = 0
MODEL_ORTHOGRAPHIC = 1

#: Length of the parameter vector handed to compiled kernels:
#: ``[model, fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]``.
KERNEL_PARAMS = 13


def _item(value: Any) -> Any:
    """NumPy scalars as Python numbers, so that messages read ``-5.0``, not ``np.float64(-5.0)``."""
    return value.item() if isinstance(value, np.generic) else value


def _finite_float(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name}: expected a finite number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValidationError(f"{name}: expected a finite number, got {v}")
    return v


def _distortion_tuple(distortion: Any) -> tuple[float, ...] | None:
    if distortion is None:
        return None
    try:
        d = np.asarray(distortion, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise ValidationError(f"distortion: expected OpenCV coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), "
                              f"got {distortion!r:.80}") from None
    if d.size not in (4, 5, 8):
        raise ValidationError(
            f"distortion: expected 4, 5 or 8 OpenCV coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {d.size}")
    if not np.isfinite(d).all():
        raise ValidationError("distortion: contains NaN or inf")
    if not d.any():
        return None
    return tuple(float(x) for x in d)


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with optional OpenCV distortion.

    Parameters
    ----------
    width, height : image size in pixels.
    fx, fy : focal lengths in pixels (> 0).
    cx, cy : principal point in pixels, OpenCV convention (top-left pixel centre at (0, 0)).
    distortion : OpenCV coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``; None or all
        zeros means none.

    Examples
    --------
    >>> cam = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)
    >>> cam.project(np.array([[0.0, 0.0, 2.0], [1.0, 0.5, 2.0]])).tolist()
    [[319.5, 239.5], [569.5, 364.5]]
    >>> cam.unproject(np.array([[569.5, 364.5]]), np.array([2.0])).tolist()
    [[1.0, 0.5, 2.0]]
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", positive_int(self.width, name="width"))
        object.__setattr__(self, "height", positive_int(self.height, name="height"))
        for name in ("fx", "fy"):
            object.__setattr__(self, name, positive(_item(getattr(self, name)), name=name))
        for name in ("cx", "cy"):
            object.__setattr__(self, name, _finite_float(getattr(self, name), name))
        object.__setattr__(self, "distortion", _distortion_tuple(self.distortion))

    # construction -------------------------------------------------------------------------
    @classmethod
    def from_K(cls, K: Any, width: int, height: int, distortion: Any = None) -> "PinholeCamera":
        """From a (3, 3) intrinsic matrix (zero skew)."""
        k = as_array(K, name="K", shape=(3, 3))
        if abs(k[0, 1]) > 1e-9 or abs(k[1, 0]) > 1e-9 or abs(k[2, 0]) > 1e-9 or abs(k[2, 1]) > 1e-9 \
                or abs(k[2, 2] - 1) > 1e-9:
            raise ValidationError(f"K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {k.tolist()}")
        return cls(width=width, height=height, fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2],
                   distortion=distortion)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion_array(self) -> np.ndarray:
        """(5,) or (8,) float64 OpenCV coefficients (zeros when undistorted)."""
        if self.distortion is None:
            return np.zeros(5)
        d = np.asarray(self.distortion)
        return np.concatenate([d, [0.0]]) if d.size == 4 else d

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    @property
    def valid_radius(self) -> float:
        """Normalised radius ``sqrt(x^2 + y^2) / z`` (tan of the angle off the optical axis)
        inside which the distortion is one-to-one; inf without distortion.

        It is the radius of the largest disc on which the distortion's Jacobian determinant (and
        the rational model's denominator) stays positive, searched up to 100 (89.4 degrees);
        without tangential terms, the first radius where ``r * radial(r^2)`` stops increasing.
        Points beyond it project to NaN: OpenCV's ``projectPoints`` would fold them back into
        the image. Computed once per distortion (about 0.1 s) and cached.

        Examples
        --------
        >>> cam = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5,
        ...                     distortion=(-0.1, 0.0, 0.0, 0.0))
        >>> round(cam.valid_radius, 6)  # d/dr (r - 0.1 r^3) = 0 at r = sqrt(1 / 0.3)
        1.825742
        """
        if self.distortion is None:
            return float("inf")
        return _distortion.valid_radius(self.distortion)

    def as_array(self) -> np.ndarray:
        """(13,) float64 parameter vector for compiled kernels (see :data:`KERNEL_PARAMS`)."""
        p = np.zeros(KERNEL_PARAMS)
        p[:5] = [MODEL_PINHOLE, self.fx, self.fy, self.cx, self.cy]
        if self.distortion is not None:
            d = np.zeros(8)
            d[:len(self.distortion)] = self.distortion
            # kernel order: k1 k2 p1 p2 k3 k4 k5 k6, as OpenCV
            p[5:13] = d
        return p

    # image changes ------------------------------------------------------------------------
    def resized(self, width: int, height: int) -> "PinholeCamera":
        """The camera of the same image resized to ``width`` x ``height`` (pixel-centre exact).

        With OpenCV centres at integer coordinates, a pixel edge is at -0.5, so
        ``c' = (c + 0.5) * s - 0.5``.
        """
        width, height = positive_int(width, name="width"), positive_int(height, name="height")
        sx, sy = width / self.width, height / self.height
        return replace(self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def cropped(self, x0: int, y0: int, width: int, height: int) -> "PinholeCamera":
        """The camera of ``image[y0:y0 + height, x0:x0 + width]``."""
        x0, y0 = int(x0), int(y0)
        width, height = positive_int(width, name="width"), positive_int(height, name="height")
        if x0 < 0 or y0 < 0 or x0 + width > self.width or y0 + height > self.height:
            raise ValidationError(
                f"crop ({x0}, {y0}, {width}, {height}): outside the {self.width}x{self.height} image")
        return replace(self, width=width, height=height, cx=self.cx - x0, cy=self.cy - y0)

    def check_image(self, image: np.ndarray, *, name: str = "image") -> None:
        """Raise if ``image`` (H, W[, C]) is not the size of this camera.

        Examples
        --------
        >>> PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0).check_image(np.zeros((4, 3)))
        Traceback (most recent call last):
        ...
        crossdomain.core.errors.ValidationError: image: shape (4, 3) (3x4 pixels) disagrees with the camera's 4x3 (expected shape (3, 4[, C]))
        """
        _check_image_size(image, self.width, self.height, name)

    # projection ---------------------------------------------------------------------------
    def distort(self, xy: Any) -> np.ndarray:
        """Normalised (N, 2) coordinates ``(x / z, y / z)`` -> distorted normalised coordinates.

        OpenCV's model: ``radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)``,
        ``x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)``, ``y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y``.
        No field-of-view check here (see :meth:`project`).
        """
        xy = as_array(xy, name="xy", shape=(None, 2))
        if self.distortion is None:
            return xy.copy()
        return _distortion.distort_normalised(xy, _distortion.coefficients(self.distortion))

    def undistort(self, xy_distorted: Any) -> np.ndarray:
        """Inverse of :meth:`distort`: distorted normalised (N, 2) -> undistorted normalised (N, 2).

        Solved to machine precision inside :attr:`valid_radius`; rows with no inverse there
        (or NaN input) come back as NaN. Agrees with ``cv2.undistortPoints`` run to convergence
        (its default stops after 5 iterations).

        Examples
        --------
        >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5,
        ...                     distortion=(-0.2, 0.05, 0.001, -0.002, 0.01))
        >>> xy = np.array([[0.3, -0.2], [0.0, 0.0]])
        >>> bool(np.abs(cam.undistort(cam.distort(xy)) - xy).max() < 1e-14)
        True
        """
        xy_distorted = as_array(xy_distorted, name="xy_distorted", shape=(None, 2), finite=False)
        if self.distortion is None:
            return xy_distorted.copy()
        return self._undistort(xy_distorted)

    def undistort_pixels(self, pixels: Any) -> np.ndarray:
        """(N, 2) pixels of this (distorted) camera -> (N, 2) pixels of the same camera without
        distortion (``cv2.undistortPoints(..., P=K)``); NaN where there is no inverse."""
        uv = as_array(pixels, name="pixels", shape=(None, 2), finite=False)
        xy = self._normalised(uv)
        if self.distortion is not None:
            xy = self._undistort(xy)
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def _undistort(self, xy: np.ndarray) -> np.ndarray:
        return _distortion.undistort_normalised(xy, _distortion.coefficients(self.distortion), self.valid_radius)

    def _normalised(self, uv: np.ndarray) -> np.ndarray:
        return np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)

    def project(self, points_in_cam: Any) -> np.ndarray:
        """(N, 3) points in the camera frame -> (N, 2) float64 pixels (u, v).

        ``u = fx x_d + cx``, ``v = fy y_d + cy`` with ``(x_d, y_d)`` the distorted ``(x / z, y / z)``
        (equal to ``cv2.projectPoints`` with zero rvec / tvec). Rows with z <= 0 (on or behind
        the camera plane) or off-axis beyond :attr:`valid_radius` come back as NaN; rows are
        never dropped. Pixels outside the image are returned as they are (see :meth:`in_image`).

        Raises ``ValidationError`` for a wrong shape or NaN / inf coordinates.
        """
        p = as_points(points_in_cam, name="points_in_cam")
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / z[:, None]
        bad = ~(z > 0)
        if self.distortion is not None:
            with np.errstate(invalid="ignore"):
                bad |= ~(np.hypot(xy[:, 0], xy[:, 1]) < self.valid_radius)
            xy = _distortion.distort_normalised(xy, _distortion.coefficients(self.distortion))
        uv = np.empty_like(xy)
        uv[:, 0] = self.fx * xy[:, 0] + self.cx
        uv[:, 1] = self.fy * xy[:, 1] + self.cy
        uv[bad] = np.nan
        return uv

    def unproject(self, pixels: Any, depth: Any) -> np.ndarray:
        """(N, 2) pixels (u, v) and (N,) depths z in metres -> (N, 3) points in the camera frame.

        ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy`` (undistorted first when the camera has
        distortion). Depth is the z coordinate, not the distance along the ray. NaN / inf depths
        and pixels with no undistorted position give NaN / inf rows (rows are never dropped).
        """
        uv = as_array(pixels, name="pixels", shape=(None, 2))
        z = as_array(depth, name="depth", shape=(uv.shape[0],), finite=False)
        xy = self._normalised(uv)
        if self.distortion is not None:
            xy = self._undistort(xy)
        return np.concatenate([xy * z[:, None], z[:, None]], axis=1)

    def in_image(self, pixels: Any) -> np.ndarray:
        """(N,) bool: pixel coordinates that fall on a pixel of the image (NaN -> False).

        With pixel centres at integers the image covers ``-0.5 <= u < width - 0.5`` and
        ``-0.5 <= v < height - 0.5``; ``np.rint`` of an inside pixel is a valid (col, row).
        """
        pixels = as_array(pixels, name="pixels", shape=(None, 2), finite=False)
        u, v = pixels[:, 0], pixels[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def to_dict(self) -> dict:
        d: dict = {"model": "pinhole", "width": self.width, "height": self.height,
                   "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        if self.distortion is not None:
            d["distortion"] = list(self.distortion)
        return d


@dataclass(frozen=True)
class OrthographicCamera:
    """An orthographic camera for bird's-eye rasters.

    A point in the camera frame maps to ``u = x / m_per_px + cx``, ``v = y / m_per_px + cy``
    with depth ``z`` (the camera looks along +z, like the pinhole camera, so the same z-buffer
    serves both). :meth:`birds_eye` builds the camera and its ``cam_from_world`` for a top-down
    view of a region.

    Parameters
    ----------
    width, height : raster size in pixels.
    m_per_px : ground sampling distance, metres per pixel.
    cx, cy : pixel coordinates of the camera frame's origin (OpenCV pixel-centre convention).

    Examples
    --------
    >>> cam, cam_from_world = OrthographicCamera.birds_eye((0.0, 0.0, 10.0, 5.0), m_per_px=0.5)
    >>> (cam.width, cam.height)
    (20, 10)
    >>> cam.project(cam_from_world.apply(np.array([[0.25, 4.75, 0.0]]))).tolist()
    [[0.0, 0.0]]
    """

    width: int
    height: int
    m_per_px: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", positive_int(self.width, name="width"))
        object.__setattr__(self, "height", positive_int(self.height, name="height"))
        object.__setattr__(self, "m_per_px", positive(_item(self.m_per_px), name="m_per_px"))
        object.__setattr__(self, "cx", _finite_float(self.cx, "cx"))
        object.__setattr__(self, "cy", _finite_float(self.cy, "cy"))

    @classmethod
    def birds_eye(cls, bounds_xy: Any, *, m_per_px: float, heading_deg: float = 0.0,
                  height_m: float = 1000.0) -> "tuple[OrthographicCamera, Any]":
        """Camera and ``cam_from_world`` looking straight down on a world-frame region.

        Parameters
        ----------
        bounds_xy : (xmin, ymin, xmax, ymax) in world metres (the region in the rotated frame
            when ``heading_deg`` is not 0).
        m_per_px : metres per pixel.
        heading_deg : rotation of the raster about world z, counter-clockwise from east: the
            image's u axis points along this heading.
        height_m : height of the virtual camera above z = 0; points above it are behind it.

        Returns
        -------
        camera : OrthographicCamera whose top-left pixel centre is at (xmin, ymax) + half a pixel.
        cam_from_world : Rigid3; camera x = heading direction, camera y = -(left of heading),
            camera z = -world z, so image rows run from north (top) to south for heading 0.
        """
        from crossdomain.core.rigid import Rigid3
        xmin, ymin, xmax, ymax = (float(v) for v in as_array(bounds_xy, name="bounds_xy", shape=(4,)))
        m_per_px = positive(m_per_px, name="m_per_px")
        if xmax <= xmin or ymax <= ymin:
            raise ValidationError(f"bounds_xy: expected xmin < xmax and ymin < ymax, got {(xmin, ymin, xmax, ymax)}")
        width = max(1, int(np.ceil((xmax - xmin) / m_per_px)))
        height = max(1, int(np.ceil((ymax - ymin) / m_per_px)))
        h = np.deg2rad(heading_deg)
        ex = np.array([np.cos(h), np.sin(h), 0.0])        # image u (right)
        ey = np.array([np.sin(h), -np.cos(h), 0.0])       # image v (down) = -left
        ez = np.array([0.0, 0.0, -1.0])                   # looking down
        rot = np.stack([ex, ey, ez])                      # rows: camera axes in world
        # the frame's origin sits above the region's top-left corner (xmin, ymax) in the rotated frame
        corner_world = xmin * np.array([np.cos(h), np.sin(h), 0]) + ymax * np.array([-np.sin(h), np.cos(h), 0])
        corner_world[2] = height_m
        cam_from_world = Rigid3(rot, -rot @ corner_world)
        return cls(width=width, height=height, m_per_px=m_per_px, cx=-0.5, cy=-0.5), cam_from_world

    def as_array(self) -> np.ndarray:
        """(13,) float64 parameter vector for compiled kernels: fx = fy = 1 / m_per_px."""
        p = np.zeros(KERNEL_PARAMS)
        p[:5] = [MODEL_ORTHOGRAPHIC, 1.0 / self.m_per_px, 1.0 / self.m_per_px, self.cx, self.cy]
        return p

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    def project(self, points_in_cam: Any) -> np.ndarray:
        """(N, 3) points in the camera frame -> (N, 2) pixels; NaN where z <= 0 (behind it)."""
        p = as_points(points_in_cam, name="points_in_cam")
        uv = p[:, :2] / self.m_per_px + np.array([self.cx, self.cy])
        uv[p[:, 2] <= 0] = np.nan
        return uv

    def unproject(self, pixels: Any, depth: Any) -> np.ndarray:
        """(N, 2) pixels and (N,) depths -> (N, 3) points in the camera frame."""
        uv = as_array(pixels, name="pixels", shape=(None, 2))
        z = as_array(depth, name="depth", shape=(uv.shape[0],), finite=False)
        xy = (uv - np.array([self.cx, self.cy])) * self.m_per_px
        return np.concatenate([xy, z[:, None]], axis=1)

    def in_image(self, pixels: Any) -> np.ndarray:
        """(N,) bool: pixel coordinates that fall on a pixel of the raster (NaN -> False)."""
        pixels = as_array(pixels, name="pixels", shape=(None, 2), finite=False)
        u, v = pixels[:, 0], pixels[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def check_image(self, image: np.ndarray, *, name: str = "image") -> None:
        """Raise if ``image`` (H, W[, C]) is not the size of this raster."""
        _check_image_size(image, self.width, self.height, name)

    def to_dict(self) -> dict:
        return {"model": "orthographic", "width": self.width, "height": self.height,
                "m_per_px": self.m_per_px, "cx": self.cx, "cy": self.cy}


Camera = PinholeCamera | OrthographicCamera


def _check_image_size(image: Any, width: int, height: int, name: str) -> None:
    shape = tuple(np.shape(image))
    if len(shape) not in (2, 3) or shape[0] != height or shape[1] != width:
        actual = f"shape {shape}" + (f" ({shape[1]}x{shape[0]} pixels)" if len(shape) >= 2 else "")
        raise ValidationError(
            f"{name}: {actual} disagrees with the camera's {width}x{height} "
            f"(expected shape ({height}, {width}[, C]))")


def camera_from_dict(d: dict) -> Camera:
    """Inverse of ``camera.to_dict()``.

    Examples
    --------
    >>> cam = camera_from_dict({"model": "pinhole", "width": 4, "height": 3,
    ...                         "fx": 2.0, "fy": 2.0, "cx": 1.5, "cy": 1.0})
    >>> type(cam).__name__, cam.width, cam.height, cam.fx
    ('PinholeCamera', 4, 3, 2.0)
    >>> camera_from_dict(cam.to_dict()) == cam
    True
    """
    if not isinstance(d, dict):
        raise ValidationError(f"camera: expected a mapping, got {type(d).__name__}")
    model = d.get("model", "pinhole")
    keys = {"pinhole": ("width", "height", "fx", "fy", "cx", "cy"),
            "orthographic": ("width", "height", "m_per_px", "cx", "cy")}
    if model not in keys:
        raise ValidationError(f"camera model {model!r}: expected one of {sorted(keys)}")
    missing = [k for k in keys[model] if k not in d]
    if missing:
        raise ValidationError(f"camera: missing {', '.join(missing)}")
    if model == "pinhole":
        return PinholeCamera(**{k: d[k] for k in keys[model]}, distortion=d.get("distortion"))
    return OrthographicCamera(**{k: d[k] for k in keys[model]})
