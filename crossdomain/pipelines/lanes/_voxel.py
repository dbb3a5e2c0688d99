"""Compiled voxel max-intensity grid: a parallel bucket partition, then one small hash per bucket.

The way for clouds with many voxels (few points each); clouds with few voxels take one table
per thread instead (:mod:`crossdomain.pipelines.lanes._voxel_few`, chosen from a sample in
``stages.voxel_max_intensity``).

A voxel's key packs its cell indices ``(a, b, c) = floor((p - origin) / size)`` into one uint64,
``a << (by + bz) | b << bz | c`` with as many bits per axis as the cloud's extent needs, so keys
sort as the cells do lexicographically (the order of ``np.unique`` on the keys). Steps, each
parallel over chunks or buckets:

1. :func:`key_histogram`: the key of every point and a histogram of its top ``hist_bits`` bits
   per chunk of points; consecutive histogram bins are grouped into buckets of about
   ``bucket_points`` points (:func:`bucket_table`), so a bucket holds one range of keys.
2. :func:`scatter_rows`: each point's row (x, y, z relative to the origin, intensity) goes to its bucket,
   chunks in order, so a bucket's points keep the input order (a stable partition).
3. :func:`bucket_voxels`: per bucket, an open-addressing hash table of the keys (sized to the
   bucket, so it stays in the core's cache) sums each voxel's coordinates and keeps its max
   intensity; the voxels are ranked by key within the bucket (LSD radix; the buckets are key
   ranges, so the ranks with each bucket's offset are the global sorted order) and replace the
   bucket's rows.
4. :func:`gather_voxels`: the voxels to their global rows, and each point's voxel (the ranks
   read back chunk by chunk in scatter order, so no random writes).

Every sum runs over a voxel's points in input order, as ``np.bincount`` does, so the centroids
equal the NumPy reference (pack + ``np.unique`` + ``np.maximum.at`` + ``np.bincount``) bit for
bit, as do keys, counts, intensities and the point-to-voxel map (``tests/.../test_lanes_kernels``,
``benchmarks/lanes.py``). Why not one global hash table: with a million voxels it outgrows the
caches and every point is a cache miss (the kernel this replaced: 2.4 s on the benchmark's 10M
road, 6.6 s on 10M points in 9M voxels, 2 shared cores); why not a radix sort of the keys and a
gather of the points: the gather is the same miss. Memory: a 32-byte row, three 4-byte words
and the 8-byte voxel index per point (about 0.5 GB at 10M points), besides the output.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
#: Columns of a bucket row: coordinates relative to the origin and intensity (the key is
#: recomputed from them: cheaper than moving it through memory).
_X, _Y, _Z, _V = range(4)


@njit(cache=True, inline="always")
def _key(xyz, i, ox, oy, oz, size, sy, sz):
    a = np.uint64(np.floor((xyz[i, 0] - ox) / size))
    b = np.uint64(np.floor((xyz[i, 1] - oy) / size))
    c = np.uint64(np.floor((xyz[i, 2] - oz) / size))
    return (a << sy) | (b << sz) | c


@njit(cache=True)
def _histogram_chunk(xyz, i0, i1, ox, oy, oz, size, sy, sz, sh, counts):
    for i in range(i0, i1):
        counts[_key(xyz, i, ox, oy, oz, size, sy, sz) >> sh] += 1


@njit(cache=True, parallel=True)
def key_histogram(xyz, origin, size, by, bz, hist_shift, nbins, nchunk):
    """(nchunk, nbins) int64 counts of ``key >> hist_shift`` per chunk of the points."""
    n = xyz.shape[0]
    chunk = (n + nchunk - 1) // nchunk
    counts = np.zeros((nchunk, nbins), np.int64)
    for p in prange(nchunk):
        _histogram_chunk(xyz, p * chunk, min(n, (p + 1) * chunk), origin[0], origin[1], origin[2], size,
                         np.uint64(by + bz), np.uint64(bz), np.uint64(hist_shift), counts[p])
    return counts


@njit(cache=True)
def bucket_table(counts, bucket_points):
    """Group consecutive bins into buckets of about ``bucket_points`` points.

    Returns (nbins,) int32 bucket of each bin, (B + 1,) int64 bucket starts in the row array,
    and (nchunk, B) int64 first row of each chunk's points in each bucket.
    """
    nchunk, nbins = counts.shape
    total = counts.sum(axis=0)
    bucket_of_bin = np.empty(nbins, np.int32)
    nb = 0
    acc = 0
    for k in range(nbins):
        if acc > 0 and acc + total[k] > bucket_points:
            nb += 1
            acc = 0
        bucket_of_bin[k] = nb
        acc += total[k]
    nb += 1
    per = np.zeros((nchunk, nb), np.int64)
    for p in range(nchunk):
        for k in range(nbins):
            per[p, bucket_of_bin[k]] += counts[p, k]
    starts = np.zeros(nb + 1, np.int64)
    offsets = np.empty((nchunk, nb), np.int64)
    pos = 0
    for b in range(nb):
        starts[b] = pos
        for p in range(nchunk):
            offsets[p, b] = pos
            pos += per[p, b]
    starts[nb] = pos
    return bucket_of_bin, starts, offsets


@njit(cache=True)
def _scatter_chunk(xyz, intensity, i0, i1, ox, oy, oz, size, sy, sz, sh, bucket_of_bin, pos, rows,
                   bucket_of_point):
    for i in range(i0, i1):
        x = xyz[i, 0] - ox
        y = xyz[i, 1] - oy
        z = xyz[i, 2] - oz
        key = (np.uint64(np.floor(x / size)) << sy) | (np.uint64(np.floor(y / size)) << sz) | \
            np.uint64(np.floor(z / size))
        b = bucket_of_bin[key >> sh]
        bucket_of_point[i] = b
        t = pos[b]
        pos[b] = t + 1
        rows[t, _X] = x
        rows[t, _Y] = y
        rows[t, _Z] = z
        rows[t, _V] = intensity[i]


@njit(cache=True, parallel=True)
def scatter_rows(xyz, intensity, origin, size, by, bz, hist_shift, bucket_of_bin, offsets, rows, bucket_of_point):
    """Each point's row to its bucket, chunks in order; ``bucket_of_point`` gets its bucket."""
    n = xyz.shape[0]
    nchunk = offsets.shape[0]
    chunk = (n + nchunk - 1) // nchunk
    for p in prange(nchunk):
        _scatter_chunk(xyz, intensity, p * chunk, min(n, (p + 1) * chunk), origin[0], origin[1], origin[2], size,
                       np.uint64(by + bz), np.uint64(bz), np.uint64(hist_shift), bucket_of_bin, offsets[p].copy(),
                       rows, bucket_of_point)


