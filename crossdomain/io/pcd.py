"""PCD clouds through Open3D's tensor I/O, which keeps extra per-point attributes.

Open3D names the columns the PCL way: ``x y z``, ``normal_x normal_y normal_z``, ``rgb``
(packed), and every other attribute by its own name; ``labels`` is written as PCL's ``label``.
Coordinates are float32 when that is exact, else float64 (``SIZE 8``). Two gaps of Open3D are
covered here: it writes normals of a dtype other than the coordinates' into a file it cannot
read back (so normals take the coordinates' dtype on disk and come back as float32), and it
neither writes nor reads a PCD with 0 points (those headers are written and read here). Points
with NaN coordinates (PCL's mark of a missing return in organised clouds) are dropped on read,
with a warning. ASCII PCD keeps 10 significant digits (Open3D's choice): use binary for survey
coordinates. Open3D's legacy reader (``o3d.io``) reads float64 coordinates as zeros; its tensor
reader (``o3d.t.io``), PCL and this module read them.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossdomain.core.errors import FileFormatError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io import _fields
from crossdomain.io.atomic import write_atomic

_NORMALS = ("normal_x", "normal_y", "normal_z")
_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
          ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PCD_DTYPES = tuple(_TYPES.values())
_RESERVED = ("x", "y", "z", "rgb", "rgba", "positions", "colors", "normals") + _NORMALS


@dataclass(frozen=True)
class PcdHeader:
    """The header of a PCD file: column names, numpy dtypes and counts, point count, data kind.

    Examples
    --------
    A header written by hand, with a 16-bit unsigned column:

    >>> import tempfile
    >>> handmade = Path(tempfile.mkdtemp()) / "xyzi.pcd"
    >>> _ = handmade.write_text("FIELDS x y z intensity\\nSIZE 4 4 4 2\\nTYPE F F F U\\nPOINTS 1\\nDATA ascii\\n0 0 1 7\\n")
    >>> header = read_pcd_header(handmade)
    >>> header.dtypes, header.points, header.data
    (('f4', 'f4', 'f4', 'u2'), 1, 'ascii')
    """

    fields: tuple[str, ...]
    dtypes: tuple[str, ...]
    counts: tuple[int, ...]
    points: int
    data: str
    data_offset: int


def read_pcd_header(path: str | os.PathLike) -> PcdHeader:
    """Parse the text header of a PCD file (up to and including the ``DATA`` line).

    Raises
    ------
    FileFormatError
        A header that is missing a required line or is inconsistent.

    Examples
    --------
    >>> import tempfile
    >>> scan = Path(tempfile.mkdtemp()) / "scan.pcd"
    >>> _ = write_pcd(PointCloud([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]], {"labels": np.array([0, 1], np.int32)}), scan)
    >>> header = read_pcd_header(scan)
    >>> header.fields, header.points, header.data
    (('x', 'y', 'z', 'label'), 2, 'binary')
    """
    path = Path(path)
    entries: dict[str, list[str]] = {}
    offset = 0
    with open(path, "rb") as f:
        for _ in range(64):
            raw = f.readline()
            if not raw:
                break
            offset += len(raw)
            line = raw.decode("ascii", errors="replace").strip()
            if not line or line.startswith("#"):
                continue
            key, *values = line.split()
            entries[key.upper()] = values
            if key.upper() == "DATA":
                break
    need = ["FIELDS", "SIZE", "TYPE", "DATA"]
    if any(k not in entries for k in need) or not entries["DATA"]:
        raise FileFormatError(f"{path}: not a PCD file (header lacks {[k for k in need if k not in entries]})")
    names, sizes, types = entries["FIELDS"], entries["SIZE"], entries["TYPE"]
    counts = entries.get("COUNT", ["1"] * len(names))
    try:
        points = int(entries["POINTS"][0]) if "POINTS" in entries else \
            int(entries["WIDTH"][0]) * int(entries.get("HEIGHT", ["1"])[0])
        key = [(t.upper(), int(s)) for t, s in zip(types, sizes)]
        dtypes = tuple(_TYPES[k] for k in key)
        counts_i = tuple(int(c) for c in counts)
    except (KeyError, ValueError, IndexError) as exc:
        raise FileFormatError(f"{path}: PCD header has an invalid POINTS/WIDTH/SIZE/TYPE/COUNT entry ({exc})") from None
    if not len(names) == len(dtypes) == len(counts_i):
        raise FileFormatError(f"{path}: PCD header lists {len(names)} FIELDS, {len(sizes)} SIZE, "
                              f"{len(types)} TYPE and {len(counts)} COUNT entries")
    return PcdHeader(tuple(names), dtypes, counts_i, points, entries["DATA"][0].lower(), offset)


@contextlib.contextmanager
def _quiet():
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        yield o3d


def _empty(header: PcdHeader) -> PointCloud:
    cols = {n: np.zeros(0, np.dtype(d)) for n, d, c in zip(header.fields, header.dtypes, header.counts) if c == 1}
    fields: dict[str, np.ndarray] = {}
    if all(c in cols for c in _NORMALS):
        fields["normals"] = np.zeros((0, 3), np.float32)
    if "rgb" in cols or "rgba" in cols:
        fields["colors"] = np.zeros((0, 3), np.uint8)
    rest = {n: v for n, v in cols.items() if n not in _RESERVED}
    fields.update(_fields.named_fields(rest))
    return PointCloud(np.zeros((0, 3)), fields)


def _check_length(path: Path, header: PcdHeader) -> None:
    """Short data is an error here: Open3D fills missing ASCII rows with uninitialised memory."""
    if header.data == "binary":
        row = sum(np.dtype(d).itemsize * c for d, c in zip(header.dtypes, header.counts))
        have = path.stat().st_size - header.data_offset
        if have < header.points * row:
            raise FileFormatError(f"{path}: PCD header says {header.points:,} points ({header.points * row:,} bytes "
                                  f"of binary data), the file holds {have:,} bytes")
    elif header.data == "ascii":
        with open(path, "rb") as f:
            f.seek(header.data_offset)
            rows = sum(1 for line in f if line.strip())
        if rows < header.points:
            raise FileFormatError(f"{path}: PCD header says {header.points:,} points, the file holds {rows:,} data lines")


def read_pcd(path: str | os.PathLike) -> PointCloud:
    """Read a PCD file (ascii, binary or binary_compressed) with all its per-point attributes.

    Parameters
    ----------
    path : an existing ``.pcd`` file.

    Returns
    -------
    PointCloud with float64 ``xyz``; ``colors`` (N, 3) uint8 from ``rgb``, ``normals`` (N, 3)
    float32, ``labels`` int32 from ``label``, and every other single-valued column by its name.

    Raises
    ------
    FileFormatError
        Not a PCD file, or data shorter than the header says.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.pcd"
    >>> _ = write_pcd(PointCloud([[1.0, 2.0, 3.0]], {"intensity": [0.5]}), path)
    >>> read_pcd(path).fields["intensity"].tolist()
    [0.5]
    """
    path = Path(path)
    header = read_pcd_header(path)
    if header.points == 0:
        return _empty(header)
    _check_length(path, header)
    with _quiet() as o3d:
        t = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in t.point or len(t.point["positions"]) != header.points:
        raise FileFormatError(f"{path}: Open3D could not read the {header.data} data of this PCD file "
                              f"(header says {header.points:,} points; truncated or malformed?)")
    attrs = {k: t.point[k].numpy() for k in t.point}
    xyz = attrs.pop("positions").astype(np.float64)
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        warnings.warn(f"{path}: dropped {int((~finite).sum()):,} of {len(xyz):,} points with NaN or inf "
                      "coordinates (missing returns of an organised cloud)", stacklevel=3)
        xyz = xyz[finite]
        attrs = {k: v[finite] for k, v in attrs.items()}
    fields: dict[str, np.ndarray] = {}
    if "colors" in attrs:
        fields["colors"] = _fields.colors_uint8(attrs.pop("colors"), source=str(path))
    if "normals" in attrs:
        fields["normals"] = attrs.pop("normals")
    rest = {k: (v[:, 0] if v.ndim == 2 and v.shape[1] == 1 else v) for k, v in attrs.items()}
    fields.update(_fields.named_fields({k: v for k, v in rest.items() if v.ndim == 1}, source=str(path)))
    fields.update({k: v for k, v in rest.items() if v.ndim == 2})
    return PointCloud(xyz, fields)


def _header_text(cols: list[tuple[str, np.dtype]], *, points: int, data: str) -> str:
    rev = {v: k for k, v in _TYPES.items()}
    kinds = [rev[np.dtype(d).str.lstrip("<>|=")] for _, d in cols]
    return ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
            f"FIELDS {' '.join(n for n, _ in cols)}\nSIZE {' '.join(str(s) for _, s in kinds)}\n"
            f"TYPE {' '.join(t for t, _ in kinds)}\nCOUNT {' '.join('1' for _ in cols)}\n"
            f"WIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n")


def write_pcd(cloud: PointCloud, path: str | os.PathLike, *, binary: bool = True) -> Path:
    """Write ``cloud`` as a PCD file with every field (Open3D's writer; see the module notes).

    Parameters
    ----------
    cloud : the cloud. ``colors`` become packed ``rgb``, ``labels`` PCL's ``label``, a (N, K)
        field K columns ``name_0 ..``.
    path : target ``.pcd`` file, written atomically.
    binary : binary when True, ASCII (10 significant digits) otherwise.

    Raises
    ------
    ValidationError
        A field name PCD cannot carry, or one that clashes with a PCD column.

    Examples
    --------
    Colours are packed into PCL's ``rgb`` column, ``labels`` become ``label``:

    >>> import tempfile
    >>> cloud = PointCloud([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]],
    ...                    {"labels": np.array([0, 1], np.int32), "colors": np.array([[255, 0, 0], [0, 0, 255]], np.uint8)})
    >>> lines = write_pcd(cloud, Path(tempfile.mkdtemp()) / "rgb.pcd", binary=False).read_text().splitlines()
    >>> lines[2], lines[-2:]
    ('FIELDS x y z rgb label', ['1 2 3 16711680 0 ', '2 3 4 255 1 '])
    """
    path = Path(path)
    xdt = _fields.xyz_dtype(cloud.xyz)
    fields = dict(cloud.fields)
    normals = fields.pop("normals", None)
    colors = fields.pop("colors", None)
    cols = [(n, _fields.storable(v, name=n, fmt="PCD", allowed=_PCD_DTYPES))
            for n, v in _fields.columns(fields, fmt="PCD", rename={"labels": "label"}, reserved=_RESERVED)]
    if len(cloud) == 0:
        layout = [(c, xdt) for c in "xyz"] + ([(c, xdt) for c in _NORMALS] if normals is not None else []) \
            + ([("rgb", np.dtype(np.uint32))] if colors is not None else []) + [(n, v.dtype) for n, v in cols]
        text = _header_text(layout, points=0, data="binary" if binary else "ascii")
        return write_atomic(path, lambda tmp: tmp.write_text(text))
    with _quiet() as o3d:
        tensor = o3d.core.Tensor
        pc = o3d.t.geometry.PointCloud()
        pc.point.positions = tensor(np.ascontiguousarray(cloud.xyz, dtype=xdt))
        if normals is not None:
            pc.point.normals = tensor(np.ascontiguousarray(normals, dtype=xdt))
        if colors is not None:
            pc.point.colors = tensor(np.ascontiguousarray(colors, dtype=np.uint8))
        for name, values in cols:
            pc.point[name] = tensor(np.ascontiguousarray(values.reshape(-1, 1)))

        def write(tmp: Path) -> None:
            if not o3d.t.io.write_point_cloud(str(tmp), pc, write_ascii=not binary):
                raise OSError(f"{path}: Open3D could not write the PCD file")

        return write_atomic(path, write)
