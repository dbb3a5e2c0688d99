"""The point cloud: float64 coordinates plus named per-point fields."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_points

#: Conventional dtypes of the well-known fields. Other fields keep the dtype they are given.
FIELD_DTYPES: dict[str, np.dtype] = {
    "colors": np.dtype(np.uint8),       # (N, 3) RGB
    "intensity": np.dtype(np.float32),  # (N,)
    "normals": np.dtype(np.float32),    # (N, 3) unit vectors
    "labels": np.dtype(np.int32),       # (N,) -1 unlabelled, 0 background, 1.. classes
    "instance": np.dtype(np.int32),     # (N,) -1 none
    "confidence": np.dtype(np.float32),  # (N,) in [0, 1]
}

_FIELD_WIDTH = {"colors": 3, "normals": 3}


@dataclass(eq=False)
class PointCloud:
    """A point cloud: ``xyz`` float64 (N, 3) in metres and named per-point ``fields``.

    Coordinates stay float64: survey coordinates (UTM northings ~5e6 m) lose centimetres in
    float32. Every field has N rows; ``colors`` (N, 3) uint8 RGB, ``normals`` (N, 3), ``intensity``
    (N,) float32, ``labels`` (N,) int32 (-1 unlabelled, 0 background) and any other name a file or
    pipeline adds.

    Parameters
    ----------
    xyz : (N, 3) array-like, converted to float64; NaN or inf is an error.
    fields : mapping of name to (N,) or (N, K) arrays.
    crs : coordinate reference system of ``xyz``, as a string that ``pyproj.CRS.from_user_input``
        accepts (WKT as read from a file, or ``"EPSG:32632"``); None when unknown or local.
    file_layout : how the file it was read from stores it, for the writer of that format to keep
        (a LAS/LAZ reader's :class:`~crossdomain.io.las.LasLayout`: scales, offsets, point format,
        VLRs/EVLRs, global encoding); None otherwise. Subsets and copies keep it.

    Examples
    --------
    >>> pc = PointCloud([[0, 0, 0], [1, 2, 3]], {"intensity": [0.5, 1.0]})
    >>> len(pc), pc.fields["intensity"].dtype
    (2, dtype('float32'))
    >>> pc[np.array([False, True])].xyz.tolist()
    [[1.0, 2.0, 3.0]]
    """

    xyz: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    crs: str | None = None
    file_layout: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.xyz = as_points(self.xyz, name="xyz")
        if self.crs is not None and (not isinstance(self.crs, str) or not self.crs.strip()):
            raise ValidationError(f"crs: expected None or a non-empty CRS string (WKT, 'EPSG:...'), got {self.crs!r:.80}")
        fields = dict(self.fields)
        self.fields = {}
        for name, values in fields.items():
            self.set_field(name, values)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    def set_field(self, name: str, values: Any) -> None:
        """Add or replace a per-point field, checking its length (and width for known fields)."""
        if not isinstance(name, str) or not name:
            raise ValidationError(f"field name: expected a non-empty string, got {name!r}")
        arr = np.asarray(values)
        if name in FIELD_DTYPES:
            arr = arr.astype(FIELD_DTYPES[name], copy=False)
        if arr.ndim == 0 or arr.shape[0] != len(self):
            raise ValidationError(
                f"field {name!r}: expected {len(self):,} rows (one per point), got shape {arr.shape}")
        width = _FIELD_WIDTH.get(name)
        if width is not None and (arr.ndim != 2 or arr.shape[1] != width):
            raise ValidationError(f"field {name!r}: expected shape ({len(self)}, {width}), got {arr.shape}")
        if arr.ndim > 2:
            raise ValidationError(f"field {name!r}: expected (N,) or (N, K), got shape {arr.shape}")
        self.fields[name] = np.ascontiguousarray(arr)

    def __getitem__(self, selection: Any) -> "PointCloud":
        """Subset of points by boolean mask, index array or slice; fields follow."""
        return PointCloud(self.xyz[selection], {k: v[selection] for k, v in self.fields.items()}, self.crs,
                          self.file_layout)

    def copy(self) -> "PointCloud":
        return PointCloud(self.xyz.copy(), {k: v.copy() for k, v in self.fields.items()}, self.crs, self.file_layout)

    def bounds(self) -> np.ndarray:
        """(2, 3) float64: minimum and maximum corner; NaN for an empty cloud."""
        if len(self) == 0:
            return np.full((2, 3), np.nan)
        return np.stack([self.xyz.min(axis=0), self.xyz.max(axis=0)])

    @classmethod
    def concatenate(cls, clouds: "list[PointCloud]") -> "PointCloud":
        """Stack clouds; only the fields that every cloud has are kept.

        The result has the CRS the clouds give (those without one do not count); clouds in
        different CRS are an error.
        """
        if not clouds:
            return cls(np.zeros((0, 3)))
        common = set(clouds[0].fields)
        for c in clouds[1:]:
            common &= set(c.fields)
        crs = {c.crs for c in clouds if c.crs is not None}
        if len(crs) > 1:
            raise ValidationError(f"clouds: expected one CRS, got {len(crs)} different ones")
        return cls(np.concatenate([c.xyz for c in clouds]),
                   {k: np.concatenate([c.fields[k] for c in clouds]) for k in clouds[0].fields if k in common},
                   crs.pop() if crs else None)

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}: {v.dtype}{list(v.shape[1:]) or ''}" for k, v in self.fields.items())
        crs = "" if self.crs is None else f"; crs {self.crs[:40]!r}"
        return f"PointCloud({len(self):,} points; {fields or 'no fields'}{crs})"


def field_summary(fields: Mapping[str, np.ndarray]) -> dict[str, str]:
    """Name -> dtype string (with width for (N, K) fields), as ``crossdomain info`` prints.

    Examples
    --------
    >>> field_summary({"intensity": np.zeros(4, np.uint16), "rgb": np.zeros((4, 3), np.uint8)})
    {'intensity': 'uint16', 'rgb': 'uint8[3]'}
    """
    return {k: (f"{v.dtype}[{v.shape[1]}]" if v.ndim == 2 else str(v.dtype)) for k, v in fields.items()}
