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
    """Join runs of columns ``name_0 .. name_{K-1}`` (K >= 2, one dtype) into (N, K) fields.

    Examples
    --------
    >>> g = group({"a_0": np.zeros(2), "a_1": np.ones(2), "b_1": np.ones(2), "c": np.ones(2)})
    >>> {k: v.shape for k, v in g.items()}
    {'a': (2, 2), 'b_1': (2,), 'c': (2,)}
    """
    out: dict[str, np.ndarray] = {}
    names = list(cols)
    i = 0
    while i < len(names):
        m = _INDEXED.match(names[i])
        if m and m.group(2) == "0":
            base, run = m.group(1), [names[i]]
            while (i + len(run) < len(names) and names[i + len(run)] == f"{base}_{len(run)}"
                   and cols[names[i + len(run)]].dtype == cols[names[i]].dtype):
                run.append(names[i + len(run)])
            if len(run) >= 2 and base not in cols and base not in out:
                out[base] = np.column_stack([cols[c] for c in run])
                i += len(run)
                continue
        out[names[i]] = cols[names[i]]
        i += 1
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
    """(N, 3) colours from a file as uint8: 16-bit ranges are divided by 257, 0..1 floats times 255.

    Examples
    --------
    >>> colors_uint8(np.array([[65535, 257, 0]], np.uint16), source="x").tolist()
    [[255, 1, 0]]
    >>> colors_uint8(np.array([[1.0, 0.5, 0.0]]), source="x").tolist()
    [[255, 128, 0]]
    """
    a = np.asarray(values)
    if a.dtype == np.uint8:
        return a
    if a.size == 0:
        return a.astype(np.uint8)
    lo, hi = (0, int(a.max())) if a.dtype.kind == "u" else (float(a.min()), float(a.max()))
    if a.dtype.kind == "f" and lo >= 0.0 and hi <= 1.0 and not np.array_equal(a, np.round(a)):
        return np.round(a * 255.0).astype(np.uint8)
    if lo < 0 or hi > 65535:
        raise FileFormatError(f"{source}: colour values {lo}..{hi} are outside 0..65535")
    if hi > 255:
        if a.dtype.kind in "ui":
            return ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)  # round(a / 257), exactly
        return np.round(a.astype(np.float64) / 257.0).astype(np.uint8)
    return a.astype(np.uint8)


def integral(values: np.ndarray) -> bool:
    """Whether a column holds only whole numbers (so it can become an int32 field)."""
    a = np.asarray(values)
    if np.issubdtype(a.dtype, np.integer):
        return True
    return bool(np.isfinite(a).all() and np.array_equal(a, np.round(a))
                and (a.size == 0 or np.abs(a).max() < 2 ** 31))


def named_fields(cols: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """File columns -> cloud fields: canonical names, integer fields only from whole numbers, groups.

    A column that would become an integer field (``label`` -> ``labels``) but holds fractions
    keeps its own name and values.
    """
    renamed: dict[str, np.ndarray] = {}
    for col, values in cols.items():
        name = canonical(col)
        if name in INTEGER_FIELDS:
            if integral(values):
                values = np.asarray(values).astype(INTEGER_FIELDS[name])
            else:
                name = col
        if name in renamed:
            name = col
        renamed[name] = values
    return group(renamed)
