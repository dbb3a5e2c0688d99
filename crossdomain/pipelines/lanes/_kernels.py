"""Compiled kernels of the lane pipeline: voxel max-intensity hashing and RANSAC plane scoring.

Voxel grid (:func:`voxel_max_kernel`): one pass over the points with an open-addressing hash
table of voxel keys (21 bits per axis) that doubles when half full. The table starts small, so a
clustered cloud (few voxels) stays in cache; a slot holds the key and the voxel's id, and the
per-voxel sums (x, y, z, count, max intensity) sit in one row, so a point costs two cache lines.
Past ``max_voxels`` the table no longer fits the caches and the kernel gives up: the caller
then radix-sorts the voxel keys (``crossdomain.refine._grid.radix_argsort``, parallel) and
reduces each run of equal keys (:func:`sorted_voxel_reduce`). The issue's measurements on these
2 cores: Open3D's ``voxel_down_sample`` 0.33 s on 10M clustered points but 27 s when 9M voxels
are occupied; NumPy pack + unique + bincount 1.8-2.2 s on both (``benchmarks/lanes.py``).

RANSAC (:func:`ransac_plane_kernel`): the hypotheses (planes through three random points) are
scored in parallel on a fixed random subset of the points (``score_points``), not on all of
them: with 20,000 points the inlier fraction of a hypothesis is known to +-0.4 %, which is all
the choice of the best one needs; the winner is then refit on all its inliers by least squares
(the caller). Open3D's ``segment_plane`` scores each hypothesis on every point (2.4 s per 1M
points for 1000 iterations, as the issue measured). :func:`tile_ransac_kernel` runs one RANSAC
per road tile, tiles in parallel, each stopping at its confidence.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Bits per axis of a voxel key: at 0.1 m voxels a cloud may span 209 km.
KEY_BITS = 21
_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True)
def _hash(key, shift):
    return np.int64((key * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(shift))


@njit(cache=True)
def _rehash(keys, nv, bits):
    cap = 1 << bits
    table_key = np.full(cap, _EMPTY, np.uint64)
    table_id = np.empty(cap, np.int64)
    mask = cap - 1
    shift = 64 - bits
    for v in range(nv):
        h = _hash(keys[v], shift)
        while table_key[h] != _EMPTY:
            h = (h + 1) & mask
        table_key[h] = keys[v]
        table_id[h] = v
    return table_key, table_id


@njit(cache=True)
def voxel_max_kernel(xyz, intensity, origin, inv_size, voxel_of_point, max_voxels):
    """Centroid sums and max intensity per occupied voxel of (N, 3) points.

    Returns ``(acc, nv)``: ``acc[:nv]`` rows are (sum x, sum y, sum z, count, max intensity)
    of the voxels in order of first appearance, coordinates relative to ``origin``;
    ``voxel_of_point[i]`` gets the voxel of point i. Gives up (``nv = -1``) at ``max_voxels``
    voxels, where the table outgrows the caches and :func:`sorted_voxel_reduce` is faster.
    """
    n = xyz.shape[0]
    bits = 12
    cap = 1 << bits
    table_key = np.full(cap, _EMPTY, np.uint64)
    table_id = np.empty(cap, np.int64)
    vcap = cap // 2
    keys = np.empty(vcap, np.uint64)
    acc = np.empty((vcap, 5), np.float64)
    nv = 0
    mask = cap - 1
    shift = 64 - bits
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    for i in range(n):
        x = xyz[i, 0] - ox
        y = xyz[i, 1] - oy
        z = xyz[i, 2] - oz
        key = (np.uint64(np.int64(x * inv_size)) << np.uint64(2 * KEY_BITS)) | \
            (np.uint64(np.int64(y * inv_size)) << np.uint64(KEY_BITS)) | np.uint64(np.int64(z * inv_size))
        h = _hash(key, shift)
        while True:
            k = table_key[h]
            if k == key:
                v = table_id[h]
                break
            if k == _EMPTY:
                v = nv
                if nv == max_voxels:
                    return acc, -1
                if nv == vcap:  # half full: double the table and the voxel rows
                    vcap *= 2
                    bits += 1
                    cap = 1 << bits
                    mask = cap - 1
                    shift = 64 - bits
                    keys2 = np.empty(vcap, np.uint64)
                    keys2[:nv] = keys[:nv]
                    keys = keys2
                    acc2 = np.empty((vcap, 5), np.float64)
                    acc2[:nv] = acc[:nv]
                    acc = acc2
                    table_key, table_id = _rehash(keys, nv, bits)
                    h = _hash(key, shift)
                    while table_key[h] != _EMPTY:
                        h = (h + 1) & mask
                table_key[h] = key
                table_id[h] = v
                keys[v] = key
                acc[v, 0] = 0.0
                acc[v, 1] = 0.0
                acc[v, 2] = 0.0
                acc[v, 3] = 0.0
                acc[v, 4] = -np.inf
                nv += 1
                break
            h = (h + 1) & mask
        voxel_of_point[i] = v
        acc[v, 0] += x
        acc[v, 1] += y
        acc[v, 2] += z
        acc[v, 3] += 1.0
        if intensity[i] > acc[v, 4]:
            acc[v, 4] = intensity[i]
    return acc, nv


@njit(cache=True, inline="always")
def _plane_through(points, a, b, c, min_normal_z):
    """Unit plane (n_x, n_y, n_z, d), ``n . p + d = 0`` and ``n_z >= 0``, through rows a, b, c;
    ok is False for collinear points or a normal steeper than ``min_normal_z``."""
    ux = points[b, 0] - points[a, 0]
    uy = points[b, 1] - points[a, 1]
    uz = points[b, 2] - points[a, 2]
    vx = points[c, 0] - points[a, 0]
    vy = points[c, 1] - points[a, 1]
    vz = points[c, 2] - points[a, 2]
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-12:
        return False, 0.0, 0.0, 0.0, 0.0
    if nz < 0:
        norm = -norm
    nx /= norm
    ny /= norm
    nz /= norm
    if nz < min_normal_z:
        return False, 0.0, 0.0, 0.0, 0.0
    return True, nx, ny, nz, -(nx * points[a, 0] + ny * points[a, 1] + nz * points[a, 2])


@njit(cache=True, parallel=True)
def ransac_plane_kernel(points, samples, score_points, threshold, min_normal_z):
    """Inlier count on ``score_points`` of the plane through each triple of ``samples``.

    ``samples`` (H, 3) int64 rows index ``points``; planes whose unit normal has ``|n_z| <
    min_normal_z`` (too steep) or whose three points are collinear score -1. Returns (H,)
    int64 counts and (H, 4) planes (n_x, n_y, n_z, d) with ``n . p + d = 0`` and ``n_z >= 0``.
    """
    nh = samples.shape[0]
    counts = np.empty(nh, np.int64)
    planes = np.zeros((nh, 4), np.float64)
    for h in prange(nh):
        a = samples[h, 0]
        b = samples[h, 1]
        c = samples[h, 2]
        ok, nx, ny, nz, d = _plane_through(points, a, b, c, min_normal_z)
        if not ok:
            counts[h] = -1
            continue
        planes[h, 0] = nx
        planes[h, 1] = ny
        planes[h, 2] = nz
        planes[h, 3] = d
        m = 0
        for i in range(score_points.shape[0]):
            r = nx * score_points[i, 0] + ny * score_points[i, 1] + nz * score_points[i, 2] + d
            if abs(r) <= threshold:
                m += 1
        counts[h] = m
    return counts, planes


@njit(cache=True, parallel=True)
def voxel_keys_kernel(xyz, origin, inv_size, by, bz):
    """(N,) uint64 voxel keys ``(a << (by + bz)) | (b << bz) | c`` relative to ``origin``."""
    n = xyz.shape[0]
    out = np.empty(n, np.uint64)
    sy = np.uint64(by + bz)
    sz = np.uint64(bz)
    for i in prange(n):
        a = np.uint64(np.int64((xyz[i, 0] - origin[0]) * inv_size))
        b = np.uint64(np.int64((xyz[i, 1] - origin[1]) * inv_size))
        c = np.uint64(np.int64((xyz[i, 2] - origin[2]) * inv_size))
        out[i] = (a << sy) | (b << sz) | c
    return out


@njit(cache=True, parallel=True)
def sorted_voxel_reduce(xyz, intensity, origin, order, sorted_keys, voxel_of_point):
    """Per-voxel rows (sum x, sum y, sum z, count, max intensity) of radix-sorted keys."""
    n = order.shape[0]
    starts_mask = np.empty(n, np.bool_)
    for t in prange(n):
        starts_mask[t] = t == 0 or sorted_keys[t] != sorted_keys[t - 1]
    starts = np.flatnonzero(starts_mask)
    nv = starts.shape[0]
    acc = np.empty((nv, 5), np.float64)
    for v in prange(nv):
        s = starts[v]
        e = starts[v + 1] if v + 1 < nv else n
        sx = 0.0
        sy = 0.0
        sz = 0.0
        mx = -np.inf
        for t in range(s, e):
            i = order[t]
            sx += xyz[i, 0] - origin[0]
            sy += xyz[i, 1] - origin[1]
            sz += xyz[i, 2] - origin[2]
            if intensity[i] > mx:
                mx = intensity[i]
            voxel_of_point[i] = v
        acc[v, 0] = sx
        acc[v, 1] = sy
        acc[v, 2] = sz
        acc[v, 3] = e - s
        acc[v, 4] = mx
    return acc


@njit(cache=True, parallel=True)
def tile_ransac_kernel(points, starts, uniforms, threshold, min_nz, confidence, score_points, inliers_out):
    """One RANSAC plane per tile of tile-sorted (N, 3) points, tiles in parallel.

    Tile k holds ``points[starts[k]:starts[k + 1]]``, shuffled, so its first ``score_points``
    are a random subset that scores the hypotheses. Hypothesis h of every tile takes the
    points at ``uniforms[h] * n`` (H, 3) of it; a tile stops once ``confidence`` is reached.
    The best plane is refit twice on its inliers (smallest eigenvector of their covariance).
    Returns (T, 4) planes (NaN where none), (T,) RMS inlier distance, (T,) inlier counts;
    ``inliers_out`` gets the final inliers.
    """
    nt = starts.shape[0] - 1
    planes = np.full((nt, 4), np.nan)
    rms = np.full(nt, np.inf)
    counts = np.zeros(nt, np.int64)
    for k in prange(nt):
        s = starts[k]
        e = starts[k + 1]
        n = e - s
        for i in range(s, e):
            inliers_out[i] = False
        if n < 3:
            continue
        m = min(n, score_points)
        best = 0
        needed = uniforms.shape[0]
        bx = 0.0
        by = 0.0
        bz = 0.0
        bd = 0.0
        h = 0
        while h < needed and h < uniforms.shape[0]:
            a = s + min(np.int64(uniforms[h, 0] * n), n - 1)
            b = s + min(np.int64(uniforms[h, 1] * n), n - 1)
            c = s + min(np.int64(uniforms[h, 2] * n), n - 1)
            h += 1
            ok, nx, ny, nz, d = _plane_through(points, a, b, c, min_nz)
            if not ok:
                continue
            cnt = 0
            for i in range(s, s + m):
                r = nx * points[i, 0] + ny * points[i, 1] + nz * points[i, 2] + d
                if abs(r) <= threshold:
                    cnt += 1
            if cnt > best:
                best = cnt
                bx = nx
                by = ny
                bz = nz
                bd = d
                w = best / m
                q = 1.0 - w * w * w
                if q < 1e-12:
                    q = 1e-12
                needed = np.int64(np.ceil(np.log(1.0 - confidence) / np.log(q)))
        if best == 0:
            continue
        for it in range(2):
            mu = np.zeros(3)
            cnt = 0
            for i in range(s, e):
                if abs(bx * points[i, 0] + by * points[i, 1] + bz * points[i, 2] + bd) <= threshold:
                    for j in range(3):
                        mu[j] += points[i, j]
                    cnt += 1
            if cnt < 3:
                break
            mu /= cnt
            cov = np.zeros((3, 3))
            for i in range(s, e):
                if abs(bx * points[i, 0] + by * points[i, 1] + bz * points[i, 2] + bd) <= threshold:
                    for j in range(3):
                        for l in range(3):
                            cov[j, l] += (points[i, j] - mu[j]) * (points[i, l] - mu[l])
            vec = np.linalg.eigh(cov)[1]
            nx = vec[0, 0]
            ny = vec[1, 0]
            nz = vec[2, 0]
            if nz < 0:
                nx = -nx
                ny = -ny
                nz = -nz
            if nz < min_nz:
                break
            bx = nx
            by = ny
            bz = nz
            bd = -(nx * mu[0] + ny * mu[1] + nz * mu[2])
        ss = 0.0
        cnt = 0
        for i in range(s, e):
            r = bx * points[i, 0] + by * points[i, 1] + bz * points[i, 2] + bd
            if abs(r) <= threshold:
                inliers_out[i] = True
                ss += r * r
                cnt += 1
        planes[k, 0] = bx
        planes[k, 1] = by
        planes[k, 2] = bz
        planes[k, 3] = bd
        counts[k] = cnt
        rms[k] = np.sqrt(ss / cnt) if cnt > 0 else np.inf
    return planes, rms, counts
