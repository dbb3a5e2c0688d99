"""LAS and LAZ 1.2-1.4 clouds through laspy (LAZ with the lazrs backend).

Coordinates
    Stored as int32 ``X = round((x - offset) / scale)``. Reading gives ``X * scale + offset`` in
    float64 (exact up to float64 rounding). Writing uses ``offset = floor(min)`` per axis and
    ``scale_m`` (0.001 m by default), so every coordinate comes back within ``scale_m / 2``.

Fields
    ``intensity`` <-> LAS intensity (uint16). Reading gives the raw counts as float32
    (0..65535, no normalisation). Writing stores whole values in 0..65535 as they are; any
    other values (normalised 0..1 reflectance, say) are stored as ``round(v * 65535)`` when
    within 0..1 (else rounded and clipped to 0..65535), and their exact float32 values go to an
    extra dimension ``intensity_float32`` that the reader prefers, so our round trip is lossless.
    ``colors`` <-> red/green/blue (uint16): written as ``c * 257``; read back divided by 257 when
    any value exceeds 255, else taken as 8-bit values. ``labels`` <-> classification through the
    ClassMap's ASPRS codes when a ``class_map`` is given, and always the extra dimension
    ``labels`` (int32) so labels survive without one (files of other tools that call it ``label``
    are read too). When the class map overwrites a ``classification`` the cloud already has
    (a classified scan being labelled), that input classification is kept in the extra
    dimension ``classification_in`` (uint8). Fields named after a standard dimension of
    the point format (``gps_time``, ``return_number``, ``classification``, ``point_source_id``,
    ...) go to that dimension, range-checked; ``normals`` to extra dimensions ``NormalX NormalY
    NormalZ`` (PDAL's names); every other numeric field to an extra dimension of its dtype
    (a (N, K) field as ``name_0 ..``).

    On read, the standard dimensions other than x, y, z come back as fields when they are not all
    zero, or when the file says it wrote them (a ``crossdomain`` VLR lists them): the point
    records are the truth, so dimensions another tool filled in after us are read too.

Re-export
    A cloud read from LAS/LAZ carries the file's :class:`LasLayout` (``cloud.file_layout``):
    version, point format, scales, offsets, VLRs and EVLRs, and the global encoding (GPS time
    type: week time or standard GPS time; synthetic return numbers). ``write_las`` keeps it unless
    told otherwise (``scale_m`` or ``las_version`` given), and ``las_template`` (a LAS/LAZ file,
    typically the input of a run) does the same from a file: the point format is raised to one
    with RGB or GPS time only when the cloud has colours or ``gps_time`` the format lacks, so a
    0.1 mm scan stays a 0.1 mm scan, points do not move and a CRS in an EVLR stays there.

Point formats
    Version 1.4: format 6, or 7 with colours. Versions 1.2 and 1.3: format 0, +1 with
    ``gps_time``, +2 with colours (ASPRS classification codes there are 0..31).

CRS
    Read from the WKT or GeoTIFF-key VLRs (``cloud.crs`` is its WKT) and written as WKT (1.4) or
    GeoTIFF keys (1.2/1.3, which need a CRS with an EPSG code).

A header that claims more points than the file holds, or a truncated file, is a FileFormatError.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.validation import positive
from crossdomain.io import _crs, _fields
from crossdomain.io.atomic import write_atomic

_EXTRA_DTYPES = ("u1", "i1", "u2", "i2", "u4", "i4", "u8", "i8", "f4", "f8")
_NORMALS = ("NormalX", "NormalY", "NormalZ")
_NORMALS_READ = (_NORMALS, ("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))
_INTENSITY_EXACT = "intensity_float32"
_CLASS_IN = "classification_in"
_VLR_USER = "crossdomain"
_VLR_FIELDS = 1
_VERSIONS = ("1.2", "1.3", "1.4")
_SKIP = {"X", "Y", "Z", "red", "green", "blue", "intensity", "classification"}


@dataclass(frozen=True, eq=False)
class LasLayout:
    """How a LAS/LAZ file stores its points, beyond the points: what a writer keeps.

    ``vlrs`` and ``evlrs`` are laspy records (without the extra-bytes description, our fields
    VLR and a COPC input's octree records, which describe that file's layout, not the output's);
    ``global_encoding`` is the header's raw bit field (GPS time type, synthetic return numbers,
    WKT); ``source`` the file it was read from, for messages.

    Examples
    --------
    A cloud read from a LAS file carries the layout it came in, which a writer then keeps:

    >>> import tempfile
    >>> old = Path(tempfile.mkdtemp()) / "old.las"
    >>> _ = write_las(PointCloud([[10.0, 20.0, 1.0]]), old, scale_m=0.01, las_version="1.2")
    >>> layout = read_las(old).file_layout
    >>> layout.version, layout.point_format, layout.scales
    ('1.2', 0, (0.01, 0.01, 0.01))
    """

    version: str
    point_format: int
    scales: tuple[float, float, float]
    offsets: tuple[float, float, float]
    vlrs: tuple[Any, ...]
    evlrs: tuple[Any, ...]
    global_encoding: int
    system_identifier: str
    file_source_id: int
    source: str

    @classmethod
    def of(cls, header, source: str | os.PathLike) -> "LasLayout":
        """The layout of a laspy header (read with its EVLRs)."""
        def kept(vlr) -> bool:
            return type(vlr).__name__ != "ExtraBytesVlr" and vlr.user_id != _COPC_USER \
                and not (vlr.user_id == _VLR_USER and vlr.record_id == _VLR_FIELDS)
        return cls(f"{header.version.major}.{header.version.minor}", int(header.point_format.id),
                   tuple(float(s) for s in header.scales), tuple(float(o) for o in header.offsets),
                   tuple(v for v in header.vlrs if kept(v)), tuple(v for v in (header.evlrs or ()) if kept(v)),
                   int(header.global_encoding.value), str(header.system_identifier), int(header.file_source_id),
                   str(source))


def read_las(path: str | os.PathLike, *, class_map: ClassMap | None = None) -> PointCloud:
    """Read a LAS or LAZ file (versions 1.2-1.4).

    Parameters
    ----------
    path : an existing ``.las`` / ``.laz`` file.
    class_map : when given, ``labels`` come from the classification codes through
        ``class_map.from_asprs`` (codes not in the map become -1); otherwise from the ``labels``
        (or ``label``) extra dimension when the file has one.

    Returns
    -------
    PointCloud with float64 ``xyz``, ``crs`` from the header, fields as the module notes say, and
    the file's :class:`LasLayout` as ``file_layout`` (which :func:`write_las` keeps).

    Raises
    ------
    FileFormatError
        Truncated file, or a header whose point count differs from the points the file holds.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.las"
    >>> _ = write_las(PointCloud([[350000.1234, 5600000.5678, 12.3456]]), path)
    >>> read_las(path).xyz.round(3).tolist()
    [[350000.123, 5600000.568, 12.346]]
    """
    import laspy

    path = Path(path)
    try:
        las = laspy.read(str(path))
    except Exception as exc:  # laspy, lazrs and numpy each raise their own types for bad bytes
        raise FileFormatError(f"{path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None
    claimed, held = int(las.header.point_count), len(las.points)
    if claimed != held:
        raise FileFormatError(f"{path}: header says {claimed:,} points, the file holds {held:,}")
    n = held
    xyz = np.column_stack([np.asarray(las.x, np.float64), np.asarray(las.y, np.float64),
                           np.asarray(las.z, np.float64)]) if n else np.zeros((0, 3))
    listed = _listed_fields(las)
    standard = set(las.point_format.standard_dimension_names)

    def wanted(dim: str) -> bool:  # the point records are the truth; our VLR only adds names
        return (listed is not None and dim in listed) or (n > 0 and bool(np.any(np.asarray(las[dim]))))

    fields: dict[str, np.ndarray] = {}
    extra = {d: np.asarray(las[d]) for d in las.point_format.extra_dimension_names}
    if _INTENSITY_EXACT in extra:
        fields["intensity"] = extra.pop(_INTENSITY_EXACT).astype(np.float32)
    elif wanted("intensity"):
        fields["intensity"] = np.asarray(las.intensity).astype(np.float32)
    if {"red", "green", "blue"} <= standard and (wanted("red") or wanted("green") or wanted("blue")
                                                 or (listed is not None and "colors" in listed)):
        rgb = np.column_stack([np.asarray(las[c]) for c in ("red", "green", "blue")]) if n \
            else np.zeros((0, 3), np.uint16)
        fields["colors"] = _fields.colors_uint8(rgb, source=str(path))
    classification = np.asarray(las.classification).astype(np.uint8)
    if wanted("classification"):
        fields["classification"] = classification
    for dim in las.point_format.standard_dimension_names:
        if dim not in _SKIP and wanted(dim):
            fields[dim] = np.asarray(las[dim])
    for triple in _NORMALS_READ:
        if all(c in extra for c in triple):
            normals = [extra.pop(c) for c in triple]
            fields["normals"] = np.column_stack(normals) if n else np.zeros((0, 3), np.float32)
            break
    fields.update(_fields.named_fields(extra, source=str(path)))
    if class_map is not None:
        fields["labels"] = class_map.from_asprs(classification)
    try:
        crs = las.header.parse_crs()
    except Exception as exc:  # a CRS VLR pyproj cannot parse
        import warnings
        warnings.warn(f"{path}: ignoring its CRS VLR ({exc})", stacklevel=3)
        crs = None
    return PointCloud(xyz, fields, None if crs is None else crs.to_wkt(), LasLayout.of(las.header, path))


def _listed_fields(las) -> set[str] | None:
    for vlr in las.header.vlrs:
        if vlr.user_id == _VLR_USER and vlr.record_id == _VLR_FIELDS:
            try:
                return set(json.loads(bytes(vlr.record_data).decode("utf-8"))["standard_fields"])
            except (ValueError, KeyError, TypeError):
                return None
    return None


def _intensity_columns(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    v = np.asarray(values, np.float32)
    if v.size == 0 or (np.array_equal(v, np.round(v)) and v.min() >= 0 and v.max() <= 65535):
        return v.astype(np.uint16), None
    if v.min() >= 0 and v.max() <= 1:
        return np.round(v.astype(np.float64) * 65535).astype(np.uint16), v
    return np.clip(np.round(v), 0, 65535).astype(np.uint16), v


def _point_format(version: str, *, colors: bool, gps_time: bool) -> int:
    if version == "1.4":
        return 7 if colors else 6
    return (2 if colors else 0) + (1 if gps_time else 0)


#: Point format -> the same format with RGB, and with GPS time (LAS 1.2-1.4).
_COPC_USER = "copc"


def refuse_copc_target(path: str | os.PathLike, name: str = "path") -> None:
    """COPC is read (any LAZ reader streams it), not written: a ``.copc.laz`` target would be
    a plain LAZ under a COPC name, which COPC readers reject or misread.

    Examples
    --------
    >>> refuse_copc_target("out.laz")
    >>> refuse_copc_target("out.copc.laz", "--out")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: --out: out.copc.laz: crossdomain writes LAS/LAZ, not COPC; name it .laz
    """
    if str(path).lower().endswith(".copc.laz"):
        raise ValidationError(f"{name}: {path}: crossdomain writes LAS/LAZ, not COPC; name it .laz")


_WITH_RGB = {0: 2, 1: 3, 4: 5, 6: 7, 9: 10}
_WITH_GPS = {0: 1, 2: 3}
_CRS_VLRS = ("WktCoordinateSystemVlr", "GeoKeyDirectoryVlr", "GeoAsciiParamsVlr", "GeoDoubleParamsVlr")


def read_las_layout(path: str | os.PathLike, name: str = "las_template") -> LasLayout:
    """The :class:`LasLayout` of a LAS/LAZ file (its header and EVLRs; no points are read).

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> tile = write_las(PointCloud([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]]), folder / "tile.laz", scale_m=0.005)
    >>> layout = read_las_layout(tile)
    >>> layout.version, layout.scales, layout.offsets
    ('1.4', (0.005, 0.005, 0.005), (1.0, 2.0, 3.0))
    >>> try:
    ...     read_las_layout(folder / "missing.las")
    ... except ValidationError as exc:
    ...     print(str(exc).split(" (")[0].replace(str(folder), "DIR"))
    las_template: DIR/missing.las is not a readable LAS/LAZ file
    """
    import laspy

    path = Path(path)
    try:
        with laspy.open(str(path)) as f:
            return LasLayout.of(f.header, path)
    except Exception as exc:  # laspy and lazrs raise their own types for missing or bad files
        raise ValidationError(f"{name}: {path} is not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") \
            from None


def _template_header(template: str | os.PathLike | LasLayout, *, colors: bool, gps_time: bool):
    """A new header with ``template``'s (a file or a :class:`LasLayout`) version, point format,
    scales, offsets, VLRs, EVLRs (``header.evlrs``) and global encoding."""
    import laspy
    from laspy.vlrs.vlrlist import VLRList

    src = template if isinstance(template, LasLayout) else read_las_layout(template)
    fmt = src.point_format
    names = set(laspy.PointFormat(fmt).standard_dimension_names)
    if colors and "red" not in names:
        fmt = _WITH_RGB.get(fmt, fmt)
    if gps_time and "gps_time" not in names:
        fmt = _WITH_GPS.get(fmt, fmt)
    header = laspy.LasHeader(point_format=fmt, version=src.version)
    header.offsets, header.scales = np.array(src.offsets), np.array(src.scales)
    header.system_identifier, header.file_source_id = src.system_identifier, src.file_source_id
    header.global_encoding.value = src.global_encoding
    for vlr in src.vlrs:
        header.vlrs.append(vlr)
    if src.evlrs and header.version.minor >= 4:
        header.evlrs = VLRList()
        for vlr in src.evlrs:
            header.evlrs.append(vlr)
    if any(type(v).__name__ == "WktCoordinateSystemVlr" for v in _all_vlrs(header)):
        header.global_encoding.wkt = True
    return header


def _all_vlrs(header) -> list:
    return list(header.vlrs) + list(header.evlrs or ())


def _same_crs(header, target) -> bool:
    """Whether ``header`` (VLRs or EVLRs) already records ``target``."""
    try:
        have = header.parse_crs()
    except Exception:  # a CRS record pyproj cannot parse
        return False
    return have is not None and have == target


#: Coordinate resolution of a LAS/LAZ written without a layout to keep, metres.
DEFAULT_SCALE_M = 0.001
DEFAULT_VERSION = "1.4"


def write_las(cloud: PointCloud, path: str | os.PathLike, *, class_map: ClassMap | None = None,
              crs: str | None = None, scale_m: float | None = None, las_version: str | None = None,
              las_template: str | os.PathLike | None = None) -> Path:
    """Write ``cloud`` as LAS, or LAZ when the suffix is ``.laz`` (see the module notes).

    Parameters
    ----------
    cloud : the cloud; every numeric field is written.
    path : target ``.las`` / ``.laz`` file, written atomically.
    class_map : maps ``labels`` to ASPRS classification codes; without it the classification
        comes from a ``classification`` field, or is 0 ("never classified").
    crs : CRS to record; ``cloud.crs`` when None.
    scale_m : coordinate resolution in metres (LAS scale factor), the same on all three axes;
        None: the layout the cloud was read with (``cloud.file_layout``), else
        :data:`DEFAULT_SCALE_M`. Given, it writes a new grid (offsets ``floor(min)``).
    las_version : "1.2", "1.3" or "1.4"; None: as ``scale_m`` (else :data:`DEFAULT_VERSION`).
    las_template : a LAS/LAZ file whose version, point format, scales, offsets, VLRs, EVLRs and
        global encoding the output keeps (``scale_m`` and ``las_version`` are then not used);
        see the module notes.

    Raises
    ------
    ValidationError
        A coordinate extent that int32 at ``scale_m`` (or the template's grid) cannot span, an
        unreadable ``las_template``, a field value outside its LAS
        dimension's range, a class map that does not cover the labels, or a CRS without an EPSG
        code for LAS 1.2/1.3.

    Examples
    --------
    Labels become ASPRS classification codes through the class map (ground 2, building 6):

    >>> import tempfile
    >>> import laspy
    >>> classes = ClassMap(("ground", "building"), asprs_codes=(2, 6))
    >>> cloud = PointCloud([[0.0, 0.0, 0.0], [1.0, 0.0, 5.0]], {"labels": np.array([0, 1])})
    >>> las = laspy.read(write_las(cloud, Path(tempfile.mkdtemp()) / "labelled.las", class_map=classes))
    >>> las.header.version, las.classification.tolist(), las.header.scales.tolist()
    (Version(major=1, minor=4), [2, 6], [0.001, 0.001, 0.001])
    """
    import laspy

    refuse_copc_target(path)
    path = Path(path)
    if scale_m is not None:
        scale_m = positive(scale_m, name="scale_m")
    if las_version is not None and las_version not in _VERSIONS:
        raise ValidationError(f"las_version: expected one of {list(_VERSIONS)}, got {las_version!r}")
    fields = dict(cloud.fields)
    n = len(cloud)
    header, fmt, las_version = _output_header(cloud, fields, scale_m=scale_m, las_version=las_version,
                                              las_template=las_template)
    dims, extra, listed = _point_columns(fields, header, class_map)
    header.add_extra_dims([laspy.ExtraBytesParams(name, v.dtype) for name, v in extra])
    header.vlrs.append(laspy.VLR(user_id=_VLR_USER, record_id=_VLR_FIELDS, description="fields written",
                                 record_data=json.dumps({"standard_fields": sorted(set(listed))}).encode()))
    target = _crs.parse(crs if crs is not None else cloud.crs)
    if target is not None:
        if las_version != "1.4" and target.to_epsg() is None:
            raise ValidationError(f"crs: LAS {las_version} stores a CRS as GeoTIFF keys, which need an EPSG "
                                  "code; this one has none: write LAS 1.4 (WKT) instead")
        if not _same_crs(header, target):
            _drop_crs(header)
            header.add_crs(target)

    las = laspy.LasData(header)
    if n:
        las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    for name, values in dims.items():
        dim = header.point_format.dimension_by_name(name)
        lo, hi = _dimension_range(dim)
        if values.size and (np.min(values) < lo or np.max(values) > hi):
            raise ValidationError(f"field {name!r}: LAS {las_version} point format {fmt} stores {lo}..{hi}, "
                                  f"got {np.min(values)}..{np.max(values)}")
        if n:
            las[name] = values
    for name, values in extra:
        if n:
            las[name] = values
    return write_atomic(path, lambda tmp: las.write(str(tmp)))


def _output_header(cloud: PointCloud, fields: dict, *, scale_m: float | None, las_version: str | None,
                   las_template: str | os.PathLike | None) -> tuple:
    """``(header, point format id, version)`` of :func:`write_las`: the template's or the cloud's
    own layout, else a new grid at ``scale_m``."""
    import laspy

    n = len(cloud)
    keep = las_template
    if keep is None and scale_m is None and las_version is None and isinstance(cloud.file_layout, LasLayout):
        keep = cloud.file_layout
    if keep is not None:
        header = _template_header(keep, colors="colors" in fields, gps_time="gps_time" in fields)
        fmt, las_version = header.point_format.id, f"{header.version.major}.{header.version.minor}"
        grid = np.round((cloud.xyz - header.offsets) / header.scales) if n else np.zeros((0, 3))
        info = np.iinfo(np.int32)
        if n and (grid.min() < info.min or grid.max() > info.max):
            name = "las_template" if las_template is not None else "cloud.file_layout"
            source = keep.source if isinstance(keep, LasLayout) else keep
            raise ValidationError(f"{name}: the cloud does not fit the int32 grid of {source} (scales "
                                  f"{list(header.scales)}, offsets {list(header.offsets)}); give scale_m for a new grid")
    else:
        scale_m = DEFAULT_SCALE_M if scale_m is None else scale_m
        las_version = DEFAULT_VERSION if las_version is None else las_version
        fmt = _point_format(las_version, colors="colors" in fields, gps_time="gps_time" in fields)
        header = laspy.LasHeader(point_format=fmt, version=las_version)
        offset = np.floor(cloud.xyz.min(axis=0)) if n else np.zeros(3)
        span = (cloud.xyz.max(axis=0) - offset) / scale_m if n else np.zeros(3)
        if span.max() > np.iinfo(np.int32).max:
            raise ValidationError(f"scale_m: an extent of {span.max() * scale_m:,.0f} m does not fit LAS int32 "
                                  f"coordinates at {scale_m} m; give a larger scale_m")
        header.offsets = offset
        header.scales = np.full(3, scale_m)

    return header, fmt, las_version


def _point_columns(fields: dict, header, class_map: ClassMap | None) -> tuple:
    """``(standard dimensions, extra-byte columns, standard fields listed)`` of :func:`write_las`;
    takes the columns it writes out of ``fields``."""
    standard = set(header.point_format.standard_dimension_names) - _SKIP
    dims: dict[str, np.ndarray] = {}
    extra: list[tuple[str, np.ndarray]] = []
    if "intensity" in fields:
        dims["intensity"], exact = _intensity_columns(fields.pop("intensity"))
        if exact is not None:
            extra.append((_INTENSITY_EXACT, exact))
    listed = sorted(set(dims) | ({"colors"} if "colors" in fields else set()))
    if "colors" in fields:
        rgb = fields.pop("colors").astype(np.uint16) * 257
        for k, c in enumerate(("red", "green", "blue")):
            dims[c] = rgb[:, k]
    labels = fields.get("labels")
    if labels is not None and class_map is not None:
        dims["classification"] = class_map.to_asprs(labels)
        given = fields.pop("classification", None)
        if given is not None and _CLASS_IN not in fields:  # keep the input's classes (the first input's)
            fields[_CLASS_IN] = np.asarray(given).astype(np.uint8)
    elif "classification" in fields:
        dims["classification"] = fields.pop("classification")
        listed.append("classification")
    for name in sorted(standard & set(fields)):
        if fields[name].ndim == 1:
            dims[name] = fields.pop(name)
            listed.append(name)
    extra += _fields.columns(fields, fmt="LAS", wide={"normals": _NORMALS},
                             reserved=set(header.point_format.dimension_names) | {_INTENSITY_EXACT})
    extra = [(name, _fields.storable(v, name=name, fmt="LAS extra bytes", allowed=_EXTRA_DTYPES))
             for name, v in extra]
    for name, _ in extra:
        if len(name.encode()) > 32:
            raise ValidationError(f"field column {name!r}: LAS extra-byte names hold at most 32 bytes")
    return dims, extra, listed


def _drop_crs(header) -> None:
    """Remove the CRS records (VLRs and EVLRs) a kept layout brought, before another CRS is added."""
    header.vlrs[:] = [v for v in header.vlrs if type(v).__name__ not in _CRS_VLRS]
    if header.evlrs is not None:
        header.evlrs[:] = [v for v in header.evlrs if type(v).__name__ not in _CRS_VLRS]


def _dimension_range(dim) -> tuple[float, float]:
    if dim.num_bits < 8 * (dim.dtype.itemsize if dim.dtype is not None else 8) or dim.dtype is None:
        return 0, 2 ** dim.num_bits - 1
    if np.issubdtype(dim.dtype, np.integer):
        info = np.iinfo(dim.dtype)
        return info.min, info.max
    return -np.inf, np.inf
