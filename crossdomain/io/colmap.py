"""COLMAP reconstructions: sparse models (text or binary, read through pycolmap) as views and
as clouds with their tracks, dense ``fused.ply`` clouds with their ``fused.ply.vis``.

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
from crossdomain.core.observations import Observations
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.geometry.convert import camera_from_colmap, rigid_from_colmap
from crossdomain.io.cameras import RigView, _listing as listing


class ColmapWarning(UserWarning):
    """Part of a COLMAP model that was skipped (an image without a pose).

    Examples
    --------
    >>> issubclass(ColmapWarning, UserWarning)
    True
    """


def is_colmap_model(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a folder holding a COLMAP sparse model's files.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> for stem in ("cameras", "images"):
    ...     _ = (folder / f"{stem}.bin").write_bytes(b"")
    >>> is_colmap_model(folder), (folder / "points3D.txt").write_text("") == 0, is_colmap_model(folder)
    (False, True, True)
    """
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

    Examples
    --------
    A text model of two images that see one point (COLMAP's principal point 2, 1.5 is OpenCV's
    1.5, 1.0):

    >>> import tempfile
    >>> model = Path(tempfile.mkdtemp())
    >>> _ = (model / "cameras.txt").write_text("1 PINHOLE 4 3 2 2 2 1.5\\n")
    >>> _ = (model / "images.txt").write_text("1 1 0 0 0 0 0 0 1 a.png\\n2 1.5 1\\n3 1 0 0 0 -1 0 0 1 b.png\\n1.5 1.5 1\\n")
    >>> _ = (model / "points3D.txt").write_text("1 0 0 2 255 0 0 0.5 1 0 3 0\\n")
    >>> views = read_colmap(model)
    >>> [v.name for v in views], (views[0].camera.cx, views[0].camera.cy), views[1].cam_from_world.translation.tolist()
    (['a.png', 'b.png'], (1.5, 1.0), [-1.0, 0.0, 0.0])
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
    """The sparse points of a COLMAP model: ``(points_in_world (P, 3) float64, colors (P, 3) uint8 RGB)``.

    Examples
    --------
    >>> import tempfile
    >>> sparse = Path(tempfile.mkdtemp())
    >>> files = {"cameras": "1 SIMPLE_PINHOLE 4 3 2 2 1.5", "images": "1 1 0 0 0 0 0 0 1 a.png\\n2 1.5 7",
    ...          "points3D": "7 0.5 0 2 10 20 30 0.1 1 0"}
    >>> for stem, text in files.items():
    ...     _ = (sparse / f"{stem}.txt").write_text(text + "\\n")
    >>> xyz, colors = read_colmap_points(sparse)
    >>> xyz.tolist(), colors.tolist()
    ([[0.5, 0.0, 2.0]], [[10, 20, 30]])
    """
    d = _model_dir(model_dir)
    rec = _load_reconstruction(d)
    ids = sorted(rec.points3D)
    xyz = np.array([rec.points3D[i].xyz for i in ids], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([rec.points3D[i].color for i in ids], dtype=np.uint8).reshape(-1, 3)
    return xyz, rgb


def read_colmap_cloud(model_dir: str | os.PathLike) -> tuple[PointCloud, Observations]:
    """The sparse points of a COLMAP model as a cloud, with their tracks.

    Returns
    -------
    cloud : PointCloud in the model's frame, rows ordered by point3D id, with ``colors`` (N, 3)
        uint8, ``track_length`` (N,) int32 (number of observations) and
        ``reprojection_error`` (N,) float32 (pixels; NaN where COLMAP has none).
    observations : Observations of kind ``"tracks"``: for each point the registered images
        (by name) whose features triangulated it; images without a pose are left out.

    Raises
    ------
    FileNotFoundError, FileFormatError
        As :func:`read_colmap`; also a model without 3D points.

    Examples
    --------
    One point seen by both images of a two-image text model:

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "cameras.txt").write_text("1 PINHOLE 4 3 2 2 2 1.5\\n")
    >>> _ = (d / "images.txt").write_text("1 1 0 0 0 0 0 0 1 left.png\\n2 1.5 4\\n2 1 0 0 0 -1 0 0 1 right.png\\n1 1.5 4\\n")
    >>> _ = (d / "points3D.txt").write_text("4 0 0 2 255 0 0 0.5 1 0 2 0\\n")
    >>> cloud, tracks = read_colmap_cloud(d)
    >>> cloud.fields["track_length"].tolist(), tracks.image_names, tracks.image_index.tolist()
    ([2], ('left.png', 'right.png'), [0, 1])
    """
    d = _model_dir(model_dir)
    rec = _load_reconstruction(d)
    ids = sorted(rec.points3D)
    if not ids:
        raise FileFormatError(f"{d}: the COLMAP model has no 3D points (points3D is empty)")
    images = {iid: im for iid, im in rec.images.items() if im.has_pose}
    names = sorted(im.name for im in images.values())
    slot = {iid: names.index(im.name) for iid, im in images.items()}
    xyz = np.empty((len(ids), 3))
    rgb = np.empty((len(ids), 3), np.uint8)
    err = np.empty(len(ids), np.float32)
    per_point = []
    for row, pid in enumerate(ids):
        p = rec.points3D[pid]
        xyz[row] = p.xyz
        rgb[row] = p.color
        err[row] = p.error if p.has_error() else np.nan
        per_point.append(sorted({slot[e.image_id] for e in p.track.elements if e.image_id in slot}))
    obs = Observations.from_lists(names, per_point, kind="tracks")
    cloud = PointCloud(xyz, {"colors": rgb, "track_length": obs.track_length(), "reprojection_error": err})
    return cloud, obs


def read_fused_vis(path: str | os.PathLike, num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``fused.ply.vis`` of a COLMAP stereo fusion as CSR: ``indptr`` (N + 1,) int64 and
    ``image_index`` (M,) int32, the indices (into the dense workspace's registered images) of
    the images fused into each point.

    The file is little-endian: uint64 point count, then per point a uint32 count and that many
    uint32 image indices.

    Raises
    ------
    FileFormatError
        Truncated or trailing bytes, or a point count that is not ``num_points``.

    Examples
    --------
    Two points: the first fused from images 0 and 2, the second from image 1:

    >>> import tempfile
    >>> vis = Path(tempfile.mkdtemp()) / "fused.ply.vis"
    >>> _ = vis.write_bytes(np.array([2], "<u8").tobytes() + np.array([2, 0, 2, 1, 1], "<u4").tobytes())
    >>> indptr, image_index = read_fused_vis(vis, 2)
    >>> indptr.tolist(), image_index.tolist()
    ([0, 2, 3], [0, 2, 1])
    >>> try:
    ...     read_fused_vis(vis, 3)
    ... except FileFormatError as exc:
    ...     print(str(exc).split(": ")[-1])
    holds 2 points, its cloud 3
    """
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 8 or (len(data) - 8) % 4:
        raise FileFormatError(f"{p}: not a visibility file ({len(data)} bytes: expected a uint64 count and uint32 words)")
    count = int(np.frombuffer(data, "<u8", 1)[0])
    if count != num_points:
        raise FileFormatError(f"{p}: holds {count:,} points, its cloud {num_points:,}")
    words = np.frombuffer(data, "<u4", offset=8)
    from crossdomain.io._vis import vis_offsets

    indptr, starts, end = vis_offsets(words, count)
    if end < 0:
        raise FileFormatError(f"{p}: truncated at point {-end - 1:,} of {count:,}")
    if end != words.size:
        raise FileFormatError(f"{p}: {4 * (words.size - end)} trailing bytes after {count:,} points")
    keep = np.ones(words.size, bool)
    keep[starts] = False
    return indptr, words[keep].astype(np.int32)


def read_fused_cloud(path: str | os.PathLike, *, model_dir: str | os.PathLike | None = None
                     ) -> tuple[PointCloud, Observations | None]:
    """A dense ``fused.ply`` and, when ``fused.ply.vis`` lies beside it, its visibility.

    The ``.vis`` indices count the registered images of the dense workspace's sparse model in
    COLMAP's order (``Reconstruction.reg_image_ids()``); that model is ``model_dir``, by default
    the ``sparse`` folder beside the ``.ply`` (COLMAP's ``dense/`` layout). Without a ``.vis``
    the observations are None.

    Raises
    ------
    FileFormatError
        An unreadable ``.vis``, one whose indices exceed the model's images, or a ``.vis``
        without a model to name its images (the message says where it looked).

    Examples
    --------
    A ``fused.ply`` without its ``.vis`` reads as a cloud without observations:

    >>> import tempfile
    >>> from crossdomain.io.ply import write_ply
    >>> fused = write_ply(PointCloud([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0]]), Path(tempfile.mkdtemp()) / "fused.ply")
    >>> cloud, observations = read_fused_cloud(fused)
    >>> len(cloud), observations
    (2, None)
    """
    from crossdomain.io.ply import read_ply

    p = Path(path)
    cloud = read_ply(p)
    vis = p.with_name(p.name + ".vis")
    if not vis.is_file():
        return cloud, None
    indptr, image_index = read_fused_vis(vis, len(cloud))
    model = Path(model_dir) if model_dir is not None else p.parent / "sparse"
    if not is_colmap_model(model):
        raise FileFormatError(f"{vis}: the image indices need the dense workspace's sparse model; none at {model} "
                              "(pass model_dir)")
    rec = _load_reconstruction(_model_dir(model))
    names = [rec.images[i].name for i in rec.reg_image_ids()]
    top = int(image_index.max()) if image_index.size else -1
    if top >= len(names):
        raise FileFormatError(f"{vis}: image index {top} but {model} has {len(names)} registered images")
    return cloud, Observations(tuple(names), indptr, image_index, kind="vis")
