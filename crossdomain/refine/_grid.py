"""Compiled spatial hashing for neighbour search: a uniform grid of cells in Z-order.

Points are shifted to a local origin, binned into cubic cells of side ``h``, and sorted by the
Morton code of their cell, so the points of one cell are contiguous and nearby cells lie close
in memory. An open-addressing hash table maps a cell's code to its slice. The kNN search scans
the 3x3x3 block around a point's cell and widens ring by ring until the k-th distance is
certified (no unscanned cell can hold a nearer point); points still open are searched on cells
8x, 64x, ... wider, whose codes are the fine codes shifted, so no second sort is needed.

Why not cKDTree: on 1M surface points on 2 cores ``cKDTree`` (build + ``query(k=20,
workers=-1)``) took 2-4x as long as this grid, nanoflann (pgeof) 1.1-1.5x on shuffled input
and 0.7-0.8x on spatially sorted input (``benchmarks/refine.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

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


@njit(cache=True, parallel=True)
def cell_codes(points, h):
    """(N,) uint64 Morton code of each point's cell; ``points`` are >= 0 (local frame)."""
    n = points.shape[0]
    out = np.empty(n, np.uint64)
    inv = 1.0 / h
    for i in prange(n):
        out[i] = _morton(np.int64(points[i, 0] * inv), np.int64(points[i, 1] * inv), np.int64(points[i, 2] * inv))
    return out


