"""Undistorted (pinhole) images for segmenters that assume a pinhole camera (OpenCV remap)."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.io.atomic import write_atomic
from crossdomain.io.cameras import RigView


def undistorted_camera(camera: PinholeCamera, *, alpha: float = 0.0) -> PinholeCamera:
    """The pinhole camera (same image size, no distortion) that undistorted images have.

    Parameters
    ----------
    camera : a camera with or without distortion.
    alpha : 0 keeps only pixels that are valid after undistortion (no black border), 1 keeps
        every source pixel (black border); OpenCV's ``getOptimalNewCameraMatrix``, which may
        scale x and y differently (fx != fy) to fill the image at alpha < 1.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> undistorted_camera(cam) == cam
    True
    >>> barrel = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5,
    ...                        distortion=(-0.2, 0.0, 0.0, 0.0))
    >>> new = undistorted_camera(barrel, alpha=1.0)
    >>> new.distortion is None, round(new.fx, 2), round(new.fy, 2), (new.cx, new.cy)
    (True, 40.77, 40.77, (31.5, 23.5))
    """
    import cv2
    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ValidationError(f"alpha: expected a value in [0, 1], got {alpha}")
    if camera.distortion is None:
        return camera
    k, _ = cv2.getOptimalNewCameraMatrix(camera.K, camera.distortion_array, camera.size, alpha, camera.size)
    return PinholeCamera.from_K(k, camera.width, camera.height)


@dataclass(frozen=True, eq=False)
class Undistorter:
    """Undistortion maps of one camera, computed once and applied to many images.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5,
    ...                     distortion=(-0.2, 0.0, 0.0, 0.0))
    >>> und = Undistorter(cam)
    >>> und(np.zeros((48, 64, 3), np.uint8)).shape, und.target.distortion
    ((48, 64, 3), None)
    """

    camera: PinholeCamera
    alpha: float = 0.0
    target: PinholeCamera = field(init=False)
    _maps: Any = field(init=False, repr=False)

    def __post_init__(self) -> None:
        import cv2
        target = undistorted_camera(self.camera, alpha=self.alpha)
        object.__setattr__(self, "target", target)
        maps = None
        if self.camera.distortion is not None:
            maps = cv2.initUndistortRectifyMap(self.camera.K, self.camera.distortion_array, None, target.K,
                                               self.camera.size, cv2.CV_32FC1)
        object.__setattr__(self, "_maps", maps)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Undistort an (H, W[, C]) image of :attr:`camera`; returns the image of :attr:`target`."""
        import cv2
        self.camera.check_image(image)
        if self._maps is None:
            return np.array(image, copy=True)
        return cv2.remap(np.asarray(image), self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def undistort_image(image: np.ndarray, camera: PinholeCamera, *, alpha: float = 0.0) -> tuple[np.ndarray, PinholeCamera]:
    """Undistort one (H, W[, C]) image; returns ``(image, pinhole camera of that image)``.

    For many images of one camera, build an :class:`Undistorter` once instead.

    Examples
    --------
    A grey photo of a barrel-distorted camera: at ``alpha=1`` every source pixel is kept and the
    middle of the top edge, beyond the source image, is black; at ``alpha=0`` no pixel is.

    >>> barrel = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5,
    ...                        distortion=(-0.2, 0.0, 0.0, 0.0))
    >>> image = np.full((48, 64), 200, np.uint8)
    >>> full, camera = undistort_image(image, barrel, alpha=1.0)
    >>> int(full[24, 32]), int(full[0, 32]), camera.distortion, round(camera.fx, 2)
    (200, 0, None, 40.77)
    >>> int(undistort_image(image, barrel)[0].min())
    200
    """
    undistorter = Undistorter(camera, alpha=alpha)
    return undistorter(image), undistorter.target


def undistort_views(views: Sequence[RigView], images_dir: str | os.PathLike, out_dir: str | os.PathLike, *,
                    alpha: float = 0.0, progress: bool = True) -> list[RigView]:
    """Write undistorted copies of the views' images and return the views of those copies.

    Parameters
    ----------
    views : views with pinhole cameras; ``name`` is relative to ``images_dir``.
    images_dir : folder of the original images.
    out_dir : folder for the undistorted images (created); the same relative names are used.
        Images of cameras without distortion are copied unchanged.
    alpha : see :func:`undistorted_camera`.
    progress : show a progress bar.

    Returns
    -------
    list of RigView: the same names and poses, pinhole cameras without distortion.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core import Rigid3
    >>> from crossdomain.io.images import write_image
    >>> barrel = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5,
    ...                        distortion=(-0.2, 0.0, 0.0, 0.0))
    >>> pinhole = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> views = [RigView("a.png", barrel, Rigid3.identity()), RigView("b.png", pinhole, Rigid3.identity())]
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     (Path(tmp) / "photos").mkdir()
    ...     for v in views:
    ...         _ = write_image(Path(tmp) / "photos" / v.name, np.full((48, 64, 3), 200, np.uint8))
    ...     new = undistort_views(views, Path(tmp) / "photos", Path(tmp) / "pinhole", alpha=1.0, progress=False)
    ...     written = sorted(p.name for p in (Path(tmp) / "pinhole").iterdir())
    >>> [(v.name, v.camera.distortion, round(v.camera.fx, 2)) for v in new], written
    ([('a.png', None, 40.77), ('b.png', None, 50.0)], ['a.png', 'b.png'])
    """
    from tqdm import tqdm

    from crossdomain.io.cameras import check_images
    from crossdomain.io.images import read_image, write_image

    src, dst = Path(images_dir), Path(out_dir)
    check_images([v.name for v in views], src, what="views")
    if dst.resolve() == src.resolve():
        raise ValidationError(f"out_dir: must differ from images_dir ({src}), the originals would be overwritten")
    dst.mkdir(parents=True, exist_ok=True)
    undistorters: dict[Any, Undistorter] = {}
    out = []
    for view in tqdm(views, desc="undistort", unit="image", disable=not progress):
        if not isinstance(view.camera, PinholeCamera):
            raise ValidationError(f"{view.name}: expected a PinholeCamera, got {type(view.camera).__name__}")
        key = view.camera_id if view.camera_id is not None else id(view.camera)
        if key not in undistorters:
            undistorters[key] = Undistorter(view.camera, alpha=alpha)
        und = undistorters[key]
        target = dst / view.name
        target.parent.mkdir(parents=True, exist_ok=True)
        if view.camera.distortion is None:
            write_atomic(target, lambda tmp, name=view.name: shutil.copyfile(src / name, tmp))
        else:
            image = read_image(src / view.name)
            try:
                und.camera.check_image(image, name=view.name)
            except ValidationError as exc:
                raise ValidationError(f"{src / view.name}: {exc}") from None
            write_image(target, und(image))
        out.append(RigView(view.name, und.target, view.cam_from_world, view.camera_id))
    return out
