"""Helpers shared by the cloud readers and writers: field names, file columns, storable dtypes.

A file stores one scalar per column; a cloud field is (N,) or (N, K). Writers flatten a (N, K)
field ``name`` into columns ``name_0 .. name_{K-1}`` (colours and normals use each format's own
names) and readers group such runs of columns back into one field.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INDEXED = re.compile(r"^(.+)_(\d+)$")

#: Names that files use for our well-known fields (matched case-insensitively on read).
CANONICAL = {
    "intensity": "intensity", "label": "labels", "labels": "labels", "instance": "instance",
    "confidence": "confidence", "scan_index": "scan_index",
}

#: dtypes of fields that the readers produce, beyond core's FIELD_DTYPES.
INTEGER_FIELDS = {"labels": np.int32, "instance": np.int32, "scan_index": np.int32}


def check_name(name: str, *, fmt: str) -> str:
    """Return ``name`` when a file column may carry it (letters, digits, '_'; not a digit first)."""
    if not _NAME.match(name):
        raise ValidationError(
            f"field {name!r}: {fmt} column names must be letters, digits and '_' (not starting with a digit)")
    return name


def columns(fields: Mapping[str, np.ndarray], *, fmt: str, wide: Mapping[str, tuple[str, ...]] | None = None,
            rename: Mapping[str, str] | None = None, prefix: str = "",
            reserved: Iterable[str] = ()) -> list[tuple[str, np.ndarray]]:
    """Flatten cloud fields into ``(column name, (N,) array)`` pairs in field order.

    Parameters
    ----------
    fields : the cloud's fields.
    fmt : format name for error messages ("PLY", "LAS", ...).
    wide : field -> column names for (N, K) fields the format names itself (``colors`` ->
        ``("red", "green", "blue")``).
    rename : field -> column name for (N,) fields (``labels`` -> ``"label"``), before ``prefix``.
    prefix : prepended to every column not named by ``wide`` (PLY's ``scalar_``).
    reserved : column names the format uses itself (``x``, ``y``, ``z``); a field may not take one.

    Examples
    --------
    >>> cols = columns({"labels": np.array([1, 2]), "rgb2": np.zeros((2, 2))}, fmt="PLY",
    ...                rename={"labels": "label"}, prefix="scalar_")
    >>> [name for name, _ in cols]
    ['scalar_label', 'scalar_rgb2_0', 'scalar_rgb2_1']
    """
    wide = wide or {}
    rename = rename or {}
    reserved = {r.lower() for r in reserved}
    out: list[tuple[str, np.ndarray]] = []
    own: set[str] = set()
    for name, values in fields.items():
        check_name(name, fmt=fmt)
        if name in wide:
            out.extend((col, values[:, k]) for k, col in enumerate(wide[name]))
            continue
        base = prefix + rename.get(name, name)
        named = [(base, values)] if values.ndim == 1 else \
            [(f"{base}_{k}", values[:, k]) for k in range(values.shape[1])]
        own.update(col for col, _ in named)
        out.extend(named)
    seen: set[str] = set()
    for col, _ in out:
        if (col in own and col.lower() in reserved) or col.lower() in seen:
            raise ValidationError(f"field column {col!r}: clashes with another {fmt} column of that name")
        seen.add(col.lower())
    return out


def group(cols: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Join columns ``name_0 .. name_{K-1}`` (K >= 2, one dtype) into (N, K) fields, in index order
    wherever they stand (Open3D writes a PCD's columns in hash order).

    The field takes the place of its first column; a set of columns with a gap in its indices,
    mixed dtypes, or a base name that is itself a column stays as separate columns.

    Examples
    --------
    >>> g = group({"a_1": np.ones(2), "c": np.ones(2), "a_0": np.zeros(2), "b_1": np.ones(2)})
    >>> {k: v.shape for k, v in g.items()}, g["a"][0].tolist()
    ({'a': (2, 2), 'c': (2,), 'b_1': (2,)}, [0.0, 1.0])
    """
    members: dict[str, dict[int, str]] = {}
    for name in cols:
        m = _INDEXED.match(name)
        if m and (m.group(2) == "0" or not m.group(2).startswith("0")):
            members.setdefault(m.group(1), {})[int(m.group(2))] = name
    joined: dict[str, str] = {}  # first column -> base name
    for base, by_index in members.items():
        names = [by_index.get(k) for k in range(len(by_index))]
        if (len(names) >= 2 and None not in names and base not in cols
                and len({cols[c].dtype for c in names}) == 1):
            joined[next(c for c in cols if c in names)] = base
        else:
            members[base] = {}
    taken = {c for base, by_index in members.items() for c in by_index.values()}
    out: dict[str, np.ndarray] = {}
    for name in cols:
        if name in joined:
            base = joined[name]
            out[base] = np.column_stack([cols[members[base][k]] for k in range(len(members[base]))])
        elif name not in taken:
            out[name] = cols[name]
    return out


def canonical(name: str) -> str:
    """Our field name for a file's column name (``Intensity`` -> ``intensity``, ``label`` -> ``labels``)."""
    return CANONICAL.get(name.lower(), name)


def storable(values: np.ndarray, *, name: str, fmt: str, allowed: Iterable[str]) -> np.ndarray:
    """``values`` in a dtype the format stores, without changing any value.

    bool becomes uint8, float16 float32; a 64-bit integer column that the format cannot store
    becomes int32 or uint32 when its values fit, else float64 when |values| < 2**53.

    Examples
    --------
    >>> storable(np.array([1, -2], np.int64), name="n", fmt="PLY", allowed=("i4", "f8")).dtype
    dtype('int32')
    """
    allowed = [np.dtype(a) for a in allowed]
    a = np.asarray(values)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    elif a.dtype == np.float16:
        a = a.astype(np.float32)
    if a.dtype in allowed:
        return a
    if np.issubdtype(a.dtype, np.integer):
        lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
        for dt in (d for d in (np.dtype(np.int32), np.dtype(np.uint32)) if d in allowed):
            info = np.iinfo(dt)
            if info.min <= lo and hi <= info.max:
                return a.astype(dt)
        if np.dtype(np.float64) in allowed and max(abs(lo), abs(hi)) < 2 ** 53:
            return a.astype(np.float64)
    if np.issubdtype(a.dtype, np.floating) and np.dtype(np.float64) in allowed and a.dtype.itemsize <= 8:
        return a.astype(np.float64)
    raise ValidationError(f"field {name!r}: {fmt} cannot store dtype {a.dtype} "
                          f"(it stores {', '.join(sorted({str(d) for d in allowed}))})")


def xyz_dtype(xyz: np.ndarray) -> np.dtype:
    """float32 when every coordinate is exactly a float32, else float64 (so UTM coordinates survive).

    Examples
    --------
    >>> xyz_dtype(np.array([[0.5, 1.0, 2.0]])), xyz_dtype(np.array([[5600000.001, 0.0, 0.0]]))
    (dtype('float32'), dtype('float64'))
    """
    return np.dtype(np.float32) if np.array_equal(xyz.astype(np.float32), xyz) else np.dtype(np.float64)


def colors_uint8(values: np.ndarray, *, source: str) -> np.ndarray:
    """(N, 3) colours from a file as uint8, scaled by the property's type and range (as Open3D does).

    Floats within 0..1 are 0..1 colours (times 255), whole numbers or not, so a class-coloured
    cloud of pure white / red / black stays that; floats beyond 1 are 0..255 (or 0..65535) values.
    Integer and float ranges beyond 255 are 16-bit colours, divided by 257.

    Examples
    --------
    >>> colors_uint8(np.array([[65535, 257, 0]], np.uint16), source="x").tolist()
    [[255, 1, 0]]
    >>> colors_uint8(np.array([[1.0, 0.5, 0.0]]), source="x").tolist()
    [[255, 128, 0]]
    >>> colors_uint8(np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0]], np.float32), source="x").tolist()
    [[255, 255, 255], [255, 0, 0]]
    """
    a = np.asarray(values)
    if a.dtype == np.uint8:
        return a
    if a.size == 0:
        return a.astype(np.uint8)
    lo, hi = (0, int(a.max())) if a.dtype.kind == "u" else (float(a.min()), float(a.max()))
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise FileFormatError(f"{source}: colour values include NaN or inf")
    if a.dtype.kind == "f" and lo >= 0.0 and hi <= 1.0:
        return np.round(a.astype(np.float64) * 255.0).astype(np.uint8)
    if lo < 0 or hi > 65535:
        raise FileFormatError(f"{source}: colour values {lo}..{hi} are outside 0..65535")
    if hi > 255:
        if a.dtype.kind in "ui":
            return ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)  # round(a / 257), exactly
        return np.round(a.astype(np.float64) / 257.0).astype(np.uint8)
    return np.round(a).astype(np.uint8) if a.dtype.kind == "f" else a.astype(np.uint8)


