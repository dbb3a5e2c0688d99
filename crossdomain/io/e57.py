"""E57 clouds through pye57: every scan, moved by its pose into the world frame, merged.

Reading keeps ``intensity`` (float32), ``colors`` (uint8), ``row_index`` / ``column_index``
(int32, structured scans) where the scans have them, and adds ``scan_index`` (int32, the scan's
position in the file). Fields that not every scan has are dropped from the merged cloud.
Points flagged invalid (``cartesianInvalidState``) are left out, as pye57 does.

Writing makes one scan per distinct ``scan_index`` (one scan without that field), each with the
identity pose because the points are already in the world frame; scans are numbered 0, 1, ...
in order of their index. Coordinates are written as doubles: pye57's own ``write_scan_raw``
stores single-precision coordinates, which moves a 5.6e6 m northing by centimetres (measured in
the tests). The CRS goes to the file's ``coordinateMetadata``. Other fields (labels, normals,
...) have no place in standard E57 and are not written: a warning names them.
"""

from __future__ import annotations

import os
import uuid
import warnings
from pathlib import Path

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io import _crs
from crossdomain.io.atomic import write_atomic

#: Fields an E57 file keeps (besides xyz).
E57_FIELDS = ("intensity", "colors", "row_index", "column_index", "scan_index")
_XYZ = ("cartesianX", "cartesianY", "cartesianZ")
_RGB = ("colorRed", "colorGreen", "colorBlue")


def read_e57(path: str | os.PathLike) -> PointCloud:
    """Read every scan of an E57 file into one cloud in the world frame.

    Parameters
    ----------
    path : an existing ``.e57`` file.

    Returns
    -------
    PointCloud with float64 ``xyz`` (world frame), ``scan_index`` int32 and the standard fields
    the scans carry (module notes); ``crs`` from ``coordinateMetadata`` when it holds one.

    Raises
    ------
    FileFormatError
        Not a readable E57 file (bad signature, checksum or truncated).

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.e57"
    >>> _ = write_e57(PointCloud([[1.0, 2.0, 3.0]], {"scan_index": [0]}), path)
    >>> cloud = read_e57(path)
    >>> cloud.xyz.tolist(), cloud.fields["scan_index"].tolist()
    ([[1.0, 2.0, 3.0]], [0])
    """
    import pye57

    path = Path(path)
    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:  # libe57 reports every failure as E57Exception or RuntimeError
        raise FileFormatError(f"{path}: not a readable E57 file ({_first_line(exc)})") from None
    try:
        clouds = [_read_scan(e57, i, path) for i in range(e57.scan_count)]
        meta = e57.root["coordinateMetadata"].value() if e57.root.isDefined("coordinateMetadata") else None
    except FileFormatError:
        raise
    except Exception as exc:
        raise FileFormatError(f"{path}: cannot read its E57 data ({_first_line(exc)})") from None
    finally:
        e57.close()
    cloud = PointCloud.concatenate(clouds) if clouds else PointCloud(np.zeros((0, 3)), {"scan_index": np.zeros(0, np.int32)})
    cloud.crs = _crs.from_file(meta, source=str(path))
    return cloud


def _first_line(exc: Exception) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _read_scan(e57, index: int, path: Path) -> PointCloud:
    header = e57.get_header(index)
    present = set(header.point_fields)
    if header.point_count == 0:  # libE57Format cannot open a reader on an empty compressed vector
        fields = {"scan_index": np.zeros(0, np.int32)}
        if "intensity" in present:
            fields["intensity"] = np.zeros(0, np.float32)
        if set(_RGB) <= present:
            fields["colors"] = np.zeros((0, 3), np.uint8)
        if {"rowIndex", "columnIndex"} <= present:
            fields["row_index"] = fields["column_index"] = np.zeros(0, np.int32)
        return PointCloud(np.zeros((0, 3)), fields)
    data = _read_points(e57, header, present)
    xyz = np.column_stack([data[c] for c in _XYZ]).astype(np.float64)
    fields = {"scan_index": np.full(len(xyz), index, np.int32)}
    if "intensity" in data:
        fields["intensity"] = data["intensity"]
    if all(c in data for c in _RGB):
        fields["colors"] = np.column_stack([data[c] for c in _RGB])
    if "rowIndex" in data and "columnIndex" in data:
        fields["row_index"] = data["rowIndex"].astype(np.int32)
        fields["column_index"] = data["columnIndex"].astype(np.int32)
    if not np.isfinite(xyz).all():
        raise FileFormatError(f"{path}: scan {index} has NaN or inf coordinates not flagged invalid")
    return PointCloud(xyz, fields)


