"""The z-buffer of one view: nearest depth and point index per pixel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crossdomain.core.errors import ValidationError

#: Camera-frame z (metres) at or below which points are ignored: at z -> 0 the pinhole division
#: overflows. The z-buffer kernels and their Python wrappers share it from here.
NEAR_PLANE_M = 1e-6


@dataclass(frozen=True, eq=False)
class ZBuffer:
    """Nearest point per pixel for one camera.

    Attributes
    ----------
    depth : (H, W) float32, camera-frame z in metres of the nearest point; +inf where empty.
    index : (H, W) int64, row of that point in the input array; -1 where empty.

    Examples
    --------
    >>> zb = ZBuffer(depth=np.array([[2.0, np.inf]], dtype=np.float32), index=np.array([[5, -1]]))
    >>> zb.shape, zb.filled.tolist(), zb.coverage()
    ((1, 2), [[True, False]], 0.5)
    """

    depth: np.ndarray
    index: np.ndarray

    def __post_init__(self) -> None:
        if self.depth.ndim != 2 or self.depth.shape != self.index.shape:
            raise ValidationError(f"ZBuffer: depth {self.depth.shape} and index {self.index.shape} must be equal (H, W)")

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape  # type: ignore[return-value]

    @property
    def filled(self) -> np.ndarray:
        """(H, W) bool: pixels that hold a point."""
        return self.index >= 0

    def coverage(self) -> float:
        """Fraction of pixels that hold a point."""
        return float(self.filled.mean()) if self.index.size else 0.0