@njit(cache=True, inline="always")
def _slot(table, key, bits):
    """Slot of ``key`` in an open-addressing (2^bits, 2) table of (key, id) rows, or the empty
    slot where it goes (Fibonacci hashing, linear probing)."""
    mask = (1 << bits) - 1
    h = np.int64((key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(64 - bits))
    while True:
        k = table[h, 0]
        if k == key or k == _EMPTY:
            return h
        h = (h + 1) & mask


@njit(cache=True)
def _hash_run(rows, size, sy, sz, t, end, table, bits, ukey, acc, cnt, u, rank):
    """Rows ``t:end`` into the table until it is half full; returns (next row, voxels)."""
    ucap = ukey.shape[0]
    while t < end:
        key = (np.uint64(np.floor(rows[t, _X] / size)) << sy) | (np.uint64(np.floor(rows[t, _Y] / size)) << sz) | \
            np.uint64(np.floor(rows[t, _Z] / size))
        h = _slot(table, key, bits)
        if table[h, 0] == key:
            v = np.int64(table[h, 1])
            acc[v, 0] += rows[t, _X]
            acc[v, 1] += rows[t, _Y]
            acc[v, 2] += rows[t, _Z]
            top = acc[v, 3]  # a tie takes the later value, as np.maximum does (-0.0 then 0.0 gives 0.0)
            acc[v, 3] = top if top > rows[t, _V] else rows[t, _V]
            cnt[v] += 1
        else:
            if u == ucap:
                return t, u
            v = u
            u += 1
            table[h, 0] = key
            table[h, 1] = v
            ukey[v] = key
            acc[v, 0] = rows[t, _X]
            acc[v, 1] = rows[t, _Y]
            acc[v, 2] = rows[t, _Z]
            acc[v, 3] = rows[t, _V]
            cnt[v] = 1
        rank[t] = v
        t += 1
    return t, u


@njit(cache=True)
def _grown(ukey, acc, cnt, u, bits):
    """Voxel rows and a table of twice the capacity (``bits`` the new table's bits)."""
    ucap = 1 << (bits - 1)
    ukey2 = np.empty(ucap, np.uint64)
    acc2 = np.empty((ucap, 4), np.float64)
    cnt2 = np.empty(ucap, np.int64)
    table = np.full((1 << bits, 2), _EMPTY, np.uint64)
    for w in range(u):
        ukey2[w] = ukey[w]
        acc2[w] = acc[w]
        cnt2[w] = cnt[w]
        g = _slot(table, ukey[w], bits)
        table[g, 0] = ukey[w]
        table[g, 1] = w
    return ukey2, acc2, cnt2, table


@njit(cache=True)
def _bucket(rows, size, sy, sz, s, m, expect, rank, counts):
    """The voxels of rows ``s:s + m`` (see :func:`bucket_voxels`); returns their number."""
    bits = 4  # the table starts at twice the voxels expected (or the bucket's points) and doubles when half full
    while (1 << bits) < 2 * min(m, expect):
        bits += 1
    ucap = 1 << (bits - 1)
    table = np.full((1 << bits, 2), _EMPTY, np.uint64)
    ukey = np.empty(ucap, np.uint64)
    acc = np.empty((ucap, 4), np.float64)
    cnt = np.empty(ucap, np.int64)
    t, u = _hash_run(rows, size, sy, sz, s, s + m, table, bits, ukey, acc, cnt, 0, rank)
    while t < s + m:
        bits += 1
        ukey, acc, cnt, table = _grown(ukey, acc, cnt, u, bits)
        t, u = _hash_run(rows, size, sy, sz, t, s + m, table, bits, ukey, acc, cnt, u, rank)
    order = _key_order(ukey, u)
    rank_of = np.empty(u, np.int32)
    for r in range(u):
        v = order[r]
        rank_of[v] = r
        rows[s + r, _X] = acc[v, 0]  # the bucket's rows are read: they take its voxels
        rows[s + r, _Y] = acc[v, 1]
        rows[s + r, _Z] = acc[v, 2]
        rows[s + r, _V] = acc[v, 3]
        counts[s + r] = cnt[v]
    for t in range(s, s + m):
        rank[t] = rank_of[rank[t]]
    return u


@njit(cache=True)
def _key_order(ukey, u):
    """(u,) int64 ids of ``ukey[:u]`` (distinct) in increasing key order: LSD radix, 8 bits a pass."""
    lo = ukey[0]
    hi = ukey[0]
    for w in range(1, u):
        if ukey[w] < lo:
            lo = ukey[w]
        if ukey[w] > hi:
            hi = ukey[w]
    src_k = np.empty(u, np.uint64)
    src_i = np.empty(u, np.int64)
    for w in range(u):
        src_k[w] = ukey[w] - lo
        src_i[w] = w
    dst_k = np.empty(u, np.uint64)
    dst_i = np.empty(u, np.int64)
    count = np.empty(256, np.int64)
    span = hi - lo
    shift = np.uint64(0)
    while shift < np.uint64(64) and (span >> shift) > np.uint64(0):
        count[:] = 0
        for w in range(u):
            count[(src_k[w] >> shift) & np.uint64(255)] += 1
        total = 0
        for d in range(256):
            c = count[d]
            count[d] = total
            total += c
        for w in range(u):
            d = (src_k[w] >> shift) & np.uint64(255)
            t = count[d]
            count[d] = t + 1
            dst_k[t] = src_k[w]
            dst_i[t] = src_i[w]
        src_k, dst_k = dst_k, src_k
        src_i, dst_i = dst_i, src_i
        shift += np.uint64(8)
    return src_i


@njit(cache=True, parallel=True)
def bucket_voxels(starts, rows, size, by, bz, rank, counts, expect):
    """Per bucket: its voxels, ranked by key; returns (B,) int64 voxel counts.

    The voxels of the bucket starting at row ``s`` replace its rows: ``rows[s + r]`` gets the
    sums of voxel r's coordinates (relative to the origin) and its max intensity, ``counts[s +
    r]`` its points, for rank
    ``r``; ``rank[t]`` gets the rank of row t's voxel. ``expect`` voxels per bucket size the
    first hash table (it doubles as needed).
    """
    nb = starts.shape[0] - 1
    nvox = np.zeros(nb, np.int64)
    for b in prange(nb):
        m = starts[b + 1] - starts[b]
        if m > 0:
            nvox[b] = _bucket(rows, size, np.uint64(by + bz), np.uint64(bz), starts[b], m, expect, rank, counts)
    return nvox


@njit(cache=True)
def _points_voxels(bucket_of_point, i0, i1, pos, first, rank, voxel_of_point):
    for i in range(i0, i1):
        b = bucket_of_point[i]
        t = pos[b]
        pos[b] = t + 1
        voxel_of_point[i] = first[b] + rank[t]


@njit(cache=True, parallel=True)
def gather_voxels(starts, nvox, rows, counts, origin, bucket_of_point, offsets, rank,
                  out_centroids, out_max, out_counts, voxel_of_point):
    """The voxels of every bucket to their global rows (buckets in key order), and each point's voxel.

    ``offsets`` are the scatter's first rows per chunk and bucket: reading the ranks back chunk
    by chunk, bucket by bucket, in the order they were scattered gives each point's rank
    sequentially (no random writes).
    """
    nb = starts.shape[0] - 1
    first = np.zeros(nb, np.int64)
    for b in range(1, nb):
        first[b] = first[b - 1] + nvox[b - 1]
    for b in prange(nb):
        s = starts[b]
        f = first[b]
        for r in range(nvox[b]):
            c = counts[s + r]
            out_centroids[f + r, 0] = rows[s + r, _X] / c + origin[0]
            out_centroids[f + r, 1] = rows[s + r, _Y] / c + origin[1]
            out_centroids[f + r, 2] = rows[s + r, _Z] / c + origin[2]
            out_max[f + r] = rows[s + r, _V]
            out_counts[f + r] = c
    n = bucket_of_point.shape[0]
    nchunk = offsets.shape[0]
    chunk = (n + nchunk - 1) // nchunk
    for p in prange(nchunk):
        _points_voxels(bucket_of_point, p * chunk, min(n, (p + 1) * chunk), offsets[p].copy(), first, rank,
                       voxel_of_point)
