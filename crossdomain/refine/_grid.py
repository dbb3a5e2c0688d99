"""Compiled spatial hashing for neighbour search: uniform grids of cells in Z-order.

Points are shifted to a local origin, binned into cubic cells of side ``h``, and sorted by the
Morton code of their cell (a radix sort on all cores), so the points of one cell are contiguous
and nearby cells lie close in memory. Cells 2x, 4x, ... wider are the same sorted points
grouped by shifted codes, so one sort serves a hierarchy of levels. An open-addressing hash
maps cell codes to cells. The kNN search on these cells is in :mod:`crossdomain.refine._knn`,
the radius search here.

Loops over points or cells run on all cores through :func:`crossdomain._threads.run_chunks`:
each ``*_range`` kernel does the part ``lo:hi`` of its loop and releases the GIL (numba's
``parallel=True`` compiled twice as long for the same speed, ``crossdomain/_threads.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crossdomain._threads import run_chunks

#: Bits per axis in a Morton code; a grid has at most 2**21 cells along an axis.
MORTON_BITS = 21
#: Rings scanned around a point's cell before the search moves to 8x wider cells.
MAX_RING = 8


@njit(cache=True)
def _spread(v):
    v = v & np.uint64(0x1FFFFF)
    v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
    return v


@njit(cache=True)
def _morton(a, b, c):
    return _spread(np.uint64(a)) | (_spread(np.uint64(b)) << np.uint64(1)) | (_spread(np.uint64(c)) << np.uint64(2))


#: Fewest points (or cells) per thread chunk of a loop: below 2x this, one thread runs it.
MIN_CHUNK = 1 << 14


@njit(cache=True, nogil=True)
def _cell_codes_range(lo, hi, points, origin, h, out):
    inv = 1.0 / h
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    for i in range(lo, hi):
        out[i] = _morton(np.int64((points[i, 0] - ox) * inv), np.int64((points[i, 1] - oy) * inv),
                         np.int64((points[i, 2] - oz) * inv))


def cell_codes(points: np.ndarray, origin: np.ndarray, h: float) -> np.ndarray:
    """(N,) uint64 Morton code of each point's cell; ``points - origin`` are >= 0."""
    out = np.empty(points.shape[0], np.uint64)
    run_chunks(_cell_codes_range, points.shape[0], points, origin, float(h), out, min_chunk=MIN_CHUNK)
    return out


