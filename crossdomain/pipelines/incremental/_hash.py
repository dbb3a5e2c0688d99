"""Compiled pieces of the incremental map: an open-addressing int64 hash table, the per-cell
chains of map points and the radius query of a few rows against them.

The map keeps its spatial index between scans (a scan costs its new points, never a rebuild):
``VoxelTable`` maps a packed voxel key to a value, the cell table maps a cell to the newest
point in it and ``next_in_cell`` links each point to the previous one of its cell (a chained
spatial hash, O(1) insertion). A radius query walks the 27 cells around a point.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Bits per axis of a packed cell key; cells span +-2**20 around the map's origin.
AXIS_BITS = 21
AXIS_BIAS = 1 << (AXIS_BITS - 1)
EMPTY = np.int64(-(2 ** 63))
_FIB = np.uint64(11400714819323198485)


def pack_cells(points: np.ndarray, origin: np.ndarray, size_m: float, name: str) -> np.ndarray:
    """(N,) int64 keys of the cells of side ``size_m`` holding ``points`` (N, 3).

    Raises ValueError (through the caller's name) when a point lies more than
    2**20 cells from the origin.
    """
    cells = np.floor((points - origin) / size_m).astype(np.int64) + AXIS_BIAS
    if cells.size and (cells.min() < 0 or cells.max() >= (1 << AXIS_BITS)):
        from crossdomain.core.errors import ValidationError
        far = float(np.abs(points - origin).max())
        raise ValidationError(f"{name}: a point lies {far:.4g} m from the map's origin; cells of {size_m} m "
                              f"reach {AXIS_BIAS * size_m:.4g} m")
    return (cells[:, 0] << (2 * AXIS_BITS)) | (cells[:, 1] << AXIS_BITS) | cells[:, 2]


@njit(cache=True)
def _slot(key, bits):
    return np.int64((np.uint64(key) * _FIB) >> np.uint64(64 - bits))


@njit(cache=True)
def table_get(keys_tab, vals_tab, bits, keys, out):
    mask = (1 << bits) - 1
    for q in range(keys.shape[0]):
        key = keys[q]
        s = _slot(key, bits)
        out[q] = -1
        while keys_tab[s] != EMPTY:
            if keys_tab[s] == key:
                out[q] = vals_tab[s]
                break
            s = (s + 1) & mask


@njit(cache=True, inline="always")
def _find(keys_tab, bits, key):
    """Slot of ``key`` in the open-addressing table, or the empty slot where it would go."""
    mask = (1 << bits) - 1
    s = _slot(key, bits)
    while keys_tab[s] != EMPTY and keys_tab[s] != key:
        s = (s + 1) & mask
    return s


@njit(cache=True)
def table_put(keys_tab, vals_tab, bits, keys, vals):
    """Insert or overwrite; returns the number of keys that were not there before."""
    added = 0
    for q in range(keys.shape[0]):
        key = keys[q]
        s = _find(keys_tab, bits, key)
        if keys_tab[s] == EMPTY:
            added += 1
            keys_tab[s] = key
        vals_tab[s] = vals[q]
    return added


@njit(cache=True)
def chain_insert(keys_tab, vals_tab, bits, cell_keys, first_point, next_in_cell):
    """Push points ``first_point + q`` (q over ``cell_keys``) onto their cells' chains."""
    added = 0
    for q in range(cell_keys.shape[0]):
        key = cell_keys[q]
        s = _find(keys_tab, bits, key)
        if keys_tab[s] == EMPTY:
            added += 1
            keys_tab[s] = key
            next_in_cell[first_point + q] = -1
        else:
            next_in_cell[first_point + q] = vals_tab[s]
        vals_tab[s] = first_point + q
    return added


@njit(cache=True)
def _gather(next_in_cell, keys_tab, vals_tab, bits, key, cand):
    """Map rows of the 27 cells around the cell ``key`` into ``cand`` (grown as needed)."""
    mask = (1 << bits) - 1
    lim = (1 << AXIS_BITS) - 1
    ci, cj, ck = key >> (2 * AXIS_BITS), (key >> AXIS_BITS) & lim, key & lim
    nc = 0
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                k = ((ci + di) << (2 * AXIS_BITS)) | ((cj + dj) << AXIS_BITS) | (ck + dk)
                s = _slot(k, bits)
                j = -1
                while keys_tab[s] != EMPTY:
                    if keys_tab[s] == k:
                        j = vals_tab[s]
                        break
                    s = (s + 1) & mask
                while j >= 0:
                    if nc == cand.shape[0]:
                        bigger = np.empty(2 * nc, np.int64)
                        bigger[:nc] = cand
                        cand = bigger
                    cand[nc] = j
                    nc += 1
                    j = next_in_cell[j]
    return cand, nc


@njit(cache=True)
def radius_rows(xyz_local, labels, next_in_cell, keys_tab, vals_tab, bits, cell_size, radius, rows, any_class=False,
                by_distance=True):
    """CSR neighbour lists (same class, or of any class with ``any_class``, within ``radius``)
    of the map points ``rows``; without ``by_distance`` a row's neighbours after the point
    itself are in the order the cells give them.

    ``xyz_local`` are the map's points relative to its origin, chained into cells of
    ``cell_size`` (>= radius). Rows are visited cell by cell, so the points of the 27 cells
    around a cell are gathered once for all its rows. Returns ``indptr`` (R + 1,), ``indices``
    (nnz,) int64 map rows and ``distances`` (nnz,) float32, each row starting with the point
    itself, then by ascending distance.
    """
    nrows = rows.shape[0]
    r2 = radius * radius
    cell = np.empty(nrows, np.int64)
    for q in range(nrows):
        i = rows[q]
        cell[q] = ((np.int64(np.floor(xyz_local[i, 0] / cell_size)) + AXIS_BIAS) << (2 * AXIS_BITS)) | (
            (np.int64(np.floor(xyz_local[i, 1] / cell_size)) + AXIS_BIAS) << AXIS_BITS) | (
            np.int64(np.floor(xyz_local[i, 2] / cell_size)) + AXIS_BIAS)
    order = np.argsort(cell)
    starts = np.empty(nrows, np.int64)
    counts = np.empty(nrows, np.int64)
    buf_i = np.empty(max(64 * nrows, 1024), np.int64)
    buf_d = np.empty(buf_i.shape[0], np.float64)
    cand = np.empty(1024, np.int64)
    cx = np.empty(1024, np.float64)
    cy = np.empty(1024, np.float64)
    cz = np.empty(1024, np.float64)
    cl = np.empty(1024, np.int32)
    used = 0
    g = 0
    while g < nrows:
        h = g
        while h < nrows and cell[order[h]] == cell[order[g]]:
            h += 1
        cand, nc = _gather(next_in_cell, keys_tab, vals_tab, bits, cell[order[g]], cand)
        if nc > cx.shape[0]:
            cx = np.empty(cand.shape[0], np.float64)
            cy = np.empty(cand.shape[0], np.float64)
            cz = np.empty(cand.shape[0], np.float64)
            cl = np.empty(cand.shape[0], np.int32)
        for c in range(nc):  # the group's candidates side by side: its rows scan them in order
            j = cand[c]
            cx[c] = xyz_local[j, 0]
            cy[c] = xyz_local[j, 1]
            cz[c] = xyz_local[j, 2]
            cl[c] = labels[j]
        for t in range(g, h):
            q = order[t]
            row = rows[q]
            if used + nc + 1 > buf_i.shape[0]:
                cap = 2 * (used + nc + 1)
                bi = np.empty(cap, np.int64)
                bd = np.empty(cap, np.float64)
                bi[:used] = buf_i[:used]
                bd[:used] = buf_d[:used]
                buf_i, buf_d = bi, bd
            start = used
            buf_i[used] = row
            buf_d[used] = 0.0
            used += 1
            lab = labels[row]
            px, py, pz = xyz_local[row, 0], xyz_local[row, 1], xyz_local[row, 2]
            for c in range(nc):
                if any_class or cl[c] == lab:
                    dx = cx[c] - px
                    dy = cy[c] - py
                    dz = cz[c] - pz
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 <= r2 and cand[c] != row:
                        buf_i[used] = cand[c]
                        buf_d[used] = np.sqrt(d2)
                        used += 1
            if by_distance and used - start > 2:
                o = np.argsort(buf_d[start + 1:used], kind="mergesort")
                buf_i[start + 1:used] = buf_i[start + 1:used][o]
                buf_d[start + 1:used] = buf_d[start + 1:used][o]
            starts[q] = start
            counts[q] = used - start
        g = h
    indptr = np.zeros(nrows + 1, np.int64)
    for q in range(nrows):
        indptr[q + 1] = indptr[q] + counts[q]
    indices = np.empty(indptr[nrows], np.int64)
    dist = np.empty(indptr[nrows], np.float32)
    for q in range(nrows):
        a = indptr[q]
        for e in range(counts[q]):
            indices[a + e] = buf_i[starts[q] + e]
            dist[a + e] = buf_d[starts[q] + e]
    return indptr, indices, dist


@njit(cache=True)
def neighbourhood_class(indptr, indices, classes, own, keep_share):
    """(R,) int32: the most frequent class (>= 0) among each row's neighbours (CSR ``indptr``,
    ``indices`` map rows, the row itself included) read from ``classes``; a tie keeps ``own``
    when it is among the most frequent, else the smallest class; a row without a classed
    neighbour keeps ``own``."""
    out = own.copy()
    width = 0
    for q in range(indptr.shape[0] - 1):
        width = max(width, indptr[q + 1] - indptr[q])
    buf = np.empty(width, np.int32)
    for q in range(indptr.shape[0] - 1):
        a, b = indptr[q], indptr[q + 1]
        if b - a < 2:
            continue
        n = 0
        for e in range(a, b):
            c = classes[indices[e]]
            if c >= 0:
                buf[n] = c
                n += 1
        if n == 0:
            continue
        part = buf[:n]
        part.sort()
        best, best_n, own_n, run = part[0], 0, 0, 1
        for i in range(1, n + 1):
            if i < n and part[i] == part[i - 1]:
                run += 1
                continue
            if part[i - 1] == own[q]:
                own_n = run
            if run > best_n:
                best, best_n = part[i - 1], run
            run = 1
        # a point keeps its class while that holds keep_share of its neighbourhood or more: a
        # class border (a box on the ground) keeps both classes, an isolated error flips
        out[q] = own[q] if own_n == best_n or own_n >= keep_share * n else best
    return out


@njit(cache=True)
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def link_components(n, rows, cols, normals, min_cos):
    """Connected components of the ``n`` local points over the pairs (rows, cols) whose unit
    normals agree (``|n_r . n_c| >= min_cos``, or a NaN normal on either side).

    Returns (n,) int64 component labels numbered in order of their smallest point, and the
    number of pairs linked.
    """
    parent = np.arange(n)
    linked = 0
    for e in range(rows.shape[0]):
        r, c = rows[e], cols[e]
        cos = abs(normals[r, 0] * normals[c, 0] + normals[r, 1] * normals[c, 1] + normals[r, 2] * normals[c, 2])
        if not cos < min_cos:
            linked += 1
            a, b = _root(parent, r), _root(parent, c)
            if a != b:
                if a < b:
                    parent[b] = a
                else:
                    parent[a] = b
    label = np.full(n, -1, np.int64)
    count = 0
    for i in range(n):
        r = _root(parent, i)
        if label[r] < 0:
            label[r] = count
            count += 1
        label[i] = label[r]
    return label, linked


class VoxelTable:
    """Open-addressing hash table int64 key -> int64 value, grown by doubling (load <= 1/2).

    Examples
    --------
    >>> t = VoxelTable()
    >>> t.put(np.array([5, 7]), np.array([0, 1]))
    2
    >>> t.get(np.array([7, 9])).tolist(), len(t)
    ([1, -1], 2)
    """

    def __init__(self, bits: int = 12):
        self.bits = bits
        self.keys = np.full(1 << bits, EMPTY, np.int64)
        self.vals = np.full(1 << bits, -1, np.int64)
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def reserve(self, extra: int) -> None:
        """Make room for ``extra`` more keys (rehash into a table twice as large when needed)."""
        bits = self.bits
        while (self.size + extra) * 2 > (1 << bits):
            bits += 1
        if bits != self.bits:
            used = self.keys != EMPTY
            keys, vals = self.keys[used], self.vals[used]
            self.bits = bits
            self.keys = np.full(1 << bits, EMPTY, np.int64)
            self.vals = np.full(1 << bits, -1, np.int64)
            table_put(self.keys, self.vals, self.bits, keys, vals)

    def get(self, keys: np.ndarray) -> np.ndarray:
        out = np.empty(len(keys), np.int64)
        table_get(self.keys, self.vals, self.bits, np.ascontiguousarray(keys, dtype=np.int64), out)
        return out

    def put(self, keys: np.ndarray, vals: np.ndarray) -> int:
        self.reserve(len(keys))
        added = table_put(self.keys, self.vals, self.bits, np.ascontiguousarray(keys, dtype=np.int64),
                          np.ascontiguousarray(vals, dtype=np.int64))
        self.size += int(added)
        return int(added)

    def push_chain(self, cell_keys: np.ndarray, first_point: int, next_in_cell: np.ndarray) -> None:
        """Chain points ``first_point ..`` into their cells (``next_in_cell`` filled for them)."""
        self.reserve(len(cell_keys))
        self.size += int(chain_insert(self.keys, self.vals, self.bits, np.ascontiguousarray(cell_keys, dtype=np.int64),
                                      first_point, next_in_cell))


@njit(cache=True)
def localise(rows, slot, local_rows, n_local):
    """Local ids of map ``rows``: a row seen for the first time gets the next id (``slot``
    holds the ids given so far, -1 elsewhere; ``local_rows`` collects the rows in id order)."""
    out = np.empty(rows.shape[0], np.int64)
    for q in range(rows.shape[0]):
        j = rows[q]
        if slot[j] < 0:
            slot[j] = n_local
            local_rows[n_local] = j
            n_local += 1
        out[q] = slot[j]
    return out, n_local
