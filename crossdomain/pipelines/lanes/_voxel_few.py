"""Compiled voxel max-intensity grid for clouds with few occupied voxels: one table per thread.

When the voxels are few (their table fits in a core's cache), moving every point to a bucket
(:mod:`crossdomain.pipelines.lanes._voxel`) costs more than the aggregation itself. Here:

1. :func:`keys_range`: every point's key (the same packing), in parallel chunks, written into
   the array that ends up holding each point's voxel.
2. :func:`table_range`: the keys are split into one range per thread at quantiles of a sample
   of the points; every thread reads all the keys in input order, keeps those in its range
   (compacted a block at a time, without a branch per point) and aggregates their points in its
   own open-addressing table, one cache line per voxel: coordinate sums relative to the origin,
   max intensity, count. So each voxel's sums run over its points in input order, as
   ``np.bincount``'s do, and the result is bit for bit the NumPy reference's on any number of
   threads (splitting the points between threads instead would sum a voxel in two parts).
   The ranges are consecutive, so the threads' voxels, each sorted by key, concatenate to the
   global key order.
3. :func:`voxel_of_point_range`: each key, in parallel chunks, is replaced by its voxel's rank,
   looked up in one table of the sorted keys (:func:`rank_table`).

A thread's table that would pass ``cap`` voxels stops (the caller then takes the bucket path),
so a wrong guess from the sample costs a fraction of a pass.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crossdomain.pipelines.lanes._voxel import _EMPTY, _key, _key_order, _slot

#: Fewest points per thread chunk of a pass over the points (below 2x this, one thread runs it).
MIN_CHUNK = 1 << 14
#: Keys a thread compacts (its own, without branching) before aggregating them.
_BLOCK = 1024
#: Columns of a table row (one 64-byte cache line per voxel): the key's bits, the coordinate
#: sums relative to the origin, the max intensity and the count.
_KEY, _SX, _SY, _SZ, _MAX, _COUNT = range(6)


@njit(cache=True, nogil=True)
def bounds_range(lo, hi, xyz):
    """(3,) lower and upper corners of rows ``lo:hi``, and whether all their values are finite
    (``v - v == 0`` fails for NaN and +-inf: no branch per value)."""
    x0 = y0 = z0 = np.inf
    x1 = y1 = z1 = -np.inf
    finite = True
    for i in range(lo, hi):
        x = xyz[i, 0]
        y = xyz[i, 1]
        z = xyz[i, 2]
        finite &= (x - x == 0.0) & (y - y == 0.0) & (z - z == 0.0)
        x0 = min(x0, x)
        x1 = max(x1, x)
        y0 = min(y0, y)
        y1 = max(y1, y)
        z0 = min(z0, z)
        z1 = max(z1, z)
    return np.array([x0, y0, z0]), np.array([x1, y1, z1]), finite


@njit(cache=True)
def sample_keys(xyz, origin, size, by, bz, m):
    """(m,) sorted keys of ``m`` points evenly spaced through the input (all when fewer)."""
    n = xyz.shape[0]
    m = min(m, n)
    sy = np.uint64(by + bz)
    sz = np.uint64(bz)
    keys = np.empty(m, np.uint64)
    for j in range(m):
        keys[j] = _key(xyz, (j * n) // m, origin[0], origin[1], origin[2], size, sy, sz)
    keys.sort()
    return keys


@njit(cache=True, nogil=True)
def keys_range(lo, hi, xyz, origin, size, by, bz, keys):
    """``keys[i]``: the key of point i, for ``lo <= i < hi``."""
    sy = np.uint64(by + bz)
    sz = np.uint64(bz)
    for i in range(lo, hi):
        keys[i] = _key(xyz, i, origin[0], origin[1], origin[2], size, sy, sz)


@njit(cache=True, nogil=True)
def _empty_rows(bits):
    """(2^bits, 8) float64 table rows, each one aligned cache line, all keys empty."""
    s = 1 << bits
    raw = np.empty(s * 8 + 8)
    first = ((64 - raw.ctypes.data % 64) % 64) // 8
    rows = raw[first:first + s * 8].reshape((s, 8))
    rows.view(np.uint64)[:, _KEY] = _EMPTY
    return rows


@njit(cache=True, nogil=True, inline="always")
def _find(keys, key, bits):
    """Row of ``key`` in the table, or the empty row where it goes (Fibonacci hashing, linear probing)."""
    mask = (1 << bits) - 1
    h = np.int64((key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(64 - bits))
    while True:
        k = keys[h, _KEY]
        if k == key or k == _EMPTY:
            return h
        h = (h + 1) & mask


@njit(cache=True, nogil=True)
def _aggregate(xyz, values, keys, picked, j, m, ox, oy, oz, rows, bits, u):
    """Points ``picked[j:m]`` into the table until it is half full; returns (next j, voxels)."""
    table = rows.view(np.uint64)
    limit = 1 << (bits - 1)
    while j < m:
        i = picked[j]
        key = keys[i]
        h = _find(table, key, bits)
        if table[h, _KEY] == key:
            rows[h, _SX] += xyz[i, 0] - ox
            rows[h, _SY] += xyz[i, 1] - oy
            rows[h, _SZ] += xyz[i, 2] - oz
            top = rows[h, _MAX]  # a tie takes the later value, as np.maximum does (-0.0 then 0.0 gives 0.0)
            value = np.float64(values[i])
            rows[h, _MAX] = top if top > value else value
            rows[h, _COUNT] += 1.0
        else:
            if u == limit:
                return j, u
            table[h, _KEY] = key
            rows[h, _SX] = xyz[i, 0] - ox
            rows[h, _SY] = xyz[i, 1] - oy
            rows[h, _SZ] = xyz[i, 2] - oz
            rows[h, _MAX] = values[i]
            rows[h, _COUNT] = 1.0
            u += 1
        j += 1
    return j, u


@njit(cache=True, nogil=True)
def _regrown(rows, bits):
    """The table's rows in a table of twice the size (``bits`` the new table's bits)."""
    grown = _empty_rows(bits)
    table = rows.view(np.uint64)
    grown_table = grown.view(np.uint64)
    for h in range(rows.shape[0]):
        if table[h, _KEY] != _EMPTY:
            g = _find(grown_table, table[h, _KEY], bits)
            for c in range(6):
                grown[g, c] = rows[h, c]
    return grown


@njit(cache=True, nogil=True)
def table_range(lo, hi, xyz, values, keys, origin, cuts, bits, cap):
    """The voxels whose keys lie in ``cuts[lo]:cuts[hi]``, over all points in input order.

    Returns their keys (increasing), (V, 3) coordinate sums relative to the origin, (V,)
    float32 max intensity and (V,) int64 counts, and False (with nothing) once the table would
    pass ``cap`` voxels. ``bits``: the first table's bits (it doubles when half full).
    """
    klo = cuts[lo]
    span = cuts[hi] - klo
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    n = keys.shape[0]
    rows = _empty_rows(bits)
    picked = np.empty(_BLOCK, np.int64)
    u = 0
    for b in range(0, n, _BLOCK):
        m = 0
        for i in range(b, min(n, b + _BLOCK)):
            picked[m] = i
            m += np.int64(keys[i] - klo < span)  # unsigned: klo <= key < cuts[hi]
        j, u = _aggregate(xyz, values, keys, picked, 0, m, ox, oy, oz, rows, bits, u)
        while j < m:
            if 2 * u > cap:
                return (np.empty(0, np.uint64), np.empty((0, 3), np.float64), np.empty(0, np.float32),
                        np.empty(0, np.int64), False)
            bits += 1
            rows = _regrown(rows, bits)
            j, u = _aggregate(xyz, values, keys, picked, j, m, ox, oy, oz, rows, bits, u)
    table = rows.view(np.uint64)
    ukey = np.empty(u, np.uint64)
    row_of = np.empty(u, np.int64)
    w = 0
    for h in range(rows.shape[0]):
        if table[h, _KEY] != _EMPTY:
            ukey[w] = table[h, _KEY]
            row_of[w] = h
            w += 1
    order = _key_order(ukey, u) if u > 0 else np.empty(0, np.int64)
    sums = np.empty((u, 3), np.float64)
    top = np.empty(u, np.float32)
    counts = np.empty(u, np.int64)
    for r in range(u):
        h = row_of[order[r]]
        ukey[r] = table[h, _KEY]
        sums[r, 0] = rows[h, _SX]
        sums[r, 1] = rows[h, _SY]
        sums[r, 2] = rows[h, _SZ]
        top[r] = rows[h, _MAX]
        counts[r] = np.int64(rows[h, _COUNT])
    return ukey, sums, top, counts, True


@njit(cache=True)
def rank_table(keys):
    """An open-addressing (2^bits, 2) table from each of the distinct ``keys`` to its index, and bits."""
    bits = 4
    while (1 << bits) < 2 * keys.shape[0]:
        bits += 1
    table = np.full((1 << bits, 2), _EMPTY, np.uint64)
    for r in range(keys.shape[0]):
        h = _slot(table, keys[r], bits)
        table[h, 0] = keys[r]
        table[h, 1] = r
    return table, bits


@njit(cache=True, nogil=True)
def voxel_of_point_range(lo, hi, keys, table, bits, out):
    """``out[i]``: the index of ``keys[i]`` in the table of :func:`rank_table`, for ``lo <= i < hi``
    (``out`` may be ``keys`` viewed as int64)."""
    for i in range(lo, hi):
        out[i] = np.int64(table[_slot(table, keys[i], bits), 1])
