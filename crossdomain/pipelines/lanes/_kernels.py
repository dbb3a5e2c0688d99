"""Compiled kernels of the lane pipeline: RANSAC road planes.

:func:`ransac_plane_kernel` (one plane for a whole cloud) scores each hypothesis (the plane
through three random points) on every point, a batch of hypotheses (one per thread) at a
time, and stops with the standard adaptive rule: once the hypotheses drawn give the wanted
probability of one all-inlier triple at the best inlier fraction found so far (as Open3D's
``segment_plane`` does); hypotheses past the stop in the last batch are dropped, so the plane
is the one a sequential run finds, on any number of threads. The winner is refit on all its
inliers by least squares (:func:`inlier_moments`, sums over fixed chunks so that they too do not
depend on the thread count). The road of ``benchmarks/lanes.py`` (82 % inliers in a 0.1 m band)
stops after 8 hypotheses at probability 0.999. :func:`tile_ransac_kernel` runs one RANSAC per
road tile, tiles in parallel, each stopping at its confidence and scoring on a random subset of
``score_points`` of its points. The voxel grid's kernels are in ``_voxel.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Bits per axis of a voxel key: at 0.1 m voxels a cloud may span 209 km.
KEY_BITS = 21
_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)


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


@njit(cache=True)
def _count_run(x, y, z, i0, i1, nx, ny, nz, d, threshold):
    m = 0
    for i in range(i0, i1):  # branch-free: the compiler vectorises it
        m += np.int64(abs(nx * x[i] + ny * y[i] + nz * z[i] + d) <= threshold)
    return m


@njit(cache=True, parallel=True)
def _score_batch(x, y, z, planes, threshold):
    """Points within ``threshold`` of each of the (B, 4) planes (NaN rows: -1), planes in parallel."""
    counts = np.empty(planes.shape[0], np.int64)
    for k in prange(planes.shape[0]):
        if np.isnan(planes[k, 0]):
            counts[k] = -1
        else:
            counts[k] = _count_run(x, y, z, 0, x.shape[0], planes[k, 0], planes[k, 1], planes[k, 2], planes[k, 3],
                                   threshold)
    return counts


@njit(cache=True)
def ransac_plane_kernel(x, y, z, samples, threshold, min_normal_z, probability, batch):
    """RANSAC over the planes through the triples ``samples`` (H, 3) of points ``(x, y, z)``.

    Hypotheses are scored on every point, ``batch`` at a time in parallel, and taken in order;
    one whose three points are collinear or whose unit normal has ``n_z < min_normal_z`` is
    skipped. The run stops after hypothesis ``k`` once ``k >= log(1 - probability) /
    log(1 - w^3)``, ``w`` the best inlier fraction so far (the standard adaptive stop), or
    after all H; the rest of a batch is dropped, so the result is the sequential run's.
    Returns (4,) plane ``(n_x, n_y, n_z, d)`` with ``n_z >= 0`` (NaN when none qualified),
    its inlier count and the hypotheses taken.
    """
    n = x.shape[0]
    nh = samples.shape[0]
    tri = np.empty((3, 3))
    planes = np.empty((batch, 4))
    best = np.full(4, np.nan)
    best_count = 0
    needed = nh
    log_miss = np.log(1.0 - probability) if probability < 1.0 else -np.inf
    h = 0
    while h < needed:
        nbat = min(batch, needed - h)
        for k in range(nbat):
            for j in range(3):
                tri[j, 0] = x[samples[h + k, j]]
                tri[j, 1] = y[samples[h + k, j]]
                tri[j, 2] = z[samples[h + k, j]]
            ok, nx, ny, nz, d = _plane_through(tri, 0, 1, 2, min_normal_z)
            planes[k, 0] = nx if ok else np.nan
            planes[k, 1] = ny
            planes[k, 2] = nz
            planes[k, 3] = d
        counts = _score_batch(x, y, z, planes[:nbat], threshold)
        for k in range(nbat):
            if h >= needed:
                break
            h += 1
            m = counts[k]
            if m > best_count:
                best_count = m
                best[:] = planes[k]
                w3 = (m / n) ** 3
                if w3 >= 1.0:
                    needed = h
                elif np.isfinite(log_miss):
                    needed = min(nh, max(h, np.int64(np.ceil(log_miss / np.log(1.0 - w3)))))
    return best, best_count, h


#: Float sums run over this many fixed chunks (in parallel), added in order: the same result on any
#: number of threads.
_CHUNKS = 16


@njit(cache=True)
def _moments_run(x, y, z, i0, i1, plane, threshold, mu, out):
    """Into ``out``: the inliers' count and coordinate sums over rows i0:i1 (``mu`` NaN), or their
    second moments about ``mu``."""
    nx, ny, nz, d = plane[0], plane[1], plane[2], plane[3]
    for i in range(i0, i1):
        if abs(nx * x[i] + ny * y[i] + nz * z[i] + d) <= threshold:
            if np.isnan(mu[0]):
                out[0] += 1.0
                out[1] += x[i]
                out[2] += y[i]
                out[3] += z[i]
            else:
                dx = x[i] - mu[0]
                dy = y[i] - mu[1]
                dz = z[i] - mu[2]
                out[0] += dx * dx
                out[1] += dx * dy
                out[2] += dx * dz
                out[3] += dy * dy
                out[4] += dy * dz
                out[5] += dz * dz


@njit(cache=True, parallel=True)
def _chunked_moments(x, y, z, plane, threshold, mu):
    n = x.shape[0]
    chunk = (n + _CHUNKS - 1) // _CHUNKS
    parts = np.zeros((_CHUNKS, 6))
    for p in prange(_CHUNKS):
        _moments_run(x, y, z, p * chunk, min(n, (p + 1) * chunk), plane, threshold, mu, parts[p])
    total = np.zeros(6)
    for p in range(_CHUNKS):
        total += parts[p]
    return total


@njit(cache=True)
def inlier_moments(x, y, z, plane, threshold):
    """Count, mean (3,) and scatter matrix (3, 3) of the points within ``threshold`` of ``plane``."""
    s = _chunked_moments(x, y, z, plane, threshold, np.full(3, np.nan))
    m = np.int64(s[0])
    mu = s[1:4] / max(m, 1)
    c = _chunked_moments(x, y, z, plane, threshold, mu)
    cov = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
    return m, mu, cov


@njit(cache=True, parallel=True)
def within_plane(x, y, z, plane, threshold):
    """(N,) bool: points within ``threshold`` of ``plane``."""
    out = np.empty(x.shape[0], np.bool_)
    for i in prange(x.shape[0]):
        out[i] = abs(plane[0] * x[i] + plane[1] * y[i] + plane[2] * z[i] + plane[3]) <= threshold
    return out


@njit(cache=True, parallel=True)
def centered_columns(points):
    """(3, N) float64 coordinates of (N, 3) points relative to their mean, and the mean (3,)."""
    n = points.shape[0]
    chunk = (n + _CHUNKS - 1) // _CHUNKS
    parts = np.zeros((_CHUNKS, 3))
    for p in prange(_CHUNKS):
        for i in range(p * chunk, min(n, (p + 1) * chunk)):
            for c in range(3):
                parts[p, c] += points[i, c]
    center = np.zeros(3)
    for p in range(_CHUNKS):
        center += parts[p]
    center /= n
    out = np.empty((3, n))
    for i in prange(n):
        for c in range(3):
            out[c, i] = points[i, c] - center[c]
    return out, center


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
