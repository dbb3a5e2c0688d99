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


#: Local optimisation (:func:`local_optimum`): the pattern search halves its step from 1 (a tilt
#: that moves the inliers' RMS radius by the band, a shift of half the band) down to this.
LO_MIN_STEP = 1.0 / 16.0
#: ... and stops after this many rounds of moves at most.
LO_MAX_ROUNDS = 30
#: A tile's local optimisation scores its moves on this many of its (shuffled) points.
TILE_LO_POINTS = 2048


@njit(cache=True)
def _lo_moves(plane, mu, radius, step, threshold, min_normal_z, out):
    """Into ``out`` (6, 4): ``plane`` tilted by +-``step * threshold / radius`` about two axes
    through ``mu`` perpendicular to its normal, and shifted by +-``step * threshold / 2``
    (NaN rows: steeper than ``min_normal_z``)."""
    nx, ny, nz, d = plane[0], plane[1], plane[2], plane[3]
    off = nx * mu[0] + ny * mu[1] + nz * mu[2] + d
    ex, ey, ez = (1.0, 0.0, 0.0) if abs(nx) < 0.9 else (0.0, 1.0, 0.0)
    ax, ay, az = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex
    na = np.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / na, ay / na, az / na
    bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
    angle = step * threshold / radius
    shift = step * threshold / 2
    for k in range(6):
        da = (1.0, -1.0, 0.0, 0.0, 0.0, 0.0)[k]
        db = (0.0, 0.0, 1.0, -1.0, 0.0, 0.0)[k]
        dd = (0.0, 0.0, 0.0, 0.0, 1.0, -1.0)[k]
        mx = nx + angle * (da * ax + db * bx)
        my = ny + angle * (da * ay + db * by)
        mz = nz + angle * (da * az + db * bz)
        norm = np.sqrt(mx * mx + my * my + mz * mz)
        mx, my, mz = mx / norm, my / norm, mz / norm
        o = off + shift * dd
        if mz < 0:
            mx, my, mz, o = -mx, -my, -mz, -o
        if mz < min_normal_z:
            out[k, 0] = np.nan
            continue
        out[k, 0] = mx
        out[k, 1] = my
        out[k, 2] = mz
        out[k, 3] = o - (mx * mu[0] + my * mu[1] + mz * mu[2])


@njit(cache=True)
def _count_rows(points, i0, i1, nx, ny, nz, d, threshold):
    m = 0
    for i in range(i0, i1):
        m += np.int64(abs(nx * points[i, 0] + ny * points[i, 1] + nz * points[i, 2] + d) <= threshold)
    return m


@njit(cache=True)
def local_optimum(x, y, z, points, i0, i1, plane, count, threshold, min_normal_z):
    """The local optimisation of LO-RANSAC: from ``plane`` (``count`` inliers), a pattern search
    of tilts and shifts (:func:`_lo_moves`) that takes the move gaining most inliers (the first
    in order on ties), and halves its step when none gains, down to :data:`LO_MIN_STEP` (at
    most :data:`LO_MAX_ROUNDS` rounds).

    Counts run on the columns ``x, y, z`` (all rows, six moves in parallel) when ``points`` is
    empty, else sequentially on rows ``i0:i1`` of ``points`` (a road tile). Least squares does
    not maximise the inlier count of a real surface (a floor that is not quite flat: the refit
    of ``fragment.pcd``'s best hypothesis loses 5 % of its inliers); the search does. Returns
    the plane and its count.
    """
    best = plane.copy()
    moves = np.empty((6, 4))
    counts = np.empty(6, np.int64)
    mu = np.zeros(3)
    ss = 0.0
    m = 0
    columns = points.shape[0] == 0
    lo, hi = (0, x.shape[0]) if columns else (i0, i1)
    for i in range(lo, hi):
        px, py, pz = (x[i], y[i], z[i]) if columns else (points[i, 0], points[i, 1], points[i, 2])
        if abs(best[0] * px + best[1] * py + best[2] * pz + best[3]) <= threshold:
            mu[0] += px
            mu[1] += py
            mu[2] += pz
            m += 1
    if m < 3:
        return best, count
    mu /= m
    for i in range(lo, hi):
        px, py, pz = (x[i], y[i], z[i]) if columns else (points[i, 0], points[i, 1], points[i, 2])
        if abs(best[0] * px + best[1] * py + best[2] * pz + best[3]) <= threshold:
            ss += (px - mu[0]) ** 2 + (py - mu[1]) ** 2 + (pz - mu[2]) ** 2
    radius = np.sqrt(ss / m)
    if not radius > 0:
        return best, count
    step = 1.0
    rounds = 0
    while step >= LO_MIN_STEP and rounds < LO_MAX_ROUNDS:
        rounds += 1
        _lo_moves(best, mu, radius, step, threshold, min_normal_z, moves)
        if columns:
            counts[:] = _score_batch(x, y, z, moves, threshold)
        else:
            for k in range(6):
                counts[k] = -1 if np.isnan(moves[k, 0]) else _count_rows(
                    points, i0, i1, moves[k, 0], moves[k, 1], moves[k, 2], moves[k, 3], threshold)
        top = 0
        for k in range(1, 6):
            if counts[k] > counts[top]:
                top = k
        if counts[top] > count:
            best[:] = moves[top]
            count = counts[top]
        else:
            step /= 2
    return best, count


