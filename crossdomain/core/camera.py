"""Camera parameter types: the pinhole camera with OpenCV distortion and the orthographic camera.

Conventions, fixed here once for the whole toolkit:

- Camera frame: OpenCV's, x right, y down, z forward (depth = z in metres).
- Pixel coordinates (u, v) = (column, row), OpenCV's: the *centre* of the top-left pixel is
  (0, 0), so pixel (row r, col c) covers u in [c - 0.5, c + 0.5). COLMAP puts that centre at
  (0.5, 0.5); the COLMAP converters add/subtract the half pixel at that boundary only.
- Distortion: OpenCV's coefficient order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.

Both cameras map points *in the camera frame* to pixels; poses (``cam_from_world``) are separate
:class:`~crossdomain.core.rigid.Rigid3` objects, so one camera serves many views.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_array, positive, positive_int

#: Kernel codes for :meth:`PinholeCamera.as_array` / :meth:`OrthographicCamera.as_array`.
MODEL_PINHOLE = 0
MODEL_ORTHOGRAPHIC = 1

#: Length of the parameter vector handed to compiled kernels:
#: ``[model, fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]``.
KERNEL_PARAMS = 13


def _distortion_tuple(distortion: Any) -> tuple[float, ...] | None:
    if distortion is None:
        return None
    d = np.asarray(distortion, dtype=np.float64).ravel()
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
            object.__setattr__(self, name, positive(getattr(self, name), name=name))
        for name in ("cx", "cy"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise ValidationError(f"{name}: expected a finite number, got {v}")
            object.__setattr__(self, name, v)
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
        """Raise if ``image`` (H, W[, C]) is not the size of this camera."""
        shape = np.shape(image)
        if len(shape) < 2 or shape[0] != self.height or shape[1] != self.width:
            raise ValidationError(
                f"{name}: size {shape[1] if len(shape) > 1 else '?'}x{shape[0] if shape else '?'} "
                f"disagrees with the camera's {self.width}x{self.height}")

    # projection ---------------------------------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised (N, 2) image coordinates -> distorted normalised coordinates (OpenCV model)."""
        if self.distortion is None:
            return xy
        k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(np.asarray(self.distortion), (0, 8 - len(self.distortion)))
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def undistort(self, xy_distorted: np.ndarray, *, iterations: int = 20) -> np.ndarray:
        """Inverse of :meth:`distort` by fixed-point iteration (as ``cv2.undistortPoints``)."""
        if self.distortion is None:
            return xy_distorted
        k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(np.asarray(self.distortion), (0, 8 - len(self.distortion)))
        xd, yd = xy_distorted[:, 0], xy_distorted[:, 1]
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            icdist = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x = (xd - dx) * icdist
            y = (yd - dy) * icdist
        return np.stack([x, y], axis=1)

    def project(self, points_in_cam: Any) -> np.ndarray:
        """(N, 3) points in the camera frame -> (N, 2) float64 pixels (u, v).

        Rows with z <= 0 (on or behind the camera plane) come back as NaN; rows are never dropped.
        Pixels outside the image are returned as they are (see :meth:`in_image`).
        """
        from crossdomain.core.validation import as_points
        p = as_points(points_in_cam, name="points_in_cam")
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / z[:, None]
        xy = self.distort(xy)
        uv = np.empty_like(xy)
        uv[:, 0] = self.fx * xy[:, 0] + self.cx
        uv[:, 1] = self.fy * xy[:, 1] + self.cy
        uv[z <= 0] = np.nan
        return uv

    def unproject(self, pixels: Any, depth: Any) -> np.ndarray:
        """(N, 2) pixels (u, v) and (N,) depths z in metres -> (N, 3) points in the camera frame.

        ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy`` (after undistortion when the camera has
        distortion).
        """
        uv = as_array(pixels, name="pixels", shape=(None, 2))
        z = as_array(depth, name="depth", shape=(uv.shape[0],), finite=False)
        xy = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)
        xy = self.undistort(xy)
        return np.concatenate([xy * z[:, None], z[:, None]], axis=1)

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """(N,) bool: pixel coordinates that fall on a pixel of the image (NaN -> False)."""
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
        object.__setattr__(self, "m_per_px", positive(self.m_per_px, name="m_per_px"))
        object.__setattr__(self, "cx", float(self.cx))
        object.__setattr__(self, "cy", float(self.cy))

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
        from crossdomain.core.validation import as_points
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

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        u, v = pixels[:, 0], pixels[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def check_image(self, image: np.ndarray, *, name: str = "image") -> None:
        shape = np.shape(image)
        if len(shape) < 2 or shape[0] != self.height or shape[1] != self.width:
            raise ValidationError(f"{name}: shape {shape} disagrees with the camera's {self.width}x{self.height}")

    def to_dict(self) -> dict:
        return {"model": "orthographic", "width": self.width, "height": self.height,
                "m_per_px": self.m_per_px, "cx": self.cx, "cy": self.cy}


Camera = PinholeCamera | OrthographicCamera


def camera_from_dict(d: dict) -> Camera:
    """Inverse of ``camera.to_dict()``."""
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
