"""PLY clouds (ASCII and binary) through plyfile, with fields named the way CloudCompare names them.

The ``vertex`` element holds ``x y z`` (float32 when every coordinate is exactly a float32,
else double, so survey coordinates survive), ``red green blue`` (uchar), ``nx ny nz`` and one
``scalar_<name>`` property per other field, which CloudCompare shows as a scalar field
(``labels`` is written as ``int scalar_label``, ``intensity`` as ``float scalar_intensity``). On
read the ``scalar_`` prefix is dropped, ``label`` / ``labels`` become the int32 ``labels`` field
and ``Intensity`` / ``intensity`` the float32 ``intensity``. The CRS travels in a
``comment crs "<WKT>"`` header line (a JSON string, since PLY comments are ASCII). Other elements (faces, edges) are ignored.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from crossdomain.core.errors import FileFormatError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io import _crs, _fields
from crossdomain.io.atomic import write_atomic

PLY_DTYPES = ("i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8")
_WIDE_READ = {
    "colors": (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"),
               ("r", "g", "b")),
    "normals": (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z")),
}
_WIDE_WRITE = {"colors": ("red", "green", "blue"), "normals": ("nx", "ny", "nz")}
_CRS_COMMENT = "crs "


def read_ply(path: str | os.PathLike) -> PointCloud:
    """Read the ``vertex`` element of a PLY file (ASCII or binary, either byte order).

    Parameters
    ----------
    path : an existing ``.ply`` file.

    Returns
    -------
    PointCloud with float64 ``xyz`` and the vertex properties as fields (see the module notes).

    Raises
    ------
    FileFormatError
        Not a PLY file, truncated data, or no ``x y z`` vertex properties.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.ply"
    >>> _ = write_ply(PointCloud([[1.0, 2.0, 3.0]], {"labels": [4]}), path)
    >>> read_ply(path).fields["labels"].tolist()
    [4]
    """
    import plyfile

    path = Path(path)
    try:
        ply = plyfile.PlyData.read(str(path))
    except (plyfile.PlyParseError, ValueError, EOFError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: not a readable PLY file ({exc})") from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise FileFormatError(f"{path}: PLY file has no 'vertex' element (elements: {names})")
    vertex = ply["vertex"].data
    props = [p for p in vertex.dtype.names if vertex.dtype[p].kind != "O"]  # list properties skipped
    missing = [c for c in "xyz" if c not in props]
    if missing:
        raise FileFormatError(f"{path}: PLY vertex element lacks properties {missing} (has {props})")
    xyz = np.column_stack([vertex[c].astype(np.float64) for c in "xyz"]) if len(vertex) else np.zeros((0, 3))
    used = {"x", "y", "z"}
    fields: dict[str, np.ndarray] = {}
    for name, options in _WIDE_READ.items():
        for triple in options:
            if all(c in props for c in triple):
                cols = np.column_stack([vertex[c] for c in triple]) if len(vertex) else np.zeros((0, 3))
                fields[name] = _fields.colors_uint8(cols, source=str(path)) if name == "colors" else cols
                used.update(triple)
                break
    rest = {(p[len("scalar_"):] if p.lower().startswith("scalar_") and len(p) > 7 else p): vertex[p]
            for p in props if p not in used}
    fields.update(_fields.named_fields(rest, source=str(path)))
    crs = next((c[len(_CRS_COMMENT):] for c in ply.comments if c.startswith(_CRS_COMMENT)), None)
    if crs is not None:
        try:
            crs = json.loads(crs)
        except ValueError:
            pass  # a bare WKT written by another tool
    return PointCloud(xyz, fields, _crs.from_file(crs, source=str(path)))


def write_ply(cloud: PointCloud, path: str | os.PathLike, *, binary: bool = True,
              crs: str | None = None) -> Path:
    """Write ``cloud`` as a PLY ``vertex`` element (binary little-endian or ASCII).

    Parameters
    ----------
    cloud : the cloud; every field is written (see the module notes for the property names).
    path : target ``.ply`` file, written atomically.
    binary : binary little-endian when True, ASCII otherwise (lossless either way).
    crs : CRS to record in the header comment; ``cloud.crs`` when None.

    Raises
    ------
    ValidationError
        A field name that is not a PLY property name, or a dtype PLY cannot store (64-bit
        integers are narrowed when their values allow).

    Examples
    --------
    >>> import tempfile
    >>> ply = write_ply(PointCloud([[1.0, 2.0, 3.0]], {"labels": np.array([3], np.int64)}),
    ...                 Path(tempfile.mkdtemp()) / "one.ply", binary=False)
    >>> print("\\n".join(ply.read_text().splitlines()[3:]))
    element vertex 1
    property float x
    property float y
    property float z
    property int scalar_label
    end_header
    1 2 3 3
    """
    import plyfile

    path = Path(path)
    xdt = _fields.xyz_dtype(cloud.xyz)
    cols = [(c, cloud.xyz[:, k].astype(xdt)) for k, c in enumerate("xyz")]
    fields = dict(cloud.fields)
    if "colors" in fields:
        fields["colors"] = fields["colors"].astype(np.uint8)
    cols += _fields.columns(fields, fmt="PLY", wide=_WIDE_WRITE, rename={"labels": "label"},
                            prefix="scalar_", reserved="xyz")
    table = np.empty(len(cloud), dtype=[(name, _fields.storable(v, name=name, fmt="PLY", allowed=PLY_DTYPES).dtype)
                                        for name, v in cols])
    for name, values in cols:
        table[name] = values
    element = plyfile.PlyElement.describe(table, "vertex")
    wkt = _crs.wkt(crs if crs is not None else cloud.crs)
    comments = ["written by crossdomain"] + ([_CRS_COMMENT + json.dumps(wkt)] if wkt else [])
    data = plyfile.PlyData([element], text=not binary, byte_order="<", comments=comments)
    return write_atomic(path, lambda tmp: data.write(str(tmp)))
