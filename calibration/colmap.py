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
conversions themselves are :mod:`crossdomain.geometry.convert`'s and the reading is
:mod:`crossdomain.io.colmap`'s (re-exported here); this module builds rigs from them.
"""

from __future__ import annotations

import os
from pathlib import Path

from crossdomain.core.errors import ValidationError
from crossdomain.io.cameras import Rig, check_images
from crossdomain.io.colmap import ColmapWarning, read_colmap, read_colmap_points

__all__ = ["ColmapWarning", "read_colmap", "read_colmap_points", "rig_from_colmap"]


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

    Examples
    --------
    A synthetic two-view model written with pycolmap and read back:

    >>> import tempfile
    >>> from crossdomain.synthetic.occlusion import sfm_spheres_scene, write_colmap_model
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     rig = rig_from_colmap(write_colmap_model(sfm_spheres_scene(50, views=2), Path(tmp) / "sparse"))
    >>> [v.name for v in rig.views], rig.metadata["source"], rig.views[0].camera.cx   # OpenCV pixel centres
    (['view000.png', 'view001.png'], 'colmap', 399.5)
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