#: Buffer dtypes for the point fields we read; pye57's own reader uses uint16 for the row and
#: column indices, which fails on the column indices of a full-dome scan (> 65,535).
_BUFFERS = {**{c: "d" for c in _XYZ}, "sphericalRange": "d", "sphericalAzimuth": "d", "sphericalElevation": "d",
            "intensity": "f", **{c: "B" for c in _RGB}, "rowIndex": "q", "columnIndex": "q",
            "cartesianInvalidState": "b", "sphericalInvalidState": "b"}


def _read_points(e57, header, present: set[str]) -> dict[str, np.ndarray]:
    """The scan's points (valid ones only) in the world frame, read through our own buffers."""
    from pye57 import libe57
    from pye57.utils import convert_spherical_to_cartesian

    n = header.point_count
    cartesian = set(_XYZ) <= present
    names = [c for c in _BUFFERS if c in present
             and (cartesian or not (c.startswith("cartesian") and c != "cartesianInvalidState"))]
    data = {c: np.zeros(n, np.dtype(_BUFFERS[c])) for c in names}
    buffers = libe57.VectorSourceDestBuffer()
    for c in names:
        buffers.append(libe57.SourceDestBuffer(e57.image_file, c, data[c], n, True, True))
    reader = header.points.reader(buffers)
    try:
        reader.read()
    finally:
        reader.close()
    state = data.pop("cartesianInvalidState" if cartesian else "sphericalInvalidState", None)
    data.pop("cartesianInvalidState", None)
    if state is not None:
        data = {c: v[state == 0] for c, v in data.items()}
    if cartesian:
        xyz = np.column_stack([data[c] for c in _XYZ])
    else:
        xyz = convert_spherical_to_cartesian(np.column_stack(
            [data.pop(c) for c in ("sphericalRange", "sphericalAzimuth", "sphericalElevation")]))
    if header.has_pose():
        xyz = e57.to_global(xyz, header.rotation, header.translation)
    for k, c in enumerate(_XYZ):
        data[c] = xyz[:, k]
    return data


def write_e57(cloud: PointCloud, path: str | os.PathLike, *, crs: str | None = None) -> Path:
    """Write ``cloud`` as an E57 file: one scan per ``scan_index`` value, double coordinates.

    Parameters
    ----------
    cloud : the cloud; ``intensity``, ``colors``, ``row_index`` / ``column_index`` are written,
        other fields are not (a warning names them).
    path : target ``.e57`` file, written atomically.
    crs : CRS for ``coordinateMetadata`` (as WKT); ``cloud.crs`` when None.

    Raises
    ------
    ValidationError
        A ``scan_index`` that is not a non-negative integer, or row/column indices below 0.

    Examples
    --------
    Two scans by ``scan_index``; the northing keeps its millimetres (double coordinates):

    >>> import tempfile
    >>> cloud = PointCloud([[350000.0, 5600000.123, 1.0], [350001.0, 5600000.456, 2.0]],
    ...                    {"scan_index": np.array([0, 1], np.int32), "intensity": np.array([0.5, 1.0], np.float32)})
    >>> back = read_e57(write_e57(cloud, Path(tempfile.mkdtemp()) / "site.e57"))
    >>> back.xyz[:, 1].round(3).tolist(), back.fields["scan_index"].tolist(), back.fields["intensity"].tolist()
    ([5600000.123, 5600000.456], [0, 1], [0.5, 1.0])
    """
    path = Path(path)
    dropped = sorted(set(cloud.fields) - set(E57_FIELDS))
    if dropped:
        warnings.warn(f"{path}: E57 has no place for fields {dropped}; they are not written", stacklevel=3)
    if "scan_index" in cloud.fields:
        scan = np.asarray(cloud.fields["scan_index"])
        if scan.ndim != 1 or not np.issubdtype(scan.dtype, np.integer) or (scan.size and scan.min() < 0):
            raise ValidationError(f"field 'scan_index': expected (N,) non-negative integers, got {scan.dtype} "
                                  f"shape {scan.shape}")
        order = np.argsort(scan, kind="stable")
        _, starts = np.unique(scan[order], return_index=True)
        parts = np.split(order, starts[1:]) if len(scan) else [order]
    else:
        parts = [np.arange(len(cloud))]
    for key in ("row_index", "column_index"):
        if key in cloud.fields and len(cloud) and np.min(cloud.fields[key]) < 0:
            raise ValidationError(f"field {key!r}: expected indices >= 0, got minimum {np.min(cloud.fields[key])}")
    if "intensity" in cloud.fields and not np.isfinite(cloud.fields["intensity"]).all():
        bad = int((~np.isfinite(cloud.fields["intensity"])).sum())
        raise ValidationError(f"field 'intensity': {bad:,} NaN or inf values; E57 stores finite intensities only "
                              "(drop those points or set a value)")
    wkt = _crs.wkt(crs if crs is not None else cloud.crs) or ""
    return write_atomic(path, lambda tmp: _write(tmp, [cloud[p] for p in parts], wkt))


