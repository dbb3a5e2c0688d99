"""Class names, colours and LAS classification codes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError

#: Label of a point with no evidence.
UNLABELLED = -1
#: Label of background.
BACKGROUND = 0

# A categorical palette (Tableau 10 after a dark grey for background), RGB uint8.
_PALETTE = np.array([
    [80, 80, 80], [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [188, 189, 34], [23, 190, 207], [174, 199, 232], [255, 187, 120],
    [152, 223, 138], [255, 152, 150], [197, 176, 213], [196, 156, 148], [247, 182, 210],
    [219, 219, 141], [158, 218, 229], [127, 127, 127],
], dtype=np.uint8)

#: Colour of unlabelled points in renders.
UNLABELLED_COLOR = np.array([0, 0, 0], dtype=np.uint8)


def default_palette(n: int) -> np.ndarray:
    """(n, 3) uint8 RGB colours, cycling a categorical palette.

    Examples
    --------
    >>> default_palette(3).tolist()
    [[80, 80, 80], [31, 119, 180], [255, 127, 14]]
    >>> default_palette(21)[20].tolist() == default_palette(1)[0].tolist()
    True
    """
    return _PALETTE[np.arange(n) % len(_PALETTE)].copy()


@dataclass(frozen=True)
class ClassMap:
    """Names of classes 0..C-1 (0 is background), their RGB colours and ASPRS LAS codes.

    Parameters
    ----------
    names : C class names; ``names[0]`` is the background class.
    colors : (C, 3) uint8 RGB; a categorical palette when omitted.
    asprs_codes : C LAS classification codes (0..255); when omitted, class i is written as code i.

    Examples
    --------
    >>> cm = ClassMap(("background", "deck", "railing"), asprs_codes=(1, 17, 64))
    >>> cm.to_asprs(np.array([-1, 0, 2])).tolist()
    [0, 1, 64]
    >>> cm.from_asprs(np.array([0, 1, 64, 99])).tolist()
    [-1, 0, 2, -1]
    """

    names: tuple[str, ...]
    colors: Any = None
    asprs_codes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if not names:
            raise ValidationError("names: expected at least one class (background), got none")
        if len(set(names)) != len(names):
            raise ValidationError(f"names: class names must be unique, got {list(names)}")
        object.__setattr__(self, "names", names)
        colors = default_palette(len(names)) if self.colors is None else np.asarray(self.colors)
        if colors.shape != (len(names), 3):
            raise ValidationError(f"colors: expected shape ({len(names)}, 3), got {colors.shape}")
        colors = colors.astype(np.uint8)
        colors.setflags(write=False)
        object.__setattr__(self, "colors", colors)
        if self.asprs_codes is not None:
            codes = tuple(int(c) for c in self.asprs_codes)
            if len(codes) != len(names):
                raise ValidationError(f"asprs_codes: expected {len(names)} codes, got {len(codes)}")
            if any(not 0 <= c <= 255 for c in codes) or len(set(codes)) != len(codes):
                raise ValidationError(f"asprs_codes: expected distinct codes in 0..255, got {list(codes)}")
            if 0 in codes:
                raise ValidationError("asprs_codes: code 0 ('created, never classified') is reserved for unlabelled points")
            object.__setattr__(self, "asprs_codes", codes)

    def __len__(self) -> int:
        return len(self.names)

    # the generated dataclass __eq__ / __hash__ would compare / hash the colour array
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ClassMap):
            return NotImplemented
        return (self.names == other.names and self.asprs_codes == other.asprs_codes
                and np.array_equal(self.colors, other.colors))

    def __hash__(self) -> int:
        return hash((self.names, self.asprs_codes, self.colors.tobytes()))

    def index(self, name: str) -> int:
        """Label of the class called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValidationError(f"class {name!r}: expected one of {list(self.names)}") from None

    def _codes(self) -> np.ndarray:
        return np.asarray(self.asprs_codes if self.asprs_codes is not None else range(len(self)), dtype=np.int64)

    def to_asprs(self, labels: np.ndarray) -> np.ndarray:
        """(N,) labels -> (N,) uint8 LAS codes; unlabelled (-1) becomes 0 ('never classified').

        Without ``asprs_codes`` class i is code i, so label 0 (background) is code 0 as well and
        cannot be told from unlabelled on the way back: give codes to keep the distinction.
        """
        labels = np.asarray(labels)
        if labels.size and (labels.max() >= len(self) or labels.min() < UNLABELLED):
            raise ValidationError(f"labels: expected values in -1..{len(self) - 1}, got {labels.min()}..{labels.max()}")
        lut = np.concatenate([[0], self._codes()])
        return lut[labels + 1].astype(np.uint8)

    def from_asprs(self, codes: np.ndarray) -> np.ndarray:
        """(N,) LAS codes -> (N,) int32 labels; codes not in the map become -1."""
        lut = np.full(256, UNLABELLED, dtype=np.int32)
        lut[self._codes()] = np.arange(len(self), dtype=np.int32)
        if self.asprs_codes is not None:
            lut[0] = UNLABELLED
        return lut[np.asarray(codes, dtype=np.int64)]

    def colorize(self, labels: np.ndarray) -> np.ndarray:
        """(…) int labels -> (…, 3) uint8 RGB; unlabelled is black."""
        labels = np.asarray(labels)
        lut = np.concatenate([UNLABELLED_COLOR[None], self.colors])
        return lut[np.clip(labels, -1, len(self) - 1) + 1]

    def to_dict(self) -> dict:
        out: dict = {"names": list(self.names), "colors": self.colors.tolist()}
        if self.asprs_codes is not None:
            out["asprs_codes"] = list(self.asprs_codes)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "ClassMap":
        if not isinstance(d, dict) or "names" not in d:
            raise ValidationError(f"class map: expected a mapping with 'names', got {d!r:.80}")
        return cls(tuple(d["names"]), d.get("colors"), tuple(d["asprs_codes"]) if d.get("asprs_codes") else None)

    @classmethod
    def from_names(cls, names: Sequence[str]) -> "ClassMap":
        return cls(tuple(names))
