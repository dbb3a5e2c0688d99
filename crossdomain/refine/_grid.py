"""Compiled spatial hashing for neighbour search: uniform grids of cells in Z-order.

Points are shifted to a local origin, binned into cubic cells of side ``h``, and sorted by the
Morton code of their cell (a parallel radix sort), so the points of one cell are contiguous
and nearby cells lie close in memory. Cells 2x, 4x, ... wider are the same sorted points
grouped by shifted codes, so one sort serves a hierarchy of levels.

kNN (:func:`knn_kernel`): per cell, the points of its 3x3x3 block are copied into one buffer;
per point, the candidates within the *safe* radius (the distance to the block's boundary) are
kept and, when at least k, the k nearest of them picked by a counting sort on squared distance
(:func:`_select`): they are exact, nothing outside the block can be nearer. Cells whose block
holds many points are split into their 8 children (dense parts of a scan get small cells);
a point a small cell cannot certify tries its parent's block, then rings widen around the top
cell, then cells 8x, 64x, ... wider, then cKDTree (far outliers). An open-addressing hash
maps top-level codes to cells; a child's neighbours are the children of its parent's.

Why not cKDTree: on 1M surface points on 2 cores ``cKDTree`` (build + ``query(k=20,
workers=-1)``) took 6.2x as long as this grid, nanoflann (pgeof) 5.6x on shuffled and 1.3x on
spatially sorted input (``benchmarks/refine.py``, docs/refine.md).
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
def cell_codes(points, origin, h):
    """(N,) uint64 Morton code of each point's cell; ``points - origin`` are >= 0."""
    n = points.shape[0]
    out = np.empty(n, np.uint64)
    inv = 1.0 / h
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    for i in prange(n):
        out[i] = _morton(np.int64((points[i, 0] - ox) * inv), np.int64((points[i, 1] - oy) * inv),
                         np.int64((points[i, 2] - oz) * inv))
    return out


@njit(cache=True, parallel=True)
def bounds(points):
    """(lower, upper) (3,) corners of the bounding box of (N >= 1, 3) points.

    Why not ``points.min(axis=0)``: NumPy reduces a C-ordered (N, 3) array along axis 0 with
    a strided inner loop, 0.37 s for 10M points here against 0.02 s for this.
    """
    nchunk = 16
    size = (points.shape[0] + nchunk - 1) // nchunk
    lo = np.full((nchunk, 3), np.inf)
    hi = np.full((nchunk, 3), -np.inf)
    for p in prange(nchunk):
        for i in range(p * size, min(points.shape[0], (p + 1) * size)):
            for c in range(3):
                v = points[i, c]
                if v < lo[p, c]:
                    lo[p, c] = v
                if v > hi[p, c]:
                    hi[p, c] = v
    lower = np.empty(3)
    upper = np.empty(3)
    for c in range(3):
        lower[c] = lo[:, c].min()
        upper[c] = hi[:, c].max()
    return lower, upper


@njit(cache=True, parallel=True)
def cube_sample(points, origin, rotation, side, keep_fraction):
    """(N,) bool: the points of a pseudo-random ``keep_fraction`` of the cubes of side ``side``
    of a rotated lattice (cube of p: floor(rotation @ (p - origin) / side), a hash of which
    decides), so every kept point keeps all its neighbours closer than its distance to the
    faces of its cube. The rotation keeps axis-aligned floors and walls off the cube faces."""
    n = points.shape[0]
    out = np.empty(n, np.bool_)
    limit = np.uint64(min(keep_fraction, 1.0) * 1.8446744073709552e19)
    inv = 1.0 / side
    for i in prange(n):
        dx = points[i, 0] - origin[0]
        dy = points[i, 1] - origin[1]
        dz = points[i, 2] - origin[2]
        a = np.int64(np.floor((rotation[0, 0] * dx + rotation[0, 1] * dy + rotation[0, 2] * dz) * inv))
        b = np.int64(np.floor((rotation[1, 0] * dx + rotation[1, 1] * dy + rotation[1, 2] * dz) * inv))
        c = np.int64(np.floor((rotation[2, 0] * dx + rotation[2, 1] * dy + rotation[2, 2] * dz) * inv))
        key = np.uint64(a * 73856093) ^ np.uint64(b * 19349663) ^ np.uint64(c * 83492791)
        key = (key ^ (key >> np.uint64(31))) * np.uint64(0x9E3779B97F4A7C15)
        out[i] = (key ^ (key >> np.uint64(29))) < limit
    return out


