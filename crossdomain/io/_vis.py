"""Compiled walk over the per-point lists of a COLMAP ``fused.ply.vis`` (private)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def vis_offsets(words, count):  # pragma: no cover - compiled
    """(indptr (count + 1,) int64, positions of the per-point counts (count,) int64, end):
    ``end`` is the first word after the last list, or ``-(i + 1)`` when point ``i`` runs past
    the data."""
    indptr = np.zeros(count + 1, np.int64)
    starts = np.zeros(count, np.int64)
    at = 0
    for i in range(count):
        if at >= words.size:
            return indptr, starts, -(i + 1)
        k = np.int64(words[at])
        if at + 1 + k > words.size:
            return indptr, starts, -(i + 1)
        starts[i] = at
        indptr[i + 1] = indptr[i] + k
        at += 1 + k
    return indptr, starts, at