def integral(values: np.ndarray) -> bool:
    """Whether a column holds only whole numbers within int32 (so it can become an int32 field).

    Examples
    --------
    >>> integral(np.array([1, 2], np.uint32)), integral(np.array([2 ** 31], np.uint32)), integral([0.5])
    (True, False, False)
    """
    a = np.asarray(values)
    if a.size == 0:
        return bool(np.issubdtype(a.dtype, np.number))
    if np.issubdtype(a.dtype, np.integer):
        return bool(-2 ** 31 <= int(a.min()) and int(a.max()) < 2 ** 31)
    return bool(np.isfinite(a).all() and np.array_equal(a, np.round(a)) and np.abs(a).max() < 2 ** 31)


def named_fields(cols: Mapping[str, np.ndarray], *, source: str = "") -> dict[str, np.ndarray]:
    """File columns -> cloud fields: canonical names, integer fields only from whole numbers, groups.

    A column that would become an int32 field (``label`` -> ``labels``) but holds fractions
    keeps its own name and values; one whose integers lie beyond int32 (PCL's uint32 labels,
    packed ``instance << 16 | class`` ids) keeps its own name (``<name>_raw`` when that is the
    field's name itself), dtype and values, with a warning, instead of wrapping negative.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True):
    ...     f = named_fields({"label": np.array([1, 2 ** 32 - 1], np.uint32)})
    >>> list(f), f["label"].tolist()
    (['label'], [1, 4294967295])
    """
    renamed: dict[str, np.ndarray] = {}
    for col, values in cols.items():
        name = canonical(col)
        if name in INTEGER_FIELDS:
            if integral(values):
                values = np.asarray(values).astype(INTEGER_FIELDS[name])
            else:
                wide = np.issubdtype(np.asarray(values).dtype, np.integer)
                name = f"{col}_raw" if col == canonical(col) else col
                if wide:
                    import warnings
                    warnings.warn(f"{source + ': ' if source else ''}column {col!r} holds values up to "
                                  f"{int(np.max(values)):,}, beyond int32 {canonical(col)}; kept as field {name!r} "
                                  f"({np.asarray(values).dtype})", stacklevel=3)
        if name in renamed:
            name = col
        renamed[name] = values
    return group(renamed)