@njit(cache=True)
def _slot(key, shift):
    return (key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(shift)


@njit(cache=True, parallel=True)
def _cell_starts(codes_sorted, shift):
    """(N,) bool: True where a cell of ``codes_sorted >> shift`` begins."""
    n = codes_sorted.shape[0]
    out = np.empty(n, np.bool_)
    sh = np.uint64(shift)
    for i in prange(n):
        out[i] = i == 0 or (codes_sorted[i] >> sh) != (codes_sorted[i - 1] >> sh)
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


#: Buckets of the selection in :func:`knn_kernel` (squared distances in [0, safe²]).
SELECT_BUCKETS = 64


@njit(cache=True)
def _scan_shell(ps, i, a, b, c, ring, h, keys, table, bits, start, bd, bi, nfound, k):
    """Insertion top-k over the cells of the shell at Chebyshev distance ``ring`` around cell
    (a, b, c) of side h, skipping cells farther than the current k-th distance."""
    x = ps[i, 0]
    y = ps[i, 1]
    z = ps[i, 2]
    for da in range(-ring, ring + 1):
        for db in range(-ring, ring + 1):
            edge = da == -ring or da == ring or db == -ring or db == ring
            dc = -ring
            while dc <= ring:
                ca = a + da
                cb = b + db
                cc = c + dc
                if ca >= 0 and cb >= 0 and cc >= 0 and (nfound < k or _box_d2(x, y, z, ca, cb, cc, h) < bd[k - 1]):
                    cj = _find(_morton(ca, cb, cc), keys, table, bits)
                    if cj >= 0:
                        nfound = _scan(ps, i, x, y, z, start[cj], start[cj + 1], bd, bi, nfound, k)
                dc += 1 if edge else 2 * ring
    return nfound


@njit(cache=True)
def _ring_search(ps, i, a, b, c, h, k, rs, re, nr, max_ring, keys, table, bits, start, bd, bi):
    """Insertion top-k over the 3x3x3 block (slices ``rs``/``re``), widened ring by ring until
    certified; returns (count found, still pending)."""
    x = ps[i, 0]
    y = ps[i, 1]
    z = ps[i, 2]
    bd[0] = 0.0
    bi[0] = i
    nfound = np.int64(1)
    for r in range(nr):
        nfound = _scan(ps, i, x, y, z, rs[r], re[r], bd, bi, nfound, k)
    ring = 1
    while True:
        safe = min(x - (a - ring) * h, (a + ring + 1) * h - x, y - (b - ring) * h,
                   (b + ring + 1) * h - y, z - (c - ring) * h, (c + ring + 1) * h - z)
        if nfound == k and bd[k - 1] <= safe * safe * (1.0 - 1e-12):  # cells come from a rounded x / h
            return nfound, False
        ring += 1
        if ring > max_ring:
            return nfound, True
        nfound = _scan_shell(ps, i, a, b, c, ring, h, keys, table, bits, start, bd, bi, nfound, k)


@njit(cache=True)
def _select(fd, fj, cnt, k, i, t2, fb, hist, sd, sj):
    """The k smallest of ``fd[:cnt]`` (all <= t2, point ``i`` among them) into ``sd``/``sj``,
    ascending by (distance, position), point ``i`` first.

    A branch-free counting sort on SELECT_BUCKETS buckets of d² / t2 (on a surface d² is
    uniform, so the buckets are even), then an insertion sort of the nearly sorted buckets
    up to the one that reaches k: 2-3x faster than keeping a sorted top-k list by insertion
    on 40-100 candidates (``benchmarks/refine.py`` kNN stage).
    """
    nb = SELECT_BUCKETS
    scale = nb / t2 if t2 > 0.0 else 0.0
    for u in range(nb + 1):
        hist[u] = 0
    for u in range(cnt):
        bb = min(np.int64(fd[u] * scale), nb - 1)
        fb[u] = bb
        hist[bb + 1] += 1
    for u in range(1, nb + 1):
        hist[u] += hist[u - 1]
    for u in range(cnt):
        bb = fb[u]
        p = hist[bb]
        hist[bb] = p + 1
        sd[p] = fd[u]
        sj[p] = fj[u]
    acc = cnt  # hist[b] is now the end of bucket b
    for u in range(nb):
        if hist[u] >= k:
            acc = hist[u]
            break
    if acc > 4 * k:
        # most candidates share one bucket (a dense clump in a cell the grid could not make
        # smaller): keep the k best by insertion, O(acc k) at worst, not an O(acc²) sort
        fd[0] = 0.0
        fj[0] = i
        nf = np.int64(1)
        for u in range(acc):  # slot 0 stays the point itself (so k == 1 takes nothing)
            if sj[u] != i and k > 1 and (nf < k or sd[u] < fd[k - 1]):
                nf = _insert(sd[u], sj[u], fd, fj, nf, k)
        for u in range(k):
            sd[u] = fd[u]
            sj[u] = fj[u]
        return
    for u in range(1, acc):
        dv = sd[u]
        jv = sj[u]
        v = u
        while v > 0 and (sd[v - 1] > dv or (sd[v - 1] == dv and sj[v - 1] > jv)):
            sd[v] = sd[v - 1]
            sj[v] = sj[v - 1]
            v -= 1
        sd[v] = dv
        sj[v] = jv
    u = 0  # the point itself first among coincident points (it lies in bucket 0)
    while sj[u] != i:
        u += 1
    while u > 0:
        sd[u] = sd[u - 1]
        sj[u] = sj[u - 1]
        u -= 1
    sd[0] = 0.0
    sj[0] = i


@njit(cache=True)
def _write_row(out_rank, out_dist, i, bd, bi, nfound):
    """Row i of the outputs from an insertion top-k list (-1 / inf past ``nfound``)."""
    k = out_rank.shape[1]
    for u in range(k):
        out_rank[i, u] = bi[u] if u < nfound else -1
    if out_dist.shape[0]:
        for u in range(k):
            out_dist[i, u] = np.sqrt(bd[u]) if u < nfound else np.inf


@njit(cache=True)
def _fast(x, y, z, i, cx, cy, cz, cj, m, a, b, c, h, k, fd, fj, fb, hist, sd, sj, out_rank, out_dist):
    """Point ``i`` against the gathered 3x3x3 block (``cx..cj[:m]``) of its cell (a, b, c) of
    side h: True and the result written when k candidates lie within the safe radius."""
    safe = min(x - (a - 1) * h, (a + 2) * h - x, y - (b - 1) * h, (b + 2) * h - y, z - (c - 1) * h, (c + 2) * h - z)
    t2 = safe * safe * (1.0 - 1e-12)  # cells are assigned by a rounded x / h
    cnt = np.int64(0)
    for j in range(m):  # branch-free compaction of the candidates within the safe radius
        dx = cx[j] - x
        dy = cy[j] - y
        dz = cz[j] - z
        d = dx * dx + dy * dy + dz * dz
        fd[cnt] = d
        fj[cnt] = cj[j]
        cnt += d <= t2
    if cnt < k:
        return False
    _select(fd, fj, cnt, k, i, t2, fb, hist, sd, sj)
    for u in range(k):
        out_rank[i, u] = sj[u]
    if out_dist.shape[0]:  # (0, k): the caller needs no distances
        for u in range(k):
            out_dist[i, u] = np.sqrt(sd[u])
    return True


@njit(cache=True, parallel=True)
def child_table(parent_keys_start, child_keys):
    """(C_parent * 8,) int32: the child cell in each octant (``child key & 7``) of every parent
    cell, -1 where empty; ``parent_keys_start`` (C_parent + 1,) first child of each parent."""
    npar = parent_keys_start.shape[0] - 1
    out = np.full(npar * 8, -1, np.int32)
    for p in prange(npar):
        for c in range(parent_keys_start[p], parent_keys_start[p + 1]):
            out[p * 8 + np.int64(child_keys[c] & np.uint64(7))] = c
    return out


@njit(cache=True, parallel=True)
def knn_kernel(ps, h0, start_all, so, child_all, co, keys_top, table_top, bits_top, k, max_ring, descend,
               out_rank, out_dist, pending):
    """k nearest neighbours of every Z-sorted point, as sorted positions, ascending, itself first.

    The cells form ``L`` levels of side ``h0 * 2**l`` (level l groups level l - 1 by 2x2x2),
    all contiguous ranges of the same Z-sorted points ``ps`` (N, 3): level l's cell starts are
    ``start_all[so[l]:so[l + 1]]`` and, for l >= 1, ``child_all[co[l]:co[l + 1]]`` its
    children by octant (:func:`child_table`). Only the top level is hashed (``keys_top``,
    ``table_top``); a child's 27 neighbours are children of its parent's 27 neighbours.
    Top cells are split into their children while their 3x3x3 block holds more than
    ``descend * k`` points (dense parts of a cloud get small cells, sparse ones large cells).
    The block's points are copied into one contiguous buffer; per point, the distances to all
    of them are taken and those within the *safe* radius (the distance to the block's
    boundary, beyond which an unscanned point could lie) kept. If k are kept they are the
    exact answer and :func:`_select` picks them; otherwise the parent's block is tried, and at
    the top level the ring search widens (an ``out_dist`` of shape (0, k): no distances written).
    Row t of ``out_rank`` / ``out_dist`` gets point t's
    neighbours; ``pending[t]`` is set where ``max_ring`` rings did not certify the result.
    """
    nlev = so.shape[0] - 1
    top = nlev - 1
    start_top = start_all[so[top]:so[top + 1]]
    ncell_top = start_top.shape[0] - 1
    block = 64
    nblock = (ncell_top + block - 1) // block
    inv0 = 1.0 / h0
    for bk in prange(nblock):
        nbr = np.empty((nlev, 27), np.int64)  # neighbour cell ids of the node open at each level
        rs = np.empty((nlev, 27), np.int64)
        re = np.empty((nlev, 27), np.int64)
        nr = np.zeros(nlev, np.int64)
        mm = np.zeros(nlev, np.int64)
        la = np.zeros(nlev, np.int64)
        lb = np.zeros(nlev, np.int64)
        lc = np.zeros(nlev, np.int64)
        bd = np.empty(k, np.float64)
        bi = np.empty(k, np.int64)
        hist = np.empty(SELECT_BUCKETS + 1, np.int64)
        stack_l = np.empty(8 * nlev + 1, np.int64)
        stack_c = np.empty(8 * nlev + 1, np.int64)
        stack_o = np.empty(8 * nlev + 1, np.int64)
        cap = 256
        cx = np.empty((nlev, cap))
        cy = np.empty((nlev, cap))
        cz = np.empty((nlev, cap))
        cj = np.empty((nlev, cap), np.int64)
        fd = np.empty(cap)
        fj = np.empty(cap, np.int64)
        fb = np.empty(cap, np.int64)
        sd = np.empty(cap)
        sj = np.empty(cap, np.int64)
        for ct in range(bk * block, min(ncell_top, (bk + 1) * block)):
            stack_l[0] = top
            stack_c[0] = ct
            stack_o[0] = 0
            sp = 1
            while sp > 0:
                sp -= 1
                lv = stack_l[sp]
                ci = stack_c[sp]
                start = start_all[so[lv]:so[lv + 1]]
                s0 = start[ci]
                e0 = start[ci + 1]
                a = np.int64(ps[s0, 0] * inv0) >> lv
                b = np.int64(ps[s0, 1] * inv0) >> lv
                c = np.int64(ps[s0, 2] * inv0) >> lv
                la[lv] = a
                lb[lv] = b
                lc[lv] = c
                if lv == top:
                    q = 0
                    for dx in range(-1, 2):
                        for dy in range(-1, 2):
                            for dz in range(-1, 2):
                                nbr[lv, q] = _find(_morton(a + dx, b + dy, c + dz), keys_top, table_top, bits_top) \
                                    if a + dx >= 0 and b + dy >= 0 and c + dz >= 0 else -1
                                q += 1
                else:
                    oc = stack_o[sp]
                    ox = oc & 1
                    oy = (oc >> 1) & 1
                    oz = (oc >> 2) & 1
                    kids = child_all[co[lv + 1]:co[lv + 2]]
                    q = 0
                    for dx in range(-1, 2):
                        tx = ox + dx
                        for dy in range(-1, 2):
                            ty = oy + dy
                            for dz in range(-1, 2):
                                tz = oz + dz
                                p = nbr[lv + 1, ((tx >> 1) + 1) * 9 + ((ty >> 1) + 1) * 3 + (tz >> 1) + 1]
                                nbr[lv, q] = kids[p * 8 + (tx & 1) + 2 * (ty & 1) + 4 * (tz & 1)] if p >= 0 else -1
                                q += 1
                n_r = 0
                m = 0
                for q in range(27):
                    cn = nbr[lv, q]
                    if cn >= 0:
                        rs[lv, n_r] = start[cn]
                        re[lv, n_r] = start[cn + 1]
                        m += start[cn + 1] - start[cn]
                        n_r += 1
                nr[lv] = n_r
                mm[lv] = m
                if m > cap:
                    new = max(2 * m, 2 * cap)
                    cx2 = np.empty((nlev, new))
                    cy2 = np.empty((nlev, new))
                    cz2 = np.empty((nlev, new))
                    cj2 = np.empty((nlev, new), np.int64)
                    for u in range(nlev):
                        if u != lv:
                            for q in range(min(mm[u], cap)):
                                cx2[u, q] = cx[u, q]
                                cy2[u, q] = cy[u, q]
                                cz2[u, q] = cz[u, q]
                                cj2[u, q] = cj[u, q]
                    cx, cy, cz, cj = cx2, cy2, cz2, cj2
                    cap = new
                    fd = np.empty(cap)
                    fj = np.empty(cap, np.int64)
                    fb = np.empty(cap, np.int64)
                    sd = np.empty(cap)
                    sj = np.empty(cap, np.int64)
                q = 0
                for r in range(n_r):
                    for j in range(rs[lv, r], re[lv, r]):
                        cx[lv, q] = ps[j, 0]
                        cy[lv, q] = ps[j, 1]
                        cz[lv, q] = ps[j, 2]
                        cj[lv, q] = j
                        q += 1
                if lv > 0 and m > descend * k:
                    kids = child_all[co[lv]:co[lv + 1]]
                    for o in range(7, -1, -1):  # first child on top of the stack
                        cc = kids[ci * 8 + o]
                        if cc >= 0:
                            stack_l[sp] = lv - 1
                            stack_c[sp] = cc
                            stack_o[sp] = o
                            sp += 1
                    continue
                for i in range(s0, e0):
                    x = ps[i, 0]
                    y = ps[i, 1]
                    z = ps[i, 2]
                    done = False
                    u = lv
                    while not done and u <= top:
                        done = _fast(x, y, z, i, cx[u], cy[u], cz[u], cj[u], mm[u], la[u], lb[u], lc[u],
                                     h0 * (1 << u), k, fd, fj, fb, hist, sd, sj, out_rank, out_dist)
                        u += 1
                    if done:
                        pending[i] = False
                        continue
                    nfound, still = _ring_search(ps, i, la[top], lb[top], lc[top], h0 * (1 << top), k, rs[top],
                                                 re[top], nr[top], max_ring, keys_top, table_top, bits_top,
                                                 start_top, bd, bi)
                    pending[i] = still
                    _write_row(out_rank, out_dist, i, bd, bi, nfound)


@njit(cache=True, parallel=True)
def knn_points_kernel(ps, queries, start, keys, table, bits, inv_h, h, shift, k, max_ring, out_rank, out_dist,
                      pending):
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
        nfound = np.int64(1)
        pending[qi] = True
        for ring in range(max_ring + 1):
            nfound = _scan_shell(ps, i, a, b, c, ring, side, keys, table, bits, start, bd, bi, nfound, k)
            safe = min(x - (a - ring) * side, (a + ring + 1) * side - x, y - (b - ring) * side,
                       (b + ring + 1) * side - y, z - (c - ring) * side, (c + ring + 1) * side - z)
            if nfound == k and bd[k - 1] <= safe * safe * (1.0 - 1e-12):
                pending[qi] = False
                break
        _write_row(out_rank, out_dist, i, bd, bi, nfound)


@njit(cache=True, parallel=True)
def radix_argsort(keys):
    """(order, keys[order]) of (N,) uint64 keys: a stable LSD radix sort, 11 bits a pass.

    Why not ``np.argsort``: 10M cell codes took 1.1 s (quicksort) / 1.6 s (stable) there and
    0.3 s here on 2 cores (``benchmarks/refine.py`` grid stage); passes cover only the bits
    the largest key uses.
    """
    n = keys.shape[0]
    order = np.arange(n)
    if n == 0:
        return order, keys.copy()
    top = keys.max()
    nbits = 0
    while nbits < 64 and (top >> np.uint64(nbits)) > np.uint64(0):
        nbits += 1
    radix = 11
    nbucket = 1 << radix
    mask = np.uint64(nbucket - 1)
    nchunk = 16  # chunks scattered in parallel, in order (stable)
    chunk = (n + nchunk - 1) // nchunk
    counts = np.zeros((nchunk, nbucket), np.int64)
    src_k = keys.copy()
    dst_k = np.empty_like(keys)
    src_i = order
    dst_i = np.empty(n, np.int64)
    shift = 0
    while shift < nbits:
        sh = np.uint64(shift)
        for p in prange(nchunk):
            for d in range(nbucket):
                counts[p, d] = 0
            for t in range(p * chunk, min(n, (p + 1) * chunk)):
                counts[p, (src_k[t] >> sh) & mask] += 1
        total = 0
        for d in range(nbucket):
            for p in range(nchunk):
                c = counts[p, d]
                counts[p, d] = total
                total += c
        for p in prange(nchunk):
            for t in range(p * chunk, min(n, (p + 1) * chunk)):
                d = (src_k[t] >> sh) & mask
                pos = counts[p, d]
                counts[p, d] = pos + 1
                dst_k[pos] = src_k[t]
                dst_i[pos] = src_i[t]
        src_k, dst_k = dst_k, src_k
        src_i, dst_i = dst_i, src_i
        shift += radix
    return src_i, src_k


@njit(cache=True, parallel=True)
def take_local(points, order, origin):
    """``points[order] - origin`` of (N, 3) points (a parallel gather; NumPy's is serial)."""
    out = np.empty((order.shape[0], 3), np.float64)
    for t in prange(order.shape[0]):
        i = order[t]
        for c in range(3):
            out[t, c] = points[i, c] - origin[c]
    return out


@njit(cache=True, parallel=True)
def scatter(src, order, dst):
    """``dst[order[t]] = src[t]`` for 1-D arrays, in parallel.

    Kernels write in spatial order and the results go to the caller's rows array by array:
    at 10M points this took 2.7 s for compute_features' outputs against 3.2 s for writing
    the caller's rows from the kernel directly (thirteen scattered streams at once).
    """
    for t in prange(order.shape[0]):
        dst[order[t]] = src[t]


@njit(cache=True, parallel=True)
def scatter_rows(src, order, dst):
    """:func:`scatter` of the rows of 2-D arrays (element loops: a row slice per point is slower)."""
    for t in prange(order.shape[0]):
        i = order[t]
        for c in range(src.shape[1]):
            dst[i, c] = src[t, c]


@njit(cache=True, parallel=True)
def unsort_rows(ranks, dist, order, out_idx, out_dist):
    """Caller-order rows of a sorted kNN graph: row ``order[t]`` gets ``order[ranks[t]]``."""
    for t in prange(order.shape[0]):
        row = order[t]
        for q in range(ranks.shape[1]):
            j = ranks[t, q]
            out_idx[row, q] = order[j] if j >= 0 else -1
            out_dist[row, q] = dist[t, q]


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