@njit(cache=True)
def ransac_plane_kernel(x, y, z, samples, threshold, min_normal_z, probability, batch, lo_x, lo_y, lo_z):
    """RANSAC over the planes through the triples ``samples`` (H, 3) of points ``(x, y, z)``.

    Hypotheses are scored on every point, ``batch`` at a time in parallel, and taken in order;
    one whose three points are collinear or whose unit normal has ``n_z < min_normal_z`` is
    skipped. The run stops after hypothesis ``k`` once ``k >= log(1 - probability) /
    log(1 - w^3)``, ``w`` the best inlier fraction so far (the standard adaptive stop), or
    after all H; the rest of a batch is dropped, so the result is the sequential run's.
    Each new best hypothesis is locally optimised (:func:`local_optimum`, its moves scored on the
    sample ``lo_x, lo_y, lo_z`` of the points, the result kept when it holds more of all the
    points) and the stop uses the optimised count. Returns (4,) plane ``(n_x, n_y, n_z, d)`` with ``n_z >= 0`` (NaN when none
    qualified), its inlier count, the hypotheses taken and the best hypothesis before its
    optimisation (4,).
    """
    n = x.shape[0]
    nh = samples.shape[0]
    tri = np.empty((3, 3))
    planes = np.empty((batch, 4))
    best = np.full(4, np.nan)
    best_count = 0
    best_raw = 0
    opt = np.empty(4)
    raw = np.full(4, np.nan)
    needed = nh
    log_miss = np.log(1.0 - probability) if probability < 1.0 else -np.inf
    no_rows = np.empty((0, 3))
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
            if m > best_raw:  # a new best hypothesis: optimise it (Lebeda et al. 2012) on the LO sample
                best_raw = m
                raw[:] = planes[k]
                sub = _count_run(lo_x, lo_y, lo_z, 0, lo_x.shape[0], planes[k, 0], planes[k, 1], planes[k, 2],
                                 planes[k, 3], threshold)
                opt, _ = local_optimum(lo_x, lo_y, lo_z, no_rows, 0, 0, planes[k], sub, threshold, min_normal_z)
                full = _count_run(x, y, z, 0, n, opt[0], opt[1], opt[2], opt[3], threshold)
                if full >= m:
                    m = full
                else:
                    opt[:] = planes[k]
            if m > best_count:
                best_count = m
                best[:] = opt
                w3 = (best_count / n) ** 3
                if w3 >= 1.0:
                    needed = h
                elif np.isfinite(log_miss):
                    needed = min(nh, max(h, np.int64(np.ceil(log_miss / np.log(1.0 - w3)))))
    return best, best_count, h, raw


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


@njit(cache=True)
def _refit_rows(points, s, e, plane, threshold, min_nz, out):
    """Into ``out``: ``plane`` refit twice by least squares on its inliers among rows s:e (the
    smallest eigenvector of their scatter), or ``plane`` itself where the refit fails."""
    out[:] = plane
    for _ in range(2):
        mu = np.zeros(3)
        cnt = 0
        for i in range(s, e):
            if abs(out[0] * points[i, 0] + out[1] * points[i, 1] + out[2] * points[i, 2] + out[3]) <= threshold:
                for j in range(3):
                    mu[j] += points[i, j]
                cnt += 1
        if cnt < 3:
            return
        mu /= cnt
        cov = np.zeros((3, 3))
        for i in range(s, e):
            if abs(out[0] * points[i, 0] + out[1] * points[i, 1] + out[2] * points[i, 2] + out[3]) <= threshold:
                for j in range(3):
                    for l in range(3):
                        cov[j, l] += (points[i, j] - mu[j]) * (points[i, l] - mu[l])
        vec = np.linalg.eigh(cov)[1]
        sign = -1.0 if vec[2, 0] < 0 else 1.0
        if sign * vec[2, 0] < min_nz:
            return
        for j in range(3):
            out[j] = sign * vec[j, 0]
        out[3] = -(out[0] * mu[0] + out[1] * mu[1] + out[2] * mu[2])


