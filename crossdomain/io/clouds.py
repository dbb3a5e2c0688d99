"""``read_cloud`` / ``write_cloud``: one entry point for every cloud format, chosen by extension.

Each format lives in its own module, imported when a file of that format is read or written.
Options that a format does not use are ignored, so a pipeline can pass ``class_map`` and
``crs`` whatever format its user picked.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from crossdomain.core.classmap import ClassMap
from crossdomain.core.observations import Observations
from crossdomain.core.errors import UnsupportedFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud

#: Extension (lower case) -> format name. The suffix of a file picks its reader and writer.
FORMATS: dict[str, str] = {
    ".ply": "ply", ".pcd": "pcd", ".las": "las", ".laz": "las", ".e57": "e57",
    ".xyz": "text", ".txt": "text", ".csv": "text", ".pts": "text", ".bin": "kitti",
}
SUPPORTED_EXTENSIONS: tuple[str, ...] = tuple(sorted(FORMATS))


def cloud_format(path: str | os.PathLike) -> str:
    """The format name (``"ply"``, ``"las"``, ...) that ``path``'s extension selects.

    Raises
    ------
    UnsupportedFormatError
        An extension not in :data:`SUPPORTED_EXTENSIONS`; the message lists them.

    Examples
    --------
    >>> cloud_format("scan.LAZ")
    'las'
    >>> cloud_format("scan.obj")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: scan.obj: unsupported point-cloud extension '.obj'; supported: .bin, .csv, .e57, .las, .laz, .pcd, .ply, .pts, .txt, .xyz
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise UnsupportedFormatError(
            f"{path}: unsupported point-cloud extension {suffix or '(none)'!r}; supported: {', '.join(SUPPORTED_EXTENSIONS)}")
    return FORMATS[suffix]


#: The files of a COLMAP sparse model (binary and text): parts of a model, never a cloud alone.
COLMAP_MODEL_FILES = frozenset(f"{stem}{ext}" for stem in ("cameras", "images", "points3d", "rigs", "frames")
                               for ext in (".bin", ".txt"))


def _refuse_colmap_model_file(path: Path) -> None:
    """A COLMAP model file (``points3D.bin``, ``images.txt``, ...) is no KITTI scan or text table:
    say what it is and point to the model folder.

    Examples
    --------
    >>> _refuse_colmap_model_file(Path("sparse/0/points3D.bin"))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: sparse/0/points3D.bin: a file of the COLMAP model in sparse/0, not a point cloud on its own; give the model folder sparse/0
    """
    if path.name.lower() in COLMAP_MODEL_FILES:
        raise UnsupportedFormatError(f"{path}: a file of the COLMAP model in {path.parent}, not a point cloud on its own; "
                                     f"give the model folder {path.parent}")


def read_cloud(path: str | os.PathLike, *, columns: str | Sequence[str] | None = None,
               class_map: ClassMap | None = None, label_path: str | os.PathLike | None = None,
               crs: str | None = None, delimiter: str | None = None, skip_rows: int = 0,
               bin_layout: str | None = None) -> PointCloud:
    """Read a point cloud; the extension (any case) picks the format.

    Parameters
    ----------
    path : ``.ply``, ``.pcd``, ``.las``, ``.laz``, ``.e57``, ``.xyz`` / ``.txt`` / ``.csv`` /
        ``.pts`` or ``.bin`` (KITTI), or a COLMAP sparse model folder (its points3D with
        ``colors``, ``track_length``, ``reprojection_error``; the tracks themselves come with
        :func:`crossdomain.io.colmap.read_colmap_cloud`).
    columns : text only: column names, e.g. ``"x y z intensity"`` or ``"lat lon alt intensity"``.
    class_map : LAS/LAZ only: map classification codes to ``labels`` through its ASPRS codes.
    label_path : ``.bin`` only: the SemanticKITTI ``.label`` file (found beside the scan, or in
        ``../labels/``, when None).
    crs : text only: target CRS for ``lat lon`` columns (UTM of the data when None), or the CRS
        of ``x y z`` columns.
    delimiter, skip_rows : text only: column separator (sniffed when None), lines to skip first.
    bin_layout : ``.bin`` only: ``"kitti"``, ``"nuscenes"`` or column names such as
        ``"x y z r g b"`` (:mod:`crossdomain.io.bin_layout`); None: nuScenes for ``*.pcd.bin``,
        KITTI for other files whose values look like a KITTI scan, else a one-line refusal.

    Returns
    -------
    PointCloud with ``xyz`` float64 (N, 3), per-point ``fields`` and ``crs`` where the file has one.

    Raises
    ------
    UnsupportedFormatError
        Unknown extension (the message lists the supported ones).
    FileNotFoundError
        No such file.
    IsADirectoryError
        A folder.
    FileFormatError
        A file that cannot be what its extension says (truncated, inconsistent header, ...).

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.xyz"
    >>> _ = write_cloud(PointCloud([[1.0, 2.0, 3.0]], {"intensity": [0.5]}), path)
    >>> read_cloud(path)
    PointCloud(1 points; intensity: float32)
    """
    if Path(path).is_dir():
        from crossdomain.io.colmap import is_colmap_model, read_colmap_cloud
        if is_colmap_model(path):
            return read_colmap_cloud(path)[0]
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, expected a point-cloud file ({', '.join(SUPPORTED_EXTENSIONS)}) "
                                "or a COLMAP model folder")
    _refuse_colmap_model_file(path)
    fmt = cloud_format(path)
    if bin_layout is not None and fmt != "kitti":
        raise ValidationError(f"bin_layout: only for .bin files, got {path}")
    if fmt == "ply":
        from crossdomain.io.ply import read_ply
        return read_ply(path)
    if fmt == "pcd":
        from crossdomain.io.pcd import read_pcd
        return read_pcd(path)
    if fmt == "las":
        from crossdomain.io.las import read_las
        return read_las(path, class_map=class_map)
    if fmt == "e57":
        from crossdomain.io.e57 import read_e57
        return read_e57(path)
    if fmt == "text":
        from crossdomain.io.text import read_text
        return read_text(path, columns=columns, delimiter=delimiter, skip_rows=skip_rows, crs=crs)
    from crossdomain.io.kitti import read_kitti
    return read_kitti(path, label_path=label_path, layout=bin_layout)