@njit(cache=True)
def _slot(key, shift):
    return (key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(shift)


@njit(cache=True)
def build_cells(codes_sorted):
    """Cell slices of Z-sorted codes: ``start`` (C+1,), ``keys`` (C,), hash ``table``, its bit width."""
    n = codes_sorted.shape[0]
    ncell = 1 if n else 0
    for i in range(1, n):
        if codes_sorted[i] != codes_sorted[i - 1]:
            ncell += 1
    start = np.empty(ncell + 1, np.int64)
    keys = np.empty(ncell, np.uint64)
    start[ncell] = n
    if n:
        start[0] = 0
        keys[0] = codes_sorted[0]
    c = 0
    for i in range(1, n):
        if codes_sorted[i] != codes_sorted[i - 1]:
            c += 1
            start[c] = i
            keys[c] = codes_sorted[i]
    bits = 1
    while (1 << bits) < 2 * ncell:
        bits += 1
    table = np.full(1 << bits, -1, np.int64)
    mask = np.uint64((1 << bits) - 1)
    for ci in range(ncell):
        s = _slot(keys[ci], 64 - bits)
        while table[s] != -1:
            s = (s + np.uint64(1)) & mask
        table[s] = ci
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


@njit(cache=True)
def _insert(d, j, bd, bi, nfound, k):
    """Insert (d, j) into the ascending best list; returns the new count."""
    if nfound < k:
        q = nfound
        nfound += 1
    else:
        q = k - 1
    while q > 1 and bd[q - 1] > d:  # slot 0 holds the point itself
        bd[q] = bd[q - 1]
        bi[q] = bi[q - 1]
        q -= 1
    bd[q] = d
    bi[q] = j
    return nfound


@njit(cache=True)
def _scan(ps, i, x, y, z, s, e, bd, bi, nfound, k):
    for j in range(s, e):
        if j == i:
            continue
        dx = ps[j, 0] - x
        dy = ps[j, 1] - y
        dz = ps[j, 2] - z
        d = dx * dx + dy * dy + dz * dz
        if nfound < k or d < bd[k - 1]:
            nfound = _insert(d, j, bd, bi, nfound, k)
    return nfound


@njit(cache=True)
def _box_d2(x, y, z, a, b, c, h):
    ex = max(a * h - x, 0.0, x - (a + 1) * h)
    ey = max(b * h - y, 0.0, y - (b + 1) * h)
    ez = max(c * h - z, 0.0, z - (c + 1) * h)
    return ex * ex + ey * ey + ez * ez


@njit(cache=True, parallel=True)
def knn_kernel(ps, order, start, keys, table, bits, h, k, offsets, max_ring, out_idx, out_rank, out_dist, pending):
    """k nearest neighbours of every Z-sorted point, written in the caller's (unsorted) order.

    ``ps`` (N, 3) Z-sorted local points; ``order[t]`` is the caller's row of sorted point t.
    Row ``order[t]`` of ``out_idx`` / ``out_dist`` gets the caller's row ids and distances,
    ascending, the point itself first; row t of ``out_rank`` the same neighbours as sorted
    positions. ``pending[t]`` is set where ``max_ring`` rings did not
    certify the result (the caller finishes those points another way).
    """
    ncell = start.shape[0] - 1
    noff = offsets.shape[0]
    block = 64
    nblock = (ncell + block - 1) // block
    inv = 1.0 / h
    for bk in prange(nblock):
        rs = np.empty(noff, np.int64)
        re = np.empty(noff, np.int64)
        bd = np.empty(k, np.float64)
        bi = np.empty(k, np.int64)
        for ci in range(bk * block, min(ncell, (bk + 1) * block)):
            s0 = start[ci]
            e0 = start[ci + 1]
            a = np.int64(ps[s0, 0] * inv)
            b = np.int64(ps[s0, 1] * inv)
            c = np.int64(ps[s0, 2] * inv)
            nr = 0
            for o in range(noff):
                cj = _find(_morton(a + offsets[o, 0], b + offsets[o, 1], c + offsets[o, 2]), keys, table, bits)
                if cj >= 0:
                    rs[nr] = start[cj]
                    re[nr] = start[cj + 1]
                    nr += 1
            for i in range(s0, e0):
                x = ps[i, 0]
                y = ps[i, 1]
                z = ps[i, 2]
                bd[0] = 0.0
                bi[0] = i
                nfound = 1
                for r in range(nr):
                    nfound = _scan(ps, i, x, y, z, rs[r], re[r], bd, bi, nfound, k)
                ring = 1
                while True:
                    safe = min(x - (a - ring) * h, (a + ring + 1) * h - x, y - (b - ring) * h,
                               (b + ring + 1) * h - y, z - (c - ring) * h, (c + ring + 1) * h - z)
                    if nfound == k and bd[k - 1] <= safe * safe:
                        pending[i] = False
                        break
                    ring += 1
                    if ring > max_ring:
                        pending[i] = True
                        break
                    for da in range(-ring, ring + 1):
                        for db in range(-ring, ring + 1):
                            edge = da == -ring or da == ring or db == -ring or db == ring
                            dc = -ring
                            while dc <= ring:
                                ca = a + da
                                cb = b + db
                                cc = c + dc
                                if ca >= 0 and cb >= 0 and cc >= 0 and (
                                        nfound < k or _box_d2(x, y, z, ca, cb, cc, h) < bd[k - 1]):
                                    cj = _find(_morton(ca, cb, cc), keys, table, bits)
                                    if cj >= 0:
                                        nfound = _scan(ps, i, x, y, z, start[cj], start[cj + 1], bd, bi, nfound, k)
                                dc += 1 if edge else 2 * ring
                row = order[i]
                for q in range(nfound):
                    out_idx[row, q] = order[bi[q]]
                    out_rank[i, q] = bi[q]
                    out_dist[row, q] = np.sqrt(bd[q])
                for q in range(nfound, k):
                    out_idx[row, q] = -1
                    out_rank[i, q] = -1
                    out_dist[row, q] = np.inf


@njit(cache=True, parallel=True)
def knn_points_kernel(ps, order, queries, start, keys, table, bits, inv_h, h, shift, k, max_ring,
                      out_idx, out_rank, out_dist, pending):
    """k nearest neighbours of the sorted points ``queries`` on a coarser grid.

    The coarse cells are the fine cells of side ``h`` grouped ``2**shift`` to a side (their
    Morton codes are the fine codes shifted right by ``3 * shift``, so the fine sort order
    serves them). Rings 0..``max_ring`` are scanned with box pruning; ``pending`` marks
    queries still not certified. Outputs as :func:`knn_kernel`.
    """
    side = np.float64(1 << shift) * h
    for qi in prange(queries.shape[0]):
        i = queries[qi]
        x = ps[i, 0]
        y = ps[i, 1]
        z = ps[i, 2]
        a = np.int64(x * inv_h) >> shift
        b = np.int64(y * inv_h) >> shift
        c = np.int64(z * inv_h) >> shift
        bd = np.empty(k, np.float64)
        bi = np.empty(k, np.int64)
        bd[0] = 0.0
        bi[0] = i
        nfound = 1
        pending[qi] = True
        for ring in range(max_ring + 1):
            for da in range(-ring, ring + 1):
                for db in range(-ring, ring + 1):
                    edge = da == -ring or da == ring or db == -ring or db == ring
                    dc = -ring
                    while dc <= ring:
                        ca = a + da
                        cb = b + db
                        cc = c + dc
                        if ca >= 0 and cb >= 0 and cc >= 0 and (
                                nfound < k or _box_d2(x, y, z, ca, cb, cc, side) < bd[k - 1]):
                            cj = _find(_morton(ca, cb, cc), keys, table, bits)
                            if cj >= 0:
                                nfound = _scan(ps, i, x, y, z, start[cj], start[cj + 1], bd, bi, nfound, k)
                        dc += 1 if edge else 2 * ring
            safe = min(x - (a - ring) * side, (a + ring + 1) * side - x, y - (b - ring) * side,
                       (b + ring + 1) * side - y, z - (c - ring) * side, (c + ring + 1) * side - z)
            if nfound == k and bd[k - 1] <= safe * safe * (1.0 - 1e-9):
                pending[qi] = False
                break
        row = order[i]
        for q in range(nfound):
            out_idx[row, q] = order[bi[q]]
            out_rank[i, q] = bi[q]
            out_dist[row, q] = np.sqrt(bd[q])


@njit(cache=True, parallel=True)
def radius_count_kernel(ps, start, keys, table, bits, h, r2, offsets, counts):
    """Number of points within ``sqrt(r2)`` of each Z-sorted point, itself included."""
    ncell = start.shape[0] - 1
    inv = 1.0 / h
    for ci in prange(ncell):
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


@njit(cache=True, parallel=True)
def radius_fill_kernel(ps, order, start, keys, table, bits, h, r2, offsets, counts, indptr_out, sorted_indptr,
                       out_idx, out_rank, out_dist):
    """Fill CSR rows (caller's order): neighbours within the radius, ascending, the point first.

    ``counts[t]`` is the full count of sorted point t; rows keep the nearest
    ``indptr_out[row + 1] - indptr_out[row]`` of them. ``out_rank`` gets the same rows as
    sorted positions, in sorted row order (``sorted_indptr``).
    """
    ncell = start.shape[0] - 1
    inv = 1.0 / h
    for ci in prange(ncell):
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