@njit(cache=True, nogil=True)
def _bounds_range(lo, hi, points):
    lower = np.full(3, np.inf)
    upper = np.full(3, -np.inf)
    for i in range(lo, hi):
        for c in range(3):
            v = points[i, c]
            if v < lower[c]:
                lower[c] = v
            if v > upper[c]:
                upper[c] = v
    return lower, upper


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (3,) corners of the bounding box of (N >= 1, 3) points.

    Why not ``points.min(axis=0)``: NumPy reduces a C-ordered (N, 3) array along axis 0 with
    a strided inner loop, 0.37 s for 10M points here against 0.02 s for this.
    """
    parts = run_chunks(_bounds_range, points.shape[0], points, min_chunk=MIN_CHUNK)
    return (np.min([lo for lo, _ in parts], axis=0), np.max([hi for _, hi in parts], axis=0))


@njit(cache=True, nogil=True)
def _cube_sample_range(lo, hi, points, origin, rotation, side, keep_fraction, out):
    limit = np.uint64(min(keep_fraction, 1.0) * 1.8446744073709552e19)
    inv = 1.0 / side
    for i in range(lo, hi):
        dx = points[i, 0] - origin[0]
        dy = points[i, 1] - origin[1]
        dz = points[i, 2] - origin[2]
        a = np.int64(np.floor((rotation[0, 0] * dx + rotation[0, 1] * dy + rotation[0, 2] * dz) * inv))
        b = np.int64(np.floor((rotation[1, 0] * dx + rotation[1, 1] * dy + rotation[1, 2] * dz) * inv))
        c = np.int64(np.floor((rotation[2, 0] * dx + rotation[2, 1] * dy + rotation[2, 2] * dz) * inv))
        key = np.uint64(a * 73856093) ^ np.uint64(b * 19349663) ^ np.uint64(c * 83492791)
        key = (key ^ (key >> np.uint64(31))) * np.uint64(0x9E3779B97F4A7C15)
        out[i] = (key ^ (key >> np.uint64(29))) < limit


def cube_sample(points: np.ndarray, origin: np.ndarray, rotation: np.ndarray, side: float,
                keep_fraction: float) -> np.ndarray:
    """(N,) bool: the points of a pseudo-random ``keep_fraction`` of the cubes of side ``side``
    of a rotated lattice (cube of p: floor(rotation @ (p - origin) / side), a hash of which
    decides), so every kept point keeps all its neighbours closer than its distance to the
    faces of its cube. The rotation keeps axis-aligned floors and walls off the cube faces."""
    out = np.empty(points.shape[0], np.bool_)
    run_chunks(_cube_sample_range, points.shape[0], points, origin, np.ascontiguousarray(rotation, np.float64),
               float(side), float(keep_fraction), out, min_chunk=MIN_CHUNK)
    return out


@njit(cache=True)
def _slot(key, shift):
    return (key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(shift)


@njit(cache=True, nogil=True)
def _cell_starts_range(lo, hi, codes_sorted, shift, out):
    sh = np.uint64(shift)
    for i in range(lo, hi):
        out[i] = i == 0 or (codes_sorted[i] >> sh) != (codes_sorted[i - 1] >> sh)


def _cell_starts(codes_sorted: np.ndarray, shift: int) -> np.ndarray:
    """(N,) bool: True where a cell of ``codes_sorted >> shift`` begins."""
    out = np.empty(codes_sorted.shape[0], np.bool_)
    run_chunks(_cell_starts_range, codes_sorted.shape[0], codes_sorted, int(shift), out, min_chunk=MIN_CHUNK)
    return out


@njit(cache=True)
def hash_cells(keys):
    """Open-addressing table (load <= 1/2) of cell ids by key, and its bit width."""
    ncell = keys.shape[0]
    bits = 1
    while (1 << bits) < 2 * ncell:
        bits += 1
    table = np.full(1 << bits, -1, np.int32)
    mask = np.uint64((1 << bits) - 1)
    for ci in range(ncell):
        s = _slot(keys[ci], 64 - bits)
        while table[s] != -1:
            s = (s + np.uint64(1)) & mask
        table[s] = np.int32(ci)
    return table, bits


def cell_slices(codes_sorted: np.ndarray, shift: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cells of Z-sorted codes grouped ``2**shift`` to a side (their codes shifted right by
    ``3 * shift``): ``start`` (C+1,) int64 and ``keys`` (C,) uint64."""
    start = np.flatnonzero(_cell_starts(codes_sorted, 3 * shift))
    keys = codes_sorted[start] >> np.uint64(3 * shift)
    return np.append(start, codes_sorted.shape[0]).astype(np.int64), keys


def build_cells(codes_sorted: np.ndarray, shift: int = 0):
    """:func:`cell_slices` and their hash ``table`` with its bit width."""
    start, keys = cell_slices(codes_sorted, shift)
    table, bits = hash_cells(keys)
    return start, keys, table, bits


@njit(cache=True)
def _find(key, keys, table, bits):
    mask = np.uint64(table.shape[0] - 1)
    s = _slot(key, 64 - bits)
    while True:
        ci = table[s]
        if ci == -1 or keys[ci] == key:
            return ci
        s = (s + np.uint64(1)) & mask


#: Bits sorted per pass of :func:`radix_argsort` and the key ranges it counts in parallel.
RADIX_BITS = 11
RADIX_PARTS = 16


@njit(cache=True, nogil=True)
def _radix_count(lo, hi, src_k, shift, part, counts):
    """counts[p, d]: keys of part p (``p * part`` onwards) with digit d at ``shift``, p in lo:hi."""
    sh = np.uint64(shift)
    mask = np.uint64((1 << RADIX_BITS) - 1)
    n = src_k.shape[0]
    for p in range(lo, hi):
        for d in range(counts.shape[1]):
            counts[p, d] = 0
        for t in range(p * part, min(n, (p + 1) * part)):
            counts[p, (src_k[t] >> sh) & mask] += 1


@njit(cache=True)
def _radix_offsets(counts):
    """counts -> where each part's keys of each digit go (an exclusive scan, digit-major)."""
    total = 0
    for d in range(counts.shape[1]):
        for p in range(counts.shape[0]):
            c = counts[p, d]
            counts[p, d] = total
            total += c