@njit(cache=True)
def planar_choice(points, s, e, planes, threshold, refit_loss):
    """Row of the (3, 4) ``planes`` (the optimised plane, its refit, the best hypothesis's refit)
    a tile keeps: the most points within *half* the band among those that pass the planarity
    check (RMS inlier distance at most ``threshold / 2``), a refit counting as many when it
    holds at most a fraction ``refit_loss`` fewer; the optimised plane when none passes.

    A plane tilted across a kerb holds road and sidewalk both in its band (more points than the
    road's own, and an RMS under the check); in half the band it holds less of either: the thin
    layer is the road."""
    counts = np.zeros(3)
    ok = np.zeros(3, np.bool_)
    for c in range(3):
        ss = 0.0
        m = 0
        thin = 0
        for i in range(s, e):
            r = planes[c, 0] * points[i, 0] + planes[c, 1] * points[i, 1] + planes[c, 2] * points[i, 2] + planes[c, 3]
            if abs(r) <= threshold:
                ss += r * r
                m += 1
                thin += abs(r) <= threshold / 2
        counts[c] = thin
        ok[c] = m > 0 and np.sqrt(ss / m) <= threshold / 2
    best = -1
    for c in (1, 0, 2):  # the refit first: the better estimate where it holds as many
        if not ok[c]:
            continue
        score = counts[c] / (1 - refit_loss) if c != 0 else counts[c]
        if best < 0 or score > (counts[best] / (1 - refit_loss) if best != 0 else counts[best]):
            best = c
    return 0 if best < 0 else best


@njit(cache=True, parallel=True)
def tile_ransac_kernel(points, starts, uniforms, threshold, min_nz, confidence, score_points, refit_loss,
                       inliers_out):
    """One RANSAC plane per tile of tile-sorted (N, 3) points, tiles in parallel.

    Tile k holds ``points[starts[k]:starts[k + 1]]``, shuffled, so its first ``score_points``
    are a random subset that scores the hypotheses. Hypothesis h of every tile takes the
    points at ``uniforms[h] * n`` (H, 3) of it; each new best is locally optimised
    (:func:`local_optimum` on the scoring subset, counting within half the band: the road is a
    thin layer, and a full band lets the plane tilt across a kerb) and a tile stops once ``confidence`` is reached at its optimised inlier
    fraction. The tile keeps the optimised plane, its
    least-squares refit or the best hypothesis's refit (:func:`planar_choice`).
    Returns (T, 4) planes (NaN where none), (T,) RMS inlier distance, (T,) inlier counts;
    ``inliers_out`` gets the final inliers.
    """
    nt = starts.shape[0] - 1
    planes = np.full((nt, 4), np.nan)
    rms = np.full(nt, np.inf)
    counts = np.zeros(nt, np.int64)
    empty = np.empty(0)
    for k in prange(nt):
        hyp = np.empty(4)
        raw = np.empty(4)
        cand = np.empty((3, 4))
        s = starts[k]
        e = starts[k + 1]
        n = e - s
        for i in range(s, e):
            inliers_out[i] = False
        if n < 3:
            continue
        m = min(n, score_points)
        best = 0
        best_raw = 0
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
            cnt = _count_rows(points, s, s + m, nx, ny, nz, d, threshold)
            if cnt <= best_raw:
                continue
            best_raw = cnt  # a new best hypothesis: optimise it, counting in half the band (the thin layer)
            hyp[0], hyp[1], hyp[2], hyp[3] = nx, ny, nz, d
            raw[:] = hyp
            lo_end = s + min(m, TILE_LO_POINTS)
            half = _count_rows(points, s, lo_end, nx, ny, nz, d, threshold / 2)
            opt, _ = local_optimum(empty, empty, empty, points, s, lo_end, hyp, half, threshold / 2, min_nz)
            cnt = max(cnt, _count_rows(points, s, s + m, opt[0], opt[1], opt[2], opt[3], threshold))
            if cnt > best:
                best = cnt
                bx, by, bz, bd = opt[0], opt[1], opt[2], opt[3]
                w = best / m
                q = 1.0 - w * w * w
                if q < 1e-12:
                    q = 1e-12
                needed = np.int64(np.ceil(np.log(1.0 - confidence) / np.log(q)))
        if best == 0:
            continue
        cand[0, 0], cand[0, 1], cand[0, 2], cand[0, 3] = bx, by, bz, bd   # the optimised plane
        _refit_rows(points, s, e, cand[0], threshold, min_nz, cand[1])     # its least-squares refit
        _refit_rows(points, s, e, raw, threshold, min_nz, cand[2])         # the best hypothesis's
        choice = planar_choice(points, s, e, cand, threshold, refit_loss)
        bx, by, bz, bd = cand[choice, 0], cand[choice, 1], cand[choice, 2], cand[choice, 3]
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
