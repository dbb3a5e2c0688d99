"""KITTI / SemanticKITTI scans: ``.bin`` (float32 x y z reflectance) and ``.label`` files.

Other ``.bin`` layouts (nuScenes' 5 float32, ScanNet's 6, named columns) are read too; a file
that does not look like the layout it is read as is refused (:mod:`crossdomain.io.bin_layout`).

A ``.label`` file holds one uint32 per point: the low 16 bits are the semantic class id (the
raw SemanticKITTI id, e.g. 10 car, 40 road; 0 is "unlabeled"), the high 16 bits the instance
id (0 for none). They become the int32 fields ``labels`` and ``instance`` unchanged; mapping
raw ids to learning classes is a ClassMap's job, not the reader's.

``read_kitti`` finds the labels of ``velodyne/000000.bin`` in ``000000.label`` beside it or in
SemanticKITTI's ``../labels/000000.label``. ``write_kitti`` writes ``000000.label`` beside the
scan when the cloud has ``labels`` or ``instance``. A ``.bin`` stores float32 coordinates, which
is fine for sensor-frame scans (micrometres at 100 m) but moves survey coordinates by decimetres:
writing refuses coordinates whose float32 rounding exceeds :data:`MAX_ROUNDING_M`.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.atomic import write_atomic
from crossdomain.io.bin_layout import BinLayout, detect_bin_layout, parse_bin_layout, split_columns

#: Largest float32 rounding of a coordinate that :func:`write_kitti` accepts, in metres.
MAX_ROUNDING_M = 1e-3


def read_kitti_label(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a SemanticKITTI ``.label`` file.

    Parameters
    ----------
    path : an existing ``.label`` file (uint32 little-endian per point).

    Returns
    -------
    semantic : (N,) int32, the low 16 bits.
    instance : (N,) int32, the high 16 bits.

    Raises
    ------
    FileFormatError
        A file size that is not a multiple of 4 bytes.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.label"
    >>> _ = write_kitti_label(path, np.array([10, 40]), np.array([3, 0]))
    >>> [a.tolist() for a in read_kitti_label(path)]
    [[10, 40], [3, 0]]
    """
    path = _existing(path)
    raw = _read_array(path, "<u4", 1, "one uint32 label per point")
    return (raw & 0xFFFF).astype(np.int32), (raw >> 16).astype(np.int32)


def write_kitti_label(path: str | os.PathLike, semantic: np.ndarray, instance: np.ndarray | None = None) -> Path:
    """Write a SemanticKITTI ``.label`` file: ``semantic | instance << 16`` as uint32.

    Parameters
    ----------
    path : target ``.label`` file, written atomically.
    semantic : (N,) integers in 0..65535 (0 is SemanticKITTI's "unlabeled"; map our -1 to 0
        first if that is what it means).
    instance : (N,) integers in 0..65535, or None for all 0.

    Raises
    ------
    ValidationError
        Values outside 0..65535, or arrays of different lengths.

    Examples
    --------
    >>> import tempfile
    >>> labels = write_kitti_label(Path(tempfile.mkdtemp()) / "000001.label", np.array([40, 10]), np.array([0, 2]))
    >>> np.fromfile(labels, "<u4").tolist()
    [40, 131082]
    >>> write_kitti_label(labels, np.array([-1, 10]))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: semantic: SemanticKITTI stores 0..65535, got -1..10 (unlabelled -1? SemanticKITTI's 'unlabeled' is 0)
    """
    semantic = _uint16(semantic, "semantic")
    instance = np.zeros_like(semantic) if instance is None else _uint16(instance, "instance")
    if instance.shape != semantic.shape:
        raise ValidationError(f"instance: expected shape {semantic.shape} like semantic, got {instance.shape}")
    packed = (semantic.astype("<u4") | (instance.astype("<u4") << 16)).astype("<u4")
    return write_atomic(Path(path), lambda tmp: packed.tofile(tmp))


def _uint16(values, name: str) -> np.ndarray:
    a = np.asarray(values)
    if a.ndim != 1 or not (np.issubdtype(a.dtype, np.integer) or a.size == 0):
        raise ValidationError(f"{name}: expected (N,) integers, got shape {a.shape} {a.dtype}")
    if a.size and (a.min() < 0 or a.max() > 0xFFFF):
        raise ValidationError(f"{name}: SemanticKITTI stores 0..65535, got {a.min()}..{a.max()}"
                              + (" (unlabelled -1? SemanticKITTI's 'unlabeled' is 0)" if a.min() == -1 else ""))
    return a.astype(np.uint32)


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return path


def _read_array(path: Path, dtype: str, width: int, what: str) -> np.ndarray:
    size = path.stat().st_size
    row = np.dtype(dtype).itemsize * width
    if size % row:
        raise FileFormatError(f"{path}: {size:,} bytes is not a whole number of points "
                              f"({row} bytes each: {what}); truncated?")
    return np.fromfile(path, dtype=dtype)


def label_path_for(scan_path: str | os.PathLike) -> Path | None:
    """The ``.label`` file of a scan: beside it, or SemanticKITTI's ``../labels/<stem>.label``.

    Examples
    --------
    >>> import tempfile
    >>> sequence = Path(tempfile.mkdtemp())
    >>> (sequence / "velodyne").mkdir(); (sequence / "labels").mkdir()
    >>> scan = sequence / "velodyne" / "000007.bin"
    >>> label_path_for(scan) is None
    True
    >>> _ = (sequence / "labels" / "000007.label").write_bytes(b"")
    >>> label_path_for(scan).relative_to(sequence).as_posix()
    'labels/000007.label'
    """
    scan_path = Path(scan_path)
    beside = scan_path.with_suffix(".label")
    if beside.is_file():
        return beside
    if scan_path.parent.name == "velodyne":
        other = scan_path.parent.parent / "labels" / f"{scan_path.stem}.label"
        if other.is_file():
            return other
    return None