@njit(cache=True, nogil=True)
def _radix_scatter(lo, hi, src_k, src_i, shift, part, counts, dst_k, dst_i):
    sh = np.uint64(shift)
    mask = np.uint64((1 << RADIX_BITS) - 1)
    n = src_k.shape[0]
    for p in range(lo, hi):
        for t in range(p * part, min(n, (p + 1) * part)):
            d = (src_k[t] >> sh) & mask
            pos = counts[p, d]
            counts[p, d] = pos + 1
            dst_k[pos] = src_k[t]
            dst_i[pos] = src_i[t]


def radix_argsort(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, keys[order]) of (N,) uint64 keys: a stable LSD radix sort, 11 bits a pass.

    Why not ``np.argsort``: 10M cell codes took 1.1 s (quicksort) / 1.6 s (stable) there and
    0.3 s here on 2 cores (``benchmarks/refine.py`` grid stage); passes cover only the bits
    the largest key uses. The keys are cut into RADIX_PARTS parts, counted and scattered in
    parallel, in order (stable).
    """
    n = keys.shape[0]
    order = np.arange(n, dtype=np.int64)
    if n == 0:
        return order, keys.copy()
    nbits = int(keys.max()).bit_length()
    part = (n + RADIX_PARTS - 1) // RADIX_PARTS
    counts = np.zeros((RADIX_PARTS, 1 << RADIX_BITS), np.int64)
    src_k, dst_k = keys.copy(), np.empty_like(keys)
    src_i, dst_i = order, np.empty(n, np.int64)
    min_parts = max(1, MIN_CHUNK // part)
    for shift in range(0, nbits, RADIX_BITS):
        run_chunks(_radix_count, RADIX_PARTS, src_k, shift, part, counts, min_chunk=min_parts)
        _radix_offsets(counts)
        run_chunks(_radix_scatter, RADIX_PARTS, src_k, src_i, shift, part, counts, dst_k, dst_i, min_chunk=min_parts)
        src_k, dst_k = dst_k, src_k
        src_i, dst_i = dst_i, src_i
    return src_i, src_k


@njit(cache=True, nogil=True)
def _take_local_range(lo, hi, points, order, origin, out):
    for t in range(lo, hi):
        i = order[t]
        for c in range(3):
            out[t, c] = points[i, c] - origin[c]


def take_local(points: np.ndarray, order: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``points[order] - origin`` of (N, 3) points (a parallel gather; NumPy's is serial)."""
    out = np.empty((order.shape[0], 3), np.float64)
    run_chunks(_take_local_range, order.shape[0], points, order, origin, out, min_chunk=MIN_CHUNK)
    return out


@njit(cache=True, nogil=True)
def _scatter_range(lo, hi, src, order, dst):
    for t in range(lo, hi):
        dst[order[t]] = src[t]


def scatter(src: np.ndarray, order: np.ndarray, dst: np.ndarray) -> None:
    """``dst[order[t]] = src[t]`` for 1-D arrays, in parallel.

    Kernels write in spatial order and the results go to the caller's rows array by array:
    at 10M points this took 2.7 s for compute_features' outputs against 3.2 s for writing
    the caller's rows from the kernel directly (thirteen scattered streams at once).
    """
    run_chunks(_scatter_range, order.shape[0], src, order, dst, min_chunk=MIN_CHUNK)


@njit(cache=True, nogil=True)
def _scatter_rows_range(lo, hi, src, order, dst):
    for t in range(lo, hi):
        i = order[t]
        for c in range(src.shape[1]):
            dst[i, c] = src[t, c]


def scatter_rows(src: np.ndarray, order: np.ndarray, dst: np.ndarray) -> None:
    """:func:`scatter` of the rows of 2-D arrays (element loops: a row slice per point is slower)."""
    run_chunks(_scatter_rows_range, order.shape[0], src, order, dst, min_chunk=MIN_CHUNK)


@njit(cache=True, nogil=True)
def _radius_count_range(lo, hi, ps, start, keys, table, bits, h, r2, offsets, counts):
    inv = 1.0 / h
    for ci in range(lo, hi):
        s0 = start[ci]
        a = np.int64(ps[s0, 0] * inv)
        b = np.int64(ps[s0, 1] * inv)
        c = np.int64(ps[s0, 2] * inv)
        for i in range(s0, start[ci + 1]):
            counts[i] = 0
        for o in range(offsets.shape[0]):
            cj = _find(_morton(a + offsets[o, 0], b + offsets[o, 1], c + offsets[o, 2]), keys, table, bits)
            if cj < 0:
                continue
            for i in range(s0, start[ci + 1]):
                x = ps[i, 0]
                y = ps[i, 1]
                z = ps[i, 2]
                n = 0
                for j in range(start[cj], start[cj + 1]):
                    dx = ps[j, 0] - x
                    dy = ps[j, 1] - y
                    dz = ps[j, 2] - z
                    if dx * dx + dy * dy + dz * dz <= r2:
                        n += 1
                counts[i] += n


