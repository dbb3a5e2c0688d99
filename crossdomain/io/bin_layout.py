"""The column layout of a headerless float32 ``.bin`` point file: KITTI, nuScenes or named fields.

A ``.bin`` scan has no header: only its byte count and its values tell how many float32 a point
holds. The layouts users have:

- ``kitti``: 4 float32 a point, ``x y z reflectance`` (KITTI, SemanticKITTI);
- ``nuscenes``: 5 float32, ``x y z intensity ring`` (nuScenes ``LIDAR_TOP/*.pcd.bin``; intensity
  0..255, ring the laser index);
- field names, e.g. ``"x y z r g b"`` (ScanNet / SUN RGB-D ``.bin``, VoteNet's 6 float32):
  ``x y z`` are the coordinates, ``r g b`` the colours (0..1 or 0..255), ``intensity`` /
  ``reflectance`` the intensity, ``ring`` an integer field, ``_`` a column to skip, any other name
  a float32 field.

Without a layout (:func:`detect_bin_layout`) a name ending in ``.pcd.bin`` is nuScenes, and any
other ``.bin`` is KITTI only when its values look like it: a size of whole 16-byte points,
non-negative finite reflectance, and no other width (5 or 6 float32) whose columns are clearly
more alike than KITTI's (a nuScenes sweep read 4 floats at a time puts coordinates into the
reflectance column). Otherwise the reader refuses in one line and asks for ``--bin-layout``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError

#: The named layouts and their columns.
LAYOUTS: dict[str, tuple[str, ...]] = {"kitti": ("x", "y", "z", "intensity"),
                                       "nuscenes": ("x", "y", "z", "intensity", "ring")}
#: Column names read as the ``intensity`` field.
INTENSITY_NAMES = ("intensity", "reflectance")
#: Other widths tried against KITTI's 4 when no layout is given (float32 a point).
OTHER_WIDTHS = (5, 6)
#: Points a file needs before the column statistics of :func:`detect_bin_layout` are used.
MIN_POINTS_FOR_STATISTICS = 64
#: Leading float32 values the column statistics look at (whole rows of 4, 5 and 6).
SAMPLE_FLOATS = 600_000
#: Another width wins over KITTI's when its column mixing is below this share of KITTI's.
MIXING_RATIO = 0.7
_NAMED = {"kitti": "a KITTI scan", "nuscenes": "a nuScenes sweep"}
_HINT = "give bin_layout kitti, nuscenes or the column names (e.g. 'x y z r g b'); docs/io.md"


@dataclass(frozen=True)
class BinLayout:
    """The columns of a ``.bin`` file, one float32 each; ``name`` is how the user called it.

    Examples
    --------
    >>> BinLayout("kitti", LAYOUTS["kitti"]).width
    4
    """

    name: str
    columns: tuple[str, ...]

    @property
    def width(self) -> int:
        return len(self.columns)


def parse_bin_layout(value: str | BinLayout) -> BinLayout:
    """``kitti``, ``nuscenes`` or column names separated by spaces or commas.

    Examples
    --------
    >>> parse_bin_layout("nuscenes").columns
    ('x', 'y', 'z', 'intensity', 'ring')
    >>> parse_bin_layout("x,y,z,r,g,b").width
    6
    >>> parse_bin_layout("x y r g b")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: bin_layout: 'x y r g b' lacks column z; expected kitti, nuscenes or column names with x, y and z (e.g. 'x y z r g b')
    """
    if isinstance(value, BinLayout):
        return value
    text = str(value).strip()
    if text.lower() in LAYOUTS:
        return BinLayout(text.lower(), LAYOUTS[text.lower()])
    names = tuple(n for n in re.split(r"[\s,]+", text.lower()) if n)
    expected = "expected kitti, nuscenes or column names with x, y and z (e.g. 'x y z r g b')"
    for axis in "xyz":
        if axis not in names:
            raise ValidationError(f"bin_layout: {value!r} lacks column {axis}; {expected}")
    repeated = sorted({n for n in names if names.count(n) > 1 and n != "_"})
    if repeated:
        raise ValidationError(f"bin_layout: {value!r} names {', '.join(repeated)} twice; {expected}")
    colours = [c for c in "rgb" if c in names]
    if colours and len(colours) != 3:
        raise ValidationError(f"bin_layout: {value!r} has {' '.join(colours)} but not all of r g b; {expected}")
    bad = [n for n in names if not re.fullmatch(r"[a-z_][a-z0-9_]*", n)]
    if bad:
        raise ValidationError(f"bin_layout: {value!r}: column names must be identifiers, got {bad}; {expected}")
    return BinLayout(" ".join(names), names)


def _mixing(values: np.ndarray, width: int) -> float:
    """How alike the columns are when ``values`` are read ``width`` at a time: the mean
    within-column variance of the values' ranks over their total variance (1: every column holds
    the same mix, as when the width is wrong; lower: columns of their own kind)."""
    n = values.size // width
    ranks = np.argsort(np.argsort(values[:n * width], kind="stable"), kind="stable").astype(np.float64)
    table = ranks.reshape(n, width)
    return float(table.var(axis=0).mean() / max(table.var(), 1e-300))


def detect_bin_layout(path: str | os.PathLike, values: np.ndarray) -> BinLayout:
    """The layout of a ``.bin`` file of float32 ``values`` that came without one (module docstring).

    Raises
    ------
    FileFormatError
        A size that no layout explains, or values that are no KITTI scan (one line, asking for
        ``--bin-layout``).

    Examples
    --------
    >>> detect_bin_layout("000000.bin", np.zeros(8, np.float32)).name
    'kitti'
    >>> detect_bin_layout("sweep.pcd.bin", np.zeros(10, np.float32)).columns
    ('x', 'y', 'z', 'intensity', 'ring')
    >>> detect_bin_layout("000000.bin", np.zeros(6, np.float32))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: 000000.bin: 24 bytes is not a whole number of points (16 bytes each: KITTI's float32 x y z reflectance); 6 float32 a point would fit: truncated, or another layout? give bin_layout kitti, nuscenes or the column names (e.g. 'x y z r g b'); docs/io.md
    """
    path = Path(path)
    size = values.size * 4
    if path.name.lower().endswith(".pcd.bin"):
        return BinLayout("nuscenes", LAYOUTS["nuscenes"])
    fits = [w for w in OTHER_WIDTHS if values.size % w == 0 and values.size]
    if values.size % 4:
        also = f"; {' or '.join(map(str, fits))} float32 a point would fit" if fits else ""
        raise FileFormatError(f"{path}: {size:,} bytes is not a whole number of points (16 bytes each: KITTI's "
                              f"float32 x y z reflectance){also}: truncated, or another layout? {_HINT}")
    table = values.reshape(-1, 4)
    finite = bool(np.isfinite(values).all())
    sample = values[:(min(values.size, SAMPLE_FLOATS) // 60) * 60]   # whole rows of every width tried
    negative = int((table[:, 3] < 0).sum()) if finite else 0
    if negative:
        raise FileFormatError(f"{path}: {negative:,} of {len(table):,} points have a negative reflectance: not a "
                              f"KITTI scan (float32 x y z reflectance){_width_note(sample, fits)}; {_HINT}")
    if len(table) >= MIN_POINTS_FOR_STATISTICS and finite:
        kitti = _mixing(sample, 4)
        for w in fits:
            if _mixing(sample, w) < MIXING_RATIO * kitti:
                raise FileFormatError(f"{path}: its values repeat every {w} float32, not every 4: not a KITTI scan "
                                      f"(x y z reflectance); {_HINT}")
    return BinLayout("kitti", LAYOUTS["kitti"])


def _width_note(values: np.ndarray, fits: list[int]) -> str:
    if not fits or values.size < 60:
        return ""
    best = min(fits, key=lambda w: _mixing(values, w))
    return f" (its values repeat every {best} float32)"


def split_columns(path: str | os.PathLike, values: np.ndarray, layout: BinLayout) -> tuple[np.ndarray, dict]:
    """``values`` (float32, flat) read as ``layout``: coordinates (N, 3) float64 and fields, with
    their ranges checked (finite values; colours 0..1 or 0..255; ring and nuScenes intensity
    0..255, ring whole numbers).

    Raises
    ------
    FileFormatError
        A size that is not a whole number of points, or values out of the layout's ranges.

    Examples
    --------
    >>> values = np.array([1, 2, 3, 0.0, 0.5, 1.0, 4, 5, 6, 1.0, 1.0, 1.0], np.float32)
    >>> xyz, fields = split_columns("scan.bin", values, parse_bin_layout("x y z r g b"))
    >>> xyz.tolist(), fields["colors"].tolist()
    ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[0, 128, 255], [255, 255, 255]])
    """
    path = Path(path)
    w = layout.width
    what = f"{w} float32 a point: {' '.join(layout.columns)}"
    if values.size % w:
        raise FileFormatError(f"{path}: {values.size * 4:,} bytes is not a whole number of points ({w * 4} bytes each, "
                              f"{what}); truncated, or another layout? {_HINT}")
    table = values.reshape(-1, w)
    bad = int((~np.isfinite(table)).any(axis=1).sum())
    if bad:
        raise FileFormatError(f"{path}: {bad:,} of {len(table):,} points hold NaN or infinite values; not "
                              f"{_NAMED.get(layout.name, 'a .bin of this layout')} ({what}); {_HINT}")
    col = {name: table[:, i] for i, name in enumerate(layout.columns) if name != "_"}
    xyz = np.column_stack([col.pop(a) for a in "xyz"]).astype(np.float64)
    fields: dict[str, np.ndarray] = {}

    def refuse(name: str, rule: str, values_: np.ndarray) -> None:
        raise FileFormatError(f"{path}: column {name} of the {layout.name} layout ({what}) holds "
                              f"{float(values_.min()):.4g}..{float(values_.max()):.4g}, expected {rule}: another "
                              f"layout? {_HINT}")

    if all(c in col for c in "rgb"):
        rgb = np.column_stack([col.pop(c) for c in "rgb"])
        if len(rgb) and (rgb.min() < 0 or rgb.max() > 255):
            refuse("r g b", "colours in 0..1 or 0..255", rgb)
        scale = 255.0 if len(rgb) and rgb.max() <= 1.0 else 1.0
        fields["colors"] = np.clip(np.rint(rgb * scale), 0, 255).astype(np.uint8)
    for name in INTENSITY_NAMES:
        if name in col:
            intensity = col.pop(name)
            if layout.name == "nuscenes" and len(intensity) and (intensity.min() < 0 or intensity.max() > 255):
                refuse(name, "0..255", intensity)
            fields["intensity"] = intensity.astype(np.float32)
    if "ring" in col:
        ring = col.pop("ring")
        if len(ring) and (ring.min() < 0 or ring.max() > 255 or not np.array_equal(ring, np.rint(ring))):
            refuse("ring", "whole laser numbers 0..255", ring)
        fields["ring"] = ring.astype(np.int32)
    fields.update({name: v.astype(np.float32) for name, v in col.items()})
    return xyz, fields


__all__ = ["BinLayout", "LAYOUTS", "detect_bin_layout", "parse_bin_layout", "split_columns"]