def read_kitti(path: str | os.PathLike, *, label_path: str | os.PathLike | None = None,
               layout: str | BinLayout | None = None) -> PointCloud:
    """Read a ``.bin`` scan (KITTI, nuScenes or named float32 columns), with its SemanticKITTI
    labels when there are any.

    Parameters
    ----------
    path : an existing ``.bin`` file (KITTI: float32 x, y, z, reflectance per point, sensor
        frame, metres).
    label_path : the ``.label`` file; found by :func:`label_path_for` when None.
    layout : ``"kitti"``, ``"nuscenes"`` or column names (:mod:`crossdomain.io.bin_layout`);
        None: nuScenes for ``*.pcd.bin``, else KITTI when the values look like it.

    Returns
    -------
    PointCloud with ``xyz`` float64, ``intensity`` float32 (reflectance) and, with a label file,
    ``labels`` and ``instance`` int32; nuScenes adds ``ring`` int32, ``r g b`` columns ``colors``.

    Raises
    ------
    FileFormatError
        A file size that is not a whole number of points, non-finite or implausible values (a
        ``.bin`` of another layout read as KITTI), or a label file for a different count.
    ValidationError
        A malformed ``layout``.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "000000.bin"
    >>> _ = write_kitti(PointCloud([[1.0, 2.0, 3.0]], {"intensity": [0.5], "labels": [40]}), path)
    >>> cloud = read_kitti(path)
    >>> cloud.fields["intensity"].tolist(), cloud.fields["labels"].tolist(), cloud.fields["instance"].tolist()
    ([0.5], [40], [0])
    """
    path = Path(path)
    chosen = None if layout is None else parse_bin_layout(layout)
    values = _read_array(path, "<f4", 1, "float32 values")
    if chosen is None:
        chosen = detect_bin_layout(path, values)
    xyz, fields = split_columns(path, values, chosen)
    labels_file = label_path_for(path) if label_path is None else _existing(label_path)
    if labels_file is not None:
        semantic, instance = read_kitti_label(labels_file)
        if len(semantic) != len(xyz):
            raise FileFormatError(f"{labels_file}: holds {len(semantic):,} labels, the scan {path.name} "
                                  f"has {len(xyz):,} points")
        fields["labels"], fields["instance"] = semantic, instance
    return PointCloud(xyz, fields)


def write_kitti(cloud: PointCloud, path: str | os.PathLike) -> Path:
    """Write ``cloud`` as a KITTI ``.bin`` scan (+ ``.label`` beside it with labels/instance).

    Parameters
    ----------
    cloud : the cloud; ``intensity`` (0 when absent) and ``labels`` / ``instance`` are written,
        other fields are not (a warning names them).
    path : target ``.bin`` file, written atomically.

    Raises
    ------
    ValidationError
        Coordinates that float32 cannot hold within :data:`MAX_ROUNDING_M`, or labels / instance
        ids outside 0..65535.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> scan = write_kitti(PointCloud([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], {"labels": [40, 10]}), folder / "000002.bin")
    >>> np.fromfile(scan, "<f4").reshape(-1, 4).tolist(), sorted(p.name for p in folder.iterdir())
    ([[1.0, 2.0, 3.0, 0.0], [4.0, 5.0, 6.0, 0.0]], ['000002.bin', '000002.label'])
    >>> write_kitti(PointCloud([[350000.0, 5600000.3, 0.0]]), folder / "survey.bin")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: xyz: a KITTI .bin stores float32, which would move points by up to 0.2 m (limit 0.001 m); subtract a local origin first
    """
    path = Path(path)
    xyz32 = cloud.xyz.astype(np.float32)
    rounding = float(np.abs(xyz32.astype(np.float64) - cloud.xyz).max()) if len(cloud) else 0.0
    if rounding > MAX_ROUNDING_M:
        raise ValidationError(f"xyz: a KITTI .bin stores float32, which would move points by up to {rounding:.3g} m "
                              f"(limit {MAX_ROUNDING_M} m); subtract a local origin first")
    dropped = sorted(set(cloud.fields) - {"intensity", "labels", "instance"})
    if dropped:
        warnings.warn(f"{path}: KITTI .bin/.label hold intensity, labels and instance; fields {dropped} "
                      "are not written", stacklevel=3)
    f = cloud.fields
    label_args = None
    if "labels" in f or "instance" in f:
        semantic = f.get("labels", np.zeros(len(cloud), np.int32))
        label_args = (_uint16(semantic, "labels"), _uint16(f["instance"], "instance") if "instance" in f else None)
    intensity = f.get("intensity", np.zeros(len(cloud), np.float32)).astype(np.float32)
    table = np.column_stack([xyz32, intensity]).astype("<f4")
    write_atomic(path, lambda tmp: table.tofile(tmp))
    if label_args is not None:
        write_kitti_label(path.with_suffix(".label"), *label_args)
    elif path.with_suffix(".label").is_file():
        warnings.warn(f"{path.with_suffix('.label')}: an older label file sits beside the scan and will be "
                      "read with it", stacklevel=3)
    return path