def radius_count_kernel(ps, start, keys, table, bits, h, r2, offsets, counts) -> None:
    """Number of points within ``sqrt(r2)`` of each Z-sorted point, itself included."""
    run_chunks(_radius_count_range, start.shape[0] - 1, ps, start, keys, table, int(bits), float(h), float(r2),
               offsets, counts, min_chunk=MIN_CHUNK // 16)


@njit(cache=True, nogil=True)
def _radius_fill_range(lo, hi, ps, order, start, keys, table, bits, h, r2, offsets, counts, indptr_out,
                       sorted_indptr, out_idx, out_rank, out_dist):
    inv = 1.0 / h
    for ci in range(lo, hi):
        s0 = start[ci]
        a = np.int64(ps[s0, 0] * inv)
        b = np.int64(ps[s0, 1] * inv)
        c = np.int64(ps[s0, 2] * inv)
        for i in range(s0, start[ci + 1]):
            x = ps[i, 0]
            y = ps[i, 1]
            z = ps[i, 2]
            m = counts[i]
            d = np.empty(m, np.float64)
            idx = np.empty(m, np.int64)
            d[0] = -1.0  # the point itself sorts first
            idx[0] = i
            n = 1
            for o in range(offsets.shape[0]):
                cj = _find(_morton(a + offsets[o, 0], b + offsets[o, 1], c + offsets[o, 2]), keys, table, bits)
                if cj < 0:
                    continue
                for j in range(start[cj], start[cj + 1]):
                    if j == i:
                        continue
                    dx = ps[j, 0] - x
                    dy = ps[j, 1] - y
                    dz = ps[j, 2] - z
                    dd = dx * dx + dy * dy + dz * dz
                    if dd <= r2:
                        d[n] = dd
                        idx[n] = j
                        n += 1
            _shell_sort(d, idx, n)
            row = order[i]
            base = indptr_out[row]
            sbase = sorted_indptr[i]
            for q in range(indptr_out[row + 1] - base):
                out_idx[base + q] = order[idx[q]]
                out_rank[sbase + q] = idx[q]
                out_dist[base + q] = np.sqrt(max(d[q], 0.0))


def radius_fill_kernel(ps, order, start, keys, table, bits, h, r2, offsets, counts, indptr_out, sorted_indptr,
                       out_idx, out_rank, out_dist) -> None:
    """Fill CSR rows (caller's order): neighbours within the radius, ascending, the point first.

    ``counts[t]`` is the full count of sorted point t; rows keep the nearest
    ``indptr_out[row + 1] - indptr_out[row]`` of them. ``out_rank`` gets the same rows as
    sorted positions, in sorted row order (``sorted_indptr``).
    """
    run_chunks(_radius_fill_range, start.shape[0] - 1, ps, order, start, keys, table, int(bits), float(h), float(r2),
               offsets, counts, indptr_out, sorted_indptr, out_idx, out_rank, out_dist, min_chunk=MIN_CHUNK // 16)


@njit(cache=True)
def _shell_sort(d, idx, n):
    """Sort ``d[:n]`` ascending, carrying ``idx`` along (ties keep no particular order)."""
    gap = 1
    while gap < n // 3:
        gap = 3 * gap + 1
    while gap >= 1:
        for a in range(gap, n):
            dv = d[a]
            iv = idx[a]
            b = a
            while b >= gap and (d[b - gap] > dv or (d[b - gap] == dv and idx[b - gap] > iv)):
                d[b] = d[b - gap]
                idx[b] = idx[b - gap]
                b -= gap
            d[b] = dv
            idx[b] = iv
        gap //= 3


def block_offsets(ring: int) -> np.ndarray:
    """(M, 3) int64 cell offsets of the cube of half-width ``ring``, nearest cells first."""
    r = np.arange(-ring, ring + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.ascontiguousarray(off[np.argsort(np.abs(off).sum(axis=1), kind="stable")], dtype=np.int64)