def write_cloud(cloud: PointCloud, path: str | os.PathLike, *, class_map: ClassMap | None = None,
                crs: str | None = None, binary: bool = True, scale_m: float | None = None,
                las_version: str | None = None, delimiter: str | None = None,
                las_template: str | os.PathLike | None = None) -> Path:
    """Write a point cloud atomically; the extension (any case) picks the format.

    Parameters
    ----------
    cloud : the cloud. Every field the format can hold is written; E57, PTS and KITTI hold only
        some (a warning names the others).
    path : target file; its folder must exist.
    class_map : LAS/LAZ: ``labels`` -> ASPRS classification codes.
    crs : CRS to record (LAS/LAZ VLR, PLY comment, E57 ``coordinateMetadata``, text comment);
        ``cloud.crs`` when None. PCD and KITTI have no place for one.
    binary : PLY and PCD: binary (True) or ASCII.
    scale_m : LAS/LAZ coordinate resolution in metres; None: the grid of the LAS/LAZ file the
        cloud was read from (``cloud.file_layout``: scales, offsets, point format, VLRs, EVLRs,
        GPS time type), else 0.001 m. Given (or ``las_version``), a new grid.
    las_version : LAS/LAZ: ``"1.2"``, ``"1.3"`` or ``"1.4"``; None: as ``scale_m`` (else 1.4).
    delimiter : text: column separator (``,`` for ``.csv``, space otherwise, when None).
    las_template : LAS/LAZ: a LAS/LAZ file whose version, point format, scales, offsets and VLRs
        to keep (re-exporting a scan without moving its points; :mod:`crossdomain.io.las`).

    Returns
    -------
    The path written.

    Raises
    ------
    UnsupportedFormatError
        Unknown extension.
    ValidationError
        A cloud with NaN coordinates or fields of the wrong length, or a field the format
        cannot store (each writer says which).

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.ply"
    >>> _ = write_cloud(PointCloud([[1.0, 2.0, 3.0]], {"labels": [2]}), path, binary=False)
    >>> read_cloud(path).fields["labels"].tolist()
    [2]
    """
    fmt = cloud_format(path)
    if not isinstance(cloud, PointCloud):
        raise ValidationError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
    cloud = PointCloud(cloud.xyz, cloud.fields, cloud.crs, cloud.file_layout)  # re-checks fields edited in place
    path = Path(path)
    if fmt == "ply":
        from crossdomain.io.ply import write_ply
        return write_ply(cloud, path, binary=binary, crs=crs)
    if fmt == "pcd":
        from crossdomain.io.pcd import write_pcd
        return write_pcd(cloud, path, binary=binary)
    if fmt == "las":
        from crossdomain.io.las import write_las
        return write_las(cloud, path, class_map=class_map, crs=crs, scale_m=scale_m, las_version=las_version,
                         las_template=las_template)
    if fmt == "e57":
        from crossdomain.io.e57 import write_e57
        return write_e57(cloud, path, crs=crs)
    if fmt == "text":
        from crossdomain.io.text import write_text
        return write_text(cloud, path, delimiter=delimiter, crs=crs)
    from crossdomain.io.kitti import write_kitti
    return write_kitti(cloud, path)


def read_cloud_observations(path: str | os.PathLike, *,
                            bin_layout: str | None = None) -> tuple[PointCloud, Observations | None]:
    """``--cloud``: a COLMAP sparse model folder (with its tracks), a ``fused.ply`` (with its
    ``.vis`` when present) or any other cloud file (no observations; ``bin_layout`` as
    :func:`read_cloud`).

    Examples
    --------
    >>> import tempfile
    >>> scan = Path(tempfile.mkdtemp()) / "scan.xyz"
    >>> _ = write_cloud(PointCloud([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]]), scan)
    >>> cloud, observations = read_cloud_observations(scan)
    >>> cloud.xyz[:, 0].tolist(), observations
    ([0.0, 2.0], None)
    """
    from crossdomain.io.colmap import is_colmap_model, read_colmap_cloud, read_fused_cloud

    p = Path(path)
    if p.is_dir() and is_colmap_model(p):
        return read_colmap_cloud(p)
    if p.suffix.lower() == ".ply" and p.with_name(p.name + ".vis").is_file():
        return read_fused_cloud(p)
    return read_cloud(p, bin_layout=bin_layout), None
