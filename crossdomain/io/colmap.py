"""COLMAP sparse models (text or binary, read through pycolmap) as views.

This is the reading half; ``calibration.colmap`` adds rigs and undistorted images on top. It
lives in the io layer so that ``crossdomain transfer --rig MODEL_DIR`` can read a model folder
directly. Camera models map to :class:`~crossdomain.core.camera.PinholeCamera` through
:func:`crossdomain.geometry.convert.camera_from_colmap` (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL,
RADIAL, OPENCV, FULL_OPENCV; other models are an UnsupportedFormatError naming the model), with
COLMAP's (0.5, 0.5) pixel-centre convention converted to OpenCV's (0, 0).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.geometry.convert import camera_from_colmap, rigid_from_colmap
from crossdomain.io.cameras import RigView, _listing as listing


class ColmapWarning(UserWarning):
    """Part of a COLMAP model that was skipped (an image without a pose)."""


def is_colmap_model(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a folder holding a COLMAP sparse model's files."""
    d = Path(path)
    return d.is_dir() and all(any((d / f"{stem}{ext}").is_file() for ext in (".bin", ".txt")) for stem in _MODEL_FILES)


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
        warnings.warn(f"{d}: {len(unposed)} images without a pose skipped: {listing(unposed)}", ColmapWarning,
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
