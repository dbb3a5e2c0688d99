"""Text clouds (.xyz, .txt, .csv, .pts): one point per line, columns named by a spec or a header.

Column names (case-insensitive): ``x y z``; ``lat lon alt`` (also ``latitude``, ``longitude``,
``altitude``, ``height``) for WGS 84 degrees and metres; ``r g b`` / ``red green blue``
(0..255, or 0..1 floats) -> ``colors``; ``nx ny nz`` -> ``normals``; ``intensity`` (also
``reflectance``); ``label`` / ``class`` -> ``labels`` (int32); ``_`` skips a column; any other
name becomes a float64 field of that name (``name_0 name_1 ..`` one (N, K) field), so a float32
or integer field of ours comes back as float64 values equal to it at its own dtype.

Geographic input is projected to a metric frame with pyproj: to ``crs`` when given, else to the
WGS 84 / UTM zone (standard 6-degree zones, no Norway/Svalbard exceptions) of the points' mean
longitude and hemisphere; ``cloud.crs`` records it (``"EPSG:326zz"`` / ``"EPSG:327zz"``) and
``alt`` stays the height above the ellipsoid.

Lines: ``skip_rows`` lines are skipped first; then blank lines and ``#`` comments (a
``# crs: <WKT>`` comment sets ``cloud.crs``), a PTS point-count line (one integer) and a header
line (any token not a number; CloudCompare's ``//X,Y,Z`` too) are recognised. The delimiter is
sniffed from the first data line: ``;`` if present, else ``,``, else whitespace (spaces / tabs).
Decimal commas are not supported.

Writing puts a header line (``x y z r g b nx ny nz intensity label ...``) and full-precision
numbers (17 significant digits for float64, 9 for float32: lossless), ``,`` between columns in
``.csv`` and a space elsewhere. ``.pts`` is written as PTS: a point-count line, then ``x y z``
[``intensity``] [``r g b``] without a header; other fields are not written (a warning names them).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.validation import positive_int
from crossdomain.io import _crs, _fields
from crossdomain.io.atomic import write_atomic

_SPEC = {
    "x": "x", "y": "y", "z": "z", "lat": "lat", "latitude": "lat", "lon": "lon", "long": "lon",
    "longitude": "lon", "alt": "alt", "altitude": "alt", "height": "alt",
    "r": "red", "red": "red", "g": "green", "green": "green", "b": "blue", "blue": "blue",
    "nx": "nx", "normal_x": "nx", "ny": "ny", "normal_y": "ny", "nz": "nz", "normal_z": "nz",
    "intensity": "intensity", "reflectance": "intensity", "label": "label", "labels": "label",
    "class": "label", "_": "_",
}
_RESERVED = [k for k, v in _SPEC.items() if v not in ("intensity", "label")]
_DEFAULT_SPECS = {3: "x y z", 4: "x y z intensity", 6: "x y z r g b", 7: "x y z intensity r g b"}
_CRS_COMMENT = "# crs:"


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _split(line: str, delimiter: str | None) -> list[str]:
    return [t.strip() for t in (line.split(delimiter) if delimiter else line.split())]


def _sniff(line: str) -> str | None:
    return ";" if ";" in line else "," if "," in line else None


def _parse_spec(spec: str | Sequence[str]) -> list[str]:
    names = spec.replace(",", " ").split() if isinstance(spec, str) else [str(s) for s in spec]
    if not names:
        raise ValidationError(f"columns: expected names like 'x y z intensity', got {spec!r}")
    return [_SPEC.get(n.strip().lower(), n.strip()) for n in names]


def read_text(path: str | os.PathLike, *, columns: str | Sequence[str] | None = None,
              delimiter: str | None = None, skip_rows: int = 0, crs: str | None = None) -> PointCloud:
    """Read a text cloud (see the module notes for columns, header detection and geographic input).

    Parameters
    ----------
    path : an existing ``.xyz`` / ``.txt`` / ``.csv`` / ``.pts`` file.
    columns : column names, a string (``"x y z intensity"``) or a sequence; when None the header
        line's names, else by column count (3: ``x y z``, 4: ``+ intensity``, 6: ``+ r g b``,
        7: ``x y z intensity r g b`` as in PTS).
    delimiter : column separator; sniffed when None.
    skip_rows : lines to skip at the top before anything else.
    crs : with ``lat lon``: the metric CRS to project to (UTM of the data when None); with
        ``x y z``: the CRS of the coordinates, recorded in ``cloud.crs``.

    Raises
    ------
    FileFormatError
        Ragged rows, non-numeric values, a column count that differs from ``columns``, or
        latitudes / longitudes out of range.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "a.csv"
    >>> _ = path.write_text("X,Y,Z,Intensity\\n1,2,3,0.5\\n4,5,6,0.25\\n")
    >>> cloud = read_text(path)
    >>> cloud.xyz.tolist(), cloud.fields["intensity"].tolist()
    ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [0.5, 0.25])
    """
    path = Path(path)
    skip_rows = positive_int(skip_rows, name="skip_rows", allow_zero=True)
    header, comment_crs, consumed, delimiter = _scan_head(path, skip_rows, delimiter)
    names = _parse_spec(columns) if columns is not None else _parse_spec(header) if header else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
            table = np.loadtxt(path, delimiter=delimiter, skiprows=consumed, comments="#", ndmin=2,
                               dtype=np.float64, encoding="utf-8")
    except (ValueError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: not a table of numbers after line {consumed} ({exc})") from None
    if table.size == 0:
        table = np.zeros((0, len(names) if names else 3))
    if names is None:
        if table.shape[1] not in _DEFAULT_SPECS:
            raise FileFormatError(f"{path}: {table.shape[1]} columns and no header: give columns= "
                                  "(e.g. 'x y z intensity')")
        names = _parse_spec(_DEFAULT_SPECS[table.shape[1]])
    if len(names) != table.shape[1]:
        raise FileFormatError(f"{path}: columns names {len(names)} columns {names}, the file has {table.shape[1]}")
    cols = {n: table[:, k] for k, n in enumerate(names) if n != "_"}
    if len(cols) != sum(n != "_" for n in names):
        raise ValidationError(f"columns: names repeat in {names}")
    return _cloud(cols, path=path, crs=crs if crs is not None else comment_crs)


def _scan_head(path: Path, skip_rows: int, delimiter: str | None):
    header = comment_crs = None
    consumed = 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for _ in range(skip_rows):
            if not f.readline():
                break
            consumed += 1
        pending: list[str] = []
        for raw in f:
            line = raw.strip()
            if not line or line.startswith("#"):
                if line.lower().startswith(_CRS_COMMENT):
                    comment_crs = line[len(_CRS_COMMENT):].strip()
                if not pending:
                    consumed += 1
                continue
            pending.append(line)
            if len(pending) == 3:
                break
    # pending: up to three non-comment lines after the skipped ones
    if pending and delimiter is None:
        data = [ln for ln in pending if all(_is_number(t) for t in _split(ln, _sniff(ln)))]
        delimiter = _sniff(data[-1] if data else pending[0])
    i = 0
    if pending and len(_split(pending[0], delimiter)) == 1 and pending[0].isdigit() \
            and (len(pending) == 1 or len(_split(pending[1], delimiter)) > 1):
        i = 1  # PTS point count
    if i < len(pending) and not all(_is_number(t) for t in _split(pending[i], delimiter)):
        header = _split(pending[i].lstrip("/"), delimiter)
        i += 1
    consumed += _physical_lines(path, consumed, i)
    return header, comment_crs, consumed, delimiter


def _physical_lines(path: Path, start: int, wanted: int) -> int:
    """Lines (blank and comments included) from line ``start`` up to ``wanted`` content lines."""
    if wanted == 0:
        return 0
    count = seen = 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for _ in range(start):
            f.readline()
        for raw in f:
            count += 1
            line = raw.strip()
            if line and not line.startswith("#"):
                seen += 1
                if seen == wanted:
                    break
    return count


def _cloud(cols: dict[str, np.ndarray], *, path: Path, crs: str | None) -> PointCloud:
    if {"x", "y", "z"} <= set(cols):
        xyz = np.column_stack([cols.pop(c) for c in "xyz"])
        if crs is not None:
            _crs.parse(crs, name="crs")
        cloud_crs = crs
    elif {"lat", "lon", "alt"} <= set(cols):
        lat, lon, alt = cols.pop("lat"), cols.pop("lon"), cols.pop("alt")
        if lat.size and (np.abs(lat).max() > 90 or np.abs(lon).max() > 180):
            raise FileFormatError(f"{path}: latitudes {lat.min()}..{lat.max()} or longitudes {lon.min()}..{lon.max()} "
                                  "are outside -90..90 / -180..180 (are lat and lon swapped?)")
        if crs is None and lat.size == 0:   # no positions to choose a UTM zone from
            cloud_crs, xyz = None, np.zeros((0, 3))
        else:
            cloud_crs = crs if crs is not None else utm_crs(lon, lat)
            xyz = np.column_stack([*project_lonlat(lon, lat, cloud_crs), alt])
    else:
        raise ValidationError(f"columns: expected x y z or lat lon alt among {sorted(cols)}")
    fields: dict[str, np.ndarray] = {}
    if {"red", "green", "blue"} <= set(cols):
        fields["colors"] = _fields.colors_uint8(np.column_stack([cols.pop(c) for c in ("red", "green", "blue")]),
                                                source=str(path))
    if {"nx", "ny", "nz"} <= set(cols):
        fields["normals"] = np.column_stack([cols.pop(c) for c in ("nx", "ny", "nz")])
    fields.update(_fields.named_fields(cols, source=str(path)))
    return PointCloud(xyz, fields, cloud_crs)


def utm_crs(lon_deg: np.ndarray, lat_deg: np.ndarray) -> str:
    """``"EPSG:326zz"`` (north) or ``"EPSG:327zz"`` (south): WGS 84 / UTM zone of the mean position.

    Examples
    --------
    >>> utm_crs(np.array([7.1]), np.array([50.7])), utm_crs(np.array([-70.6]), np.array([-33.4]))
    ('EPSG:32632', 'EPSG:32719')
    """
    if lon_deg.size == 0:
        return "EPSG:32631"
    lon, lat = float(np.mean(lon_deg)), float(np.mean(lat_deg))
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


def project_lonlat(lon_deg: np.ndarray, lat_deg: np.ndarray, crs: str) -> tuple[np.ndarray, np.ndarray]:
    """WGS 84 longitude / latitude in degrees -> easting / northing in metres of ``crs`` (pyproj).

    Examples
    --------
    The central meridian of UTM zone 32 on the equator is the false easting, 500 km:

    >>> easting, northing = project_lonlat(np.array([9.0, 7.1]), np.array([0.0, 50.7]), "EPSG:32632")
    >>> easting.round(1).tolist(), northing.round(1).tolist()
    ([500000.0, 365824.7], [0.0, 5618186.5])
    """
    import pyproj

    target = _crs.parse(crs)
    transformer = pyproj.Transformer.from_crs("EPSG:4326", target, always_xy=True)
    x, y = transformer.transform(lon_deg, lat_deg)
    return np.asarray(x, np.float64), np.asarray(y, np.float64)


def _formats(values: np.ndarray) -> str:
    if np.issubdtype(values.dtype, np.integer) or values.dtype == np.bool_:
        return "%d"
    return "%.9g" if values.dtype == np.float32 else "%.17g"


def write_text(cloud: PointCloud, path: str | os.PathLike, *, delimiter: str | None = None,
               crs: str | None = None) -> Path:
    """Write ``cloud`` as a text table with a header line (PTS for ``.pts``; module notes).

    Parameters
    ----------
    cloud : the cloud; every field is written (except in ``.pts``).
    path : target file, written atomically.
    delimiter : column separator; ``","`` for ``.csv``, ``" "`` otherwise when None.
    crs : CRS for a ``# crs: <WKT>`` first line; ``cloud.crs`` when None (no line without one).

    Examples
    --------
    >>> import tempfile
    >>> table = PointCloud([[1.0, 2.0, 3.5]], {"labels": np.array([2]), "colors": np.array([[1, 2, 3]], np.uint8)})
    >>> print(write_text(table, Path(tempfile.mkdtemp()) / "points.csv").read_text().strip())
    x,y,z,label,r,g,b
    1,2,3.5,2,1,2,3
    """
    path = Path(path)
    pts = path.suffix.lower() == ".pts"
    if delimiter is None:
        delimiter = "," if path.suffix.lower() == ".csv" else " "
    if delimiter.strip() not in ("", ",", ";") or delimiter in ("\n", "\r"):
        raise ValidationError(f"delimiter: expected ' ', '\\t', ',' or ';', got {delimiter!r}")
    fields = dict(cloud.fields)
    if pts:
        kept = [k for k in ("intensity", "colors") if k in fields]
        dropped = sorted(set(fields) - set(kept))
        if dropped:
            warnings.warn(f"{path}: PTS holds x y z intensity r g b; fields {dropped} are not written", stacklevel=3)
        fields = {k: fields[k] for k in kept}
    cols = [(c, cloud.xyz[:, k]) for k, c in enumerate("xyz")]
    cols += _fields.columns(fields, fmt="text", wide={"colors": ("r", "g", "b"), "normals": ("nx", "ny", "nz")},
                            rename={"labels": "label"}, reserved=_RESERVED)
    for name, v in cols:
        if not (np.issubdtype(v.dtype, np.number) or v.dtype == np.bool_):
            raise ValidationError(f"field {name!r}: text columns hold numbers, got dtype {v.dtype}")
        if np.issubdtype(v.dtype, np.integer) and v.size and max(abs(int(v.min())), abs(int(v.max()))) >= 2 ** 53:
            raise ValidationError(f"field {name!r}: integers beyond 2**53 cannot be written as text here")
    fmt = [_formats(v) for _, v in cols]
    table = np.column_stack([v.astype(np.float64) for _, v in cols]) if cols else np.zeros((len(cloud), 0))
    wkt = _crs.wkt(crs if crs is not None else cloud.crs)
    lines = [f"{_CRS_COMMENT} {wkt}"] if wkt and not pts else []
    lines += [str(len(cloud))] if pts else [delimiter.join(name for name, _ in cols)]

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write("\n".join(lines) + "\n")
            np.savetxt(f, table, fmt=fmt, delimiter=delimiter)

    return write_atomic(path, write)
