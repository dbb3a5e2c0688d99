"""COLMAP sparse models (text or binary, read through pycolmap) as views and rigs.

Camera models map to :class:`~crossdomain.core.camera.PinholeCamera` with OpenCV distortion
(COLMAP's OPENCV and FULL_OPENCV models are OpenCV's equations with the same parameter order):

============== ===================================== ==========================================
COLMAP model   COLMAP parameters                     PinholeCamera
============== ===================================== ==========================================
SIMPLE_PINHOLE f, cx, cy                             fx = fy = f
PINHOLE        fx, fy, cx, cy
SIMPLE_RADIAL  f, cx, cy, k                          distortion (k, 0, 0, 0)
RADIAL         f, cx, cy, k1, k2                     distortion (k1, k2, 0, 0)
OPENCV         fx, fy, cx, cy, k1, k2, p1, p2        distortion (k1, k2, p1, p2)
FULL_OPENCV    fx, fy, cx, cy, k1, k2, p1, p2,       distortion (k1, k2, p1, p2, k3, k4, k5, k6)
               k3, k4, k5, k6
============== ===================================== ==========================================

Every other model (the fisheye ones, FOV, THIN_PRISM_FISHEYE, ...) is an
:class:`~crossdomain.core.errors.UnsupportedFormatError` naming the model. COLMAP puts the centre
of the top-left pixel at (0.5, 0.5), OpenCV at (0, 0): ``cx = cx_colmap - 0.5`` (and cy). The
conversions themselves are :mod:`crossdomain.geometry.convert`'s (``camera_from_colmap``,
``rigid_from_colmap``); this module reads model folders and builds views and rigs from them.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from calibration._common import CalibrationWarning, listing
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.geometry.convert import camera_from_colmap, rigid_from_colmap
from crossdomain.io.cameras import Rig, RigView, check_images

_MODEL_FILES = ("cameras", "images", "points3D")


def _model_dir(model_dir: str | os.PathLike) -> Path:
    d = Path(model_dir)
    if not d.exists():
        raise FileNotFoundError(f"COLMAP model folder {d} does not exist")
    if not d.is_dir():
        raise FileFormatError(f"{d}: expected a COLMAP sparse model folder (cameras, images, points3D .bin or .txt), "
                              "got a file")
    present = sorted(p.name for p in d.iterdir() if p.is_file())
    missing = [f"{stem}.bin/.txt" for stem in _MODEL_FILES
               if not any((d / f"{stem}{ext}").is_file() for ext in (".bin", ".txt"))]
    if missing:
        found = ", ".join(present[:8]) + (" ..." if len(present) > 8 else "") if present else "nothing"
        raise FileFormatError(f"{d}: not a COLMAP sparse model, missing {', '.join(missing)} (found: {found})")
    return d


def _load_reconstruction(d: Path) -> Any:
    import pycolmap
    try:
        return pycolmap.Reconstruction(str(d))
    except Exception as exc:  # pycolmap raises ValueError, IndexError, RuntimeError... on broken files
        raise FileFormatError(f"{d}: COLMAP model unreadable ({' '.join(str(exc).split())})") from None


def read_colmap(model_dir: str | os.PathLike) -> list[RigView]:
    """The registered images of a COLMAP sparse model as views, sorted by image name.

    Parameters
    ----------
    model_dir : folder with ``cameras``, ``images`` and ``points3D`` as ``.bin`` or ``.txt``
        (``rigs`` and ``frames`` too for COLMAP >= 3.12 models; pycolmap prefers binary).

    Returns
    -------
    list of RigView: image name as COLMAP stores it (relative to the image folder of the
    reconstruction), PinholeCamera (OpenCV pixel convention), ``cam_from_world``; ``camera_id``
    is COLMAP's camera id. Images without a pose are skipped with a warning.

    Raises
    ------
    FileNotFoundError
        No such folder.
    FileFormatError
        Missing model files, an unreadable model, a model without registered images.
    UnsupportedFormatError
        A registered image whose camera model has no pinhole equivalent (the message names the
        model and its images).
    """
    d = _model_dir(model_dir)
    rec = _load_reconstruction(d)
    images = sorted(rec.images.values(), key=lambda im: im.name)
    unposed = [im.name for im in images if not im.has_pose]
    if unposed:
        warnings.warn(f"{d}: {len(unposed)} images without a pose skipped: {listing(unposed)}", CalibrationWarning,
                      stacklevel=2)
    posed = [im for im in images if im.has_pose]
    if not posed:
        raise FileFormatError(f"{d}: the COLMAP model has no registered images ({len(images)} images in total)")
    cameras: dict[int, PinholeCamera] = {}
    for cid in sorted({im.camera_id for im in posed}):
        try:
            cameras[cid] = camera_from_colmap(rec.cameras[cid])
        except UnsupportedFormatError as exc:
            users = [im.name for im in posed if im.camera_id == cid]
            raise UnsupportedFormatError(f"{d}: camera {cid} ({listing(users)}): {exc}") from None
        except ValidationError as exc:
            raise FileFormatError(f"{d}: camera {cid}: {exc}") from None
    views = []
    for im in posed:
        try:
            cam_from_world = rigid_from_colmap(im.cam_from_world())
        except ValidationError as exc:
            raise FileFormatError(f"{d}: image {im.name!r}: cam_from_world: {exc}") from None
        views.append(RigView(im.name, cameras[im.camera_id], cam_from_world, str(im.camera_id)))
    return views


def read_colmap_points(model_dir: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """The sparse points of a COLMAP model: ``(points_in_world (P, 3) float64, colors (P, 3) uint8 RGB)``."""
    d = _model_dir(model_dir)
    rec = _load_reconstruction(d)
    ids = sorted(rec.points3D)
    xyz = np.array([rec.points3D[i].xyz for i in ids], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([rec.points3D[i].color for i in ids], dtype=np.uint8).reshape(-1, 3)
    return xyz, rgb


def rig_from_colmap(model_dir: str | os.PathLike, *, images_dir: str | os.PathLike | None = None,
                    undistort_to: str | os.PathLike | None = None, alpha: float = 0.0,
                    progress: bool = True) -> Rig:
    """A rig from a COLMAP sparse model, optionally with undistorted copies of its images.

    Parameters
    ----------
    model_dir : the sparse model folder (see :func:`read_colmap`).
    images_dir : the reconstruction's image folder; when given, every image must exist there.
    undistort_to : write undistorted (pinhole) copies of the images into this folder and return
        their views; needs ``images_dir``.
    alpha : 0 crops undistorted images to valid pixels, 1 keeps every source pixel.
    progress : progress bar while undistorting.

    Returns
    -------
    Rig whose metadata records the model folder and whether the images were undistorted.
    """
    from calibration.undistort import undistort_views
    views = read_colmap(model_dir)
    metadata: dict = {"source": "colmap", "model_dir": str(Path(model_dir).resolve())}
    if undistort_to is not None:
        if images_dir is None:
            raise ValidationError("undistort_to: needs images_dir, the folder of the model's images")
        views = undistort_views(views, images_dir, undistort_to, alpha=alpha, progress=progress)
        metadata.update(undistorted=True, images_dir=str(Path(undistort_to).resolve()))
    elif images_dir is not None:
        check_images([v.name for v in views], images_dir, what=f"COLMAP model {model_dir}")
        metadata["images_dir"] = str(Path(images_dir).resolve())
    return Rig(tuple(views), metadata=metadata)