def _write(path: Path, scans: list[PointCloud], coordinate_metadata: str) -> None:
    from pye57 import libe57

    imf = libe57.ImageFile(str(path), "w")
    try:
        root = imf.root()
        imf.extensionsAdd("", libe57.E57_V1_0_URI)
        root.set("formatName", libe57.StringNode(imf, "ASTM E57 3D Imaging Data File"))
        root.set("guid", libe57.StringNode(imf, "{%s}" % uuid.uuid4()))
        root.set("versionMajor", libe57.IntegerNode(imf, libe57.E57_FORMAT_MAJOR))
        root.set("versionMinor", libe57.IntegerNode(imf, libe57.E57_FORMAT_MINOR))
        root.set("e57LibraryVersion", libe57.StringNode(imf, libe57.E57_LIBRARY_ID))
        root.set("coordinateMetadata", libe57.StringNode(imf, coordinate_metadata))
        created = libe57.StructureNode(imf)
        created.set("dateTimeValue", libe57.FloatNode(imf, 0.0))
        created.set("isAtomicClockReferenced", libe57.IntegerNode(imf, 0))
        root.set("creationDateTime", created)
        data3d = libe57.VectorNode(imf, True)
        root.set("data3D", data3d)
        root.set("images2D", libe57.VectorNode(imf, True))
        for i, scan in enumerate(scans):
            _write_scan(imf, data3d, scan, f"scan {i}")
    finally:
        imf.close()


def _write_scan(imf, data3d, cloud: PointCloud, name: str) -> None:
    from pye57 import libe57

    n = len(cloud)
    node = libe57.StructureNode(imf)
    node.set("guid", libe57.StringNode(imf, "{%s}" % uuid.uuid4()))
    node.set("name", libe57.StringNode(imf, name))
    node.set("description", libe57.StringNode(imf, "written by crossdomain"))
    proto = libe57.StructureNode(imf)
    columns: list[tuple[str, np.ndarray]] = []
    for k, c in enumerate(_XYZ):
        proto.set(c, libe57.FloatNode(imf, 0.0, libe57.E57_DOUBLE))
        columns.append((c, np.ascontiguousarray(cloud.xyz[:, k])))
    if n:
        bounds = libe57.StructureNode(imf)
        for k, axis in enumerate("xyz"):
            bounds.set(f"{axis}Minimum", libe57.FloatNode(imf, float(cloud.xyz[:, k].min())))
            bounds.set(f"{axis}Maximum", libe57.FloatNode(imf, float(cloud.xyz[:, k].max())))
        node.set("cartesianBounds", bounds)
    f = cloud.fields
    if "intensity" in f:
        v = np.ascontiguousarray(f["intensity"], dtype=np.float32)
        lo, hi = (float(v.min()), float(v.max())) if n else (0.0, 0.0)
        proto.set("intensity", libe57.FloatNode(imf, lo, libe57.E57_SINGLE, lo, hi))
        limits = libe57.StructureNode(imf)
        limits.set("intensityMinimum", libe57.FloatNode(imf, lo))
        limits.set("intensityMaximum", libe57.FloatNode(imf, hi))
        node.set("intensityLimits", limits)
        columns.append(("intensity", v))
    if "colors" in f:
        limits = libe57.StructureNode(imf)
        for k, c in enumerate(_RGB):
            proto.set(c, libe57.IntegerNode(imf, 0, 0, 255))
            limits.set(f"{c}Minimum", libe57.IntegerNode(imf, 0))
            limits.set(f"{c}Maximum", libe57.IntegerNode(imf, 255))
            columns.append((c, np.ascontiguousarray(f["colors"][:, k], dtype=np.uint8)))
        node.set("colorLimits", limits)
    for key, c in (("row_index", "rowIndex"), ("column_index", "columnIndex")):
        if key in f:
            v = np.ascontiguousarray(f[key], dtype=np.longlong)  # buffer format "q": pye57 reads "l" as 32-bit
            hi = int(v.max()) if n else 0
            proto.set(c, libe57.IntegerNode(imf, 0, 0, max(hi, 0)))
            columns.append((c, v))
    points = libe57.CompressedVectorNode(imf, proto, libe57.VectorNode(imf, True))
    node.set("points", points)
    data3d.append(node)
    buffers = libe57.VectorSourceDestBuffer()
    for c, v in columns:
        buffers.append(libe57.SourceDestBuffer(imf, c, v, n, True, True))
    writer = points.writer(buffers)
    if n:
        writer.write(n)
    writer.close()
