"""Compiled kernels behind :mod:`crossdomain.geometry.zbuffer`, ``visibility`` and ``frustum``.

Private: plain arrays in and out, no validation (the public functions validate once).

One view is handed to the kernels as a (27,) float64 vector, built by :func:`view_vector`::

    [0:3]   camera centre in the world frame (subtracted first, in float64: survey coordinates)
    [3:12]  rotation cam_from_world, row-major
    [12:14] wa, wb: the divisor of x and y is ``wa * z + wb`` (pinhole 1, 0; orthographic 0, m_per_px)
    [14:18] fx, fy, cx, cy (orthographic: 1, 1, cx, cy)
    [18:26] OpenCV distortion k1 k2 p1 p2 k3 k4 k5 k6
    [26]    squared normalised radius beyond which distorted points are dropped (valid_radius ** 2)

Points are processed in blocks of :data:`BLOCK`: a branch-free pass that the compiler
vectorises computes (z, u, v) and the pixel of every point of the block into small arrays that
stay in L1, a prefetch pass asks for the cache lines of the pixels the block touches, and only
then the scalar scatter-min runs, with its loads already on their way. On random points into a
1920x1080 image this is about twice as fast as one fused loop, whose random loads and
mispredicted branches serialise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crossdomain._prefetch import prefetch_write as _prefetch_write
from crossdomain._threads import run_chunks
from crossdomain.core.zbuffer import NEAR_PLANE_M

#: Points farther than the largest float32 are ignored (their depth would round to inf).
FAR_PLANE_M = float(np.finfo(np.float32).max)
#: Points per block of the kernels (3 float64 + 1 int64 + 1 float32 per point: 18 KiB in L1).
BLOCK = 512
#: Key of an empty pixel: (float32 depth bits << 32 | point index), all ones.
EMPTY_KEY = np.uint64(0xFFFFFFFFFFFFFFFF)
_INF_BITS = np.uint32(0x7F800000)
_LOW32 = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)

VIEW_LENGTH = 27


def view_vector(camera, cam_from_world) -> np.ndarray:
    """(27,) float64 kernel vector of one view (layout in the module docstring)."""
    from crossdomain.core.camera import OrthographicCamera

    v = np.zeros(VIEW_LENGTH)
    v[0:3] = cam_from_world.center
    v[3:12] = cam_from_world.rotation.ravel()
    if isinstance(camera, OrthographicCamera):
        v[12:18] = [0.0, camera.m_per_px, 1.0, 1.0, camera.cx, camera.cy]
        v[26] = np.inf
    else:
        v[12:18] = [1.0, 0.0, camera.fx, camera.fy, camera.cx, camera.cy]
        if camera.distortion is not None:
            v[18:26] = np.pad(np.asarray(camera.distortion, dtype=np.float64), (0, 8 - len(camera.distortion)))
            v[26] = camera.valid_radius ** 2
        else:
            v[26] = np.inf
    return v


# per-block passes --------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _project_block(points, v, zs, us, vs):
    """(z, u, v) of the (m, 3) ``points`` into the first m entries of zs, us, vs; u = v = NaN
    beyond the distortion's valid radius. (Callers pass a slice: indices from ``range`` are
    known non-negative, which lets the loops vectorise.)"""
    m = points.shape[0]
    c0, c1, c2 = v[0], v[1], v[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11]
    wa, wb, fx, fy, cx, cy = v[12], v[13], v[14], v[15], v[16], v[17]
    k1, k2, p1, p2, k3, k4, k5, k6 = v[18], v[19], v[20], v[21], v[22], v[23], v[24], v[25]
    r2max = v[26]
    if k1 == 0.0 and k2 == 0.0 and p1 == 0.0 and p2 == 0.0 and k3 == 0.0 and k4 == 0.0 and k5 == 0.0 and k6 == 0.0:
        for j in range(m):
            dx = points[j, 0] - c0
            dy = points[j, 1] - c1
            dz = points[j, 2] - c2
            z = r20 * dx + r21 * dy + r22 * dz
            x = r00 * dx + r01 * dy + r02 * dz
            y = r10 * dx + r11 * dy + r12 * dz
            w = wa * z + wb
            zs[j] = z
            us[j] = fx * (x / w) + cx
            vs[j] = fy * (y / w) + cy
        return
    for j in range(m):
        dx = points[j, 0] - c0
        dy = points[j, 1] - c1
        dz = points[j, 2] - c2
        z = r20 * dx + r21 * dy + r22 * dz
        x = (r00 * dx + r01 * dy + r02 * dz) / z
        y = (r10 * dx + r11 * dy + r12 * dz) / z
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        inside = r2 < r2max
        zs[j] = z
        us[j] = fx * xd + cx if inside else np.nan
        vs[j] = fy * yd + cy if inside else np.nan


@njit(cache=True, error_model="numpy")
def _pixel_block(zs, us, vs, m, width, height, pad, pix, depth32):
    """Flat pixel of each point in the (height + 2 pad, width + 2 pad) padded raster, or the
    dummy slot ``hp * wp`` (never read) for points behind, too near or outside it."""
    wp = width + 2 * pad
    hp = height + 2 * pad
    dummy = hp * wp
    for j in range(m):
        z = zs[j]
        cf = math.floor(us[j] + 0.5) + pad
        rf = math.floor(vs[j] + 0.5) + pad
        ok = (z > NEAR_PLANE_M) & (z <= FAR_PLANE_M) & (cf >= 0.0) & (cf < wp) & (rf >= 0.0) & (rf < hp)
        pix[j] = int(rf if ok else 0.0) * wp + int(cf if ok else 0.0) if ok else dummy
        depth32[j] = z


# z-buffer ------------------------------------------------------------------------------------
def scatter_keys(points, v, width, height, pad, keys) -> int:
    """Fill ``keys`` (T, hp * wp + 1) uint64: per thread block ``t`` of the points, the minimum
    (float32 depth bits << 32 | index) per padded pixel. Returns the number of points whose
    camera-frame z is not finite (NaN / inf input)."""
    return sum(run_chunks(_scatter_keys_range, keys.shape[0], points, v, int(width), int(height), int(pad), keys))


@njit(cache=True, nogil=True, error_model="numpy")
def _scatter_keys_range(tlo, thi, points, v, width, height, pad, keys):
    """:func:`scatter_keys` for the thread blocks ``tlo:thi``."""
    nthreads = keys.shape[0]
    n = points.shape[0]
    total = 0
    for t in range(tlo, thi):
        buf = keys[t]
        buf[:] = EMPTY_KEY
        zs = np.empty(BLOCK)
        us = np.empty(BLOCK)
        vs = np.empty(BLOCK)
        pix = np.empty(BLOCK, np.int64)
        depth32 = np.empty(BLOCK, np.float32)
        bits = depth32.view(np.uint32)
        lo = n * t // nthreads
        hi = n * (t + 1) // nthreads
        bad = 0
        for b0 in range(lo, hi, BLOCK):
            m = min(BLOCK, hi - b0)
            _project_block(points[b0:b0 + m], v, zs, us, vs)
            _pixel_block(zs, us, vs, m, width, height, pad, pix, depth32)
            for j in range(m):
                _prefetch_write(buf, pix[j])
            for j in range(m):
                z = zs[j]
                bad += (z - z) != 0.0
                key = (np.uint64(bits[j]) << _SHIFT) | np.uint64(b0 + j)
                p = pix[j]
                buf[p] = min(key, buf[p])
        total += bad
    return total


def merge_unpack(keys, width, height, pad, depth_bits, index) -> None:
    """Minimum over the thread buffers of the inner (unpadded) pixels -> depth bits, index."""
    run_chunks(_merge_unpack_range, int(height), keys, int(width), int(height), int(pad), depth_bits, index)


@njit(cache=True, nogil=True)
def _merge_unpack_range(lo, hi, keys, width, height, pad, depth_bits, index):
    nthreads = keys.shape[0]
    wp = width + 2 * pad
    for r in range(lo, hi):
        base = (r + pad) * wp + pad
        for c in range(width):
            k = keys[0, base + c]
            for t in range(1, nthreads):
                k = min(k, keys[t, base + c])
            empty = k == EMPTY_KEY
            depth_bits[r, c] = _INF_BITS if empty else np.uint32(k >> _SHIFT)
            index[r, c] = -1 if empty else np.int64(k & _LOW32)


def merge_into_first(keys, size) -> None:
    """keys[0, :size] = min over the thread buffers."""
    run_chunks(_merge_into_first_range, (int(size) + 4095) // 4096, keys, int(size))


@njit(cache=True, nogil=True)
def _merge_into_first_range(blo, bhi, keys, size):
    nthreads = keys.shape[0]
    for b in range(blo, bhi):
        lo = b * 4096
        hi = min(size, lo + 4096)
        for p in range(lo, hi):
            k = keys[0, p]
            for t in range(1, nthreads):
                k = min(k, keys[t, p])
            keys[0, p] = k


def widen_rows(src, dst, width, height, pad, w) -> None:
    """Horizontal min: dst(row, c) = min(src(row, c-1..c+1)) for w == 1, else
    min(src(row, c - 1), src(row, c + 1)); from half-width w - 1 in src to w in dst, over the
    columns [w, wp - w) of every padded row."""
    run_chunks(_widen_rows_range, int(height) + 2 * int(pad), src, dst, int(width), int(pad), int(w))


@njit(cache=True, nogil=True)
def _widen_rows_range(lo, hi, src, dst, width, pad, w):
    wp = width + 2 * pad
    for r in range(lo, hi):
        base = r * wp
        if w == 1:
            for c in range(1, wp - 1):
                dst[base + c] = min(min(src[base + c - 1], src[base + c]), src[base + c + 1])
        else:
            for c in range(w, wp - w):
                dst[base + c] = min(src[base + c - 1], src[base + c + 1])


def gather_rows(src, acc, offsets, width, height, pad, first) -> None:
    """acc(row, c) = min(acc(row, c) unless first, src(row + dr, c) for dr in offsets), over
    the inner pixels (both in the padded layout)."""
    run_chunks(_gather_rows_range, int(height), src, acc, offsets, int(width), int(pad), bool(first))


@njit(cache=True, nogil=True)
def _gather_rows_range(lo, hi, src, acc, offsets, width, pad, first):
    wp = width + 2 * pad
    for r in range(lo, hi):
        base = (r + pad) * wp + pad
        for c in range(width):
            k = EMPTY_KEY if first else acc[base + c]
            for dr in offsets:
                k = min(k, src[base + dr * wp + c])
            acc[base + c] = k


def gather_unpack(src, acc, offsets, width, height, pad, use_acc, depth_bits, index) -> None:
    """Last :func:`gather_rows` step written straight to depth bits and index."""
    run_chunks(_gather_unpack_range, int(height), src, acc, offsets, int(width), int(pad), bool(use_acc), depth_bits,
               index)


@njit(cache=True, nogil=True)
def _gather_unpack_range(lo, hi, src, acc, offsets, width, pad, use_acc, depth_bits, index):
    wp = width + 2 * pad
    for r in range(lo, hi):
        base = (r + pad) * wp + pad
        for c in range(width):
            k = acc[base + c] if use_acc else EMPTY_KEY
            for dr in offsets:
                k = min(k, src[base + dr * wp + c])
            empty = k == EMPTY_KEY
            depth_bits[r, c] = _INF_BITS if empty else np.uint32(k >> _SHIFT)
            index[r, c] = -1 if empty else np.int64(k & _LOW32)


def splat_unpack(keys, width, height, pad, widths, wslot, nbands, depth_bits, index) -> None:
    """Merge the thread buffers, min-filter with the footprint and unpack, in one pass.

    ``widths`` (2 pad + 1,) is the footprint's half-width for each row offset dr = -pad..pad,
    ``wslot`` (pad + 1,) the ring slot of each half-width that ``widths`` uses (-1 if unused).
    Output rows are cut into ``nbands`` bands; a band walks its source rows once, keeping the
    horizontal mins of the last 2 pad + 1 rows in a ring, and recomputes only 2 pad halo rows.
    """
    run_chunks(_splat_unpack_range, int(nbands), keys, int(width), int(height), int(pad), widths, wslot, int(nbands),
               depth_bits, index)


@njit(cache=True, nogil=True)
def _splat_unpack_range(blo, bhi, keys, width, height, pad, widths, wslot, nbands, depth_bits, index):
    nthreads = keys.shape[0]
    wp = width + 2 * pad
    span = 2 * pad + 1
    nslots = 0
    for w in range(pad + 1):
        nslots = max(nslots, wslot[w] + 1)
    for band in range(blo, bhi):
        r0 = height * band // nbands
        r1 = height * (band + 1) // nbands
        ring = np.empty((span, nslots, wp), np.uint64)
        cur = np.empty(wp, np.uint64)
        nxt = np.empty(wp, np.uint64)
        acc = np.empty(width, np.uint64)
        for s in range(r0, r1 + 2 * pad):          # padded source rows
            base = s * wp
            for c in range(wp):
                k = keys[0, base + c]
                for t in range(1, nthreads):
                    k = min(k, keys[t, base + c])
                cur[c] = k
            slot = s % span
            for w in range(pad + 1):
                if w == 1:
                    for c in range(1, wp - 1):
                        nxt[c] = min(min(cur[c - 1], cur[c]), cur[c + 1])
                    cur, nxt = nxt, cur
                elif w > 1:
                    for c in range(w, wp - w):
                        nxt[c] = min(cur[c - 1], cur[c + 1])
                    cur, nxt = nxt, cur
                if wslot[w] >= 0:
                    dst = ring[slot, wslot[w]]
                    for c in range(pad, pad + width):  # an element loop: a slice copy compiles a shape check
                        dst[c] = cur[c]               # with its error message (3.7 s of first-run compile)
            if s < r0 + 2 * pad:
                continue
            r = s - 2 * pad                         # output row, its source rows r .. r + 2 pad
            acc[:] = EMPTY_KEY
            for d in range(span):
                row = ring[(r + d) % span, wslot[widths[d]]]
                for c in range(width):
                    acc[c] = min(acc[c], row[pad + c])
            for c in range(width):
                k = acc[c]
                empty = k == EMPTY_KEY
                depth_bits[r, c] = _INF_BITS if empty else np.uint32(k >> _SHIFT)
                index[r, c] = -1 if empty else np.int64(k & _LOW32)


# per-point passes ----------------------------------------------------------------------------
def project_kernel(points, v, width, height, rows, cols, depth, valid) -> int:
    """Pixel (row, col) of every point, -1 outside the image; float32 z; valid mask. Returns
    the number of points whose camera-frame z is not finite."""
    nblocks = (points.shape[0] + BLOCK - 1) // BLOCK
    return sum(run_chunks(_project_kernel_range, nblocks, points, v, int(width), int(height), rows, cols, depth,
                          valid, min_chunk=16))


@njit(cache=True, nogil=True, error_model="numpy")
def _project_kernel_range(blo, bhi, points, v, width, height, rows, cols, depth, valid):
    n = points.shape[0]
    total = 0
    dummy = width * height
    for b in range(blo, bhi):
        zs = np.empty(BLOCK)
        us = np.empty(BLOCK)
        vs = np.empty(BLOCK)
        pix = np.empty(BLOCK, np.int64)
        depth32 = np.empty(BLOCK, np.float32)
        b0 = b * BLOCK
        m = min(BLOCK, n - b0)
        _project_block(points[b0:b0 + m], v, zs, us, vs)
        _pixel_block(zs, us, vs, m, width, height, np.int64(0), pix, depth32)
        bad = 0
        for j in range(m):
            z = zs[j]
            bad += (z - z) != 0.0
            p = pix[j]
            ok = p != dummy
            rows[b0 + j] = p // width if ok else -1
            cols[b0 + j] = p % width if ok else -1
            depth[b0 + j] = depth32[j]
            valid[b0 + j] = ok
        total += bad
    return total


def visible_kernel(points, v, width, height, zdepth, abs_tol, rel_tol, out) -> int:
    """out[i]: point i is inside the image and its float32 depth d satisfies
    d <= zdepth(pixel) + abs_tol + rel_tol * d (``zdepth`` flat (H * W) float32). Returns the
    number of points whose camera-frame z is not finite."""
    nblocks = (points.shape[0] + BLOCK - 1) // BLOCK
    return sum(run_chunks(_visible_kernel_range, nblocks, points, v, int(width), int(height), zdepth, float(abs_tol),
                          float(rel_tol), out, min_chunk=16))


@njit(cache=True, nogil=True, error_model="numpy")
def _visible_kernel_range(blo, bhi, points, v, width, height, zdepth, abs_tol, rel_tol, out):
    n = points.shape[0]
    total = 0
    dummy = width * height
    for b in range(blo, bhi):
        zs = np.empty(BLOCK)
        us = np.empty(BLOCK)
        vs = np.empty(BLOCK)
        pix = np.empty(BLOCK, np.int64)
        depth32 = np.empty(BLOCK, np.float32)
        b0 = b * BLOCK
        m = min(BLOCK, n - b0)
        _project_block(points[b0:b0 + m], v, zs, us, vs)
        _pixel_block(zs, us, vs, m, width, height, np.int64(0), pix, depth32)
        bad = 0
        for j in range(m):
            z = zs[j]
            bad += (z - z) != 0.0
            p = pix[j]
            if p == dummy:
                out[b0 + j] = False
            else:
                d = np.float64(depth32[j])
                out[b0 + j] = d <= np.float64(zdepth[p]) + abs_tol + rel_tol * d
        total += bad
    return total


def frustum_kernel(points, v, umin, umax, vmin, vmax, near, far, out) -> int:
    """out[i]: near < z <= far and umin <= u < umax and vmin <= v < vmax. Returns the number
    of points whose camera-frame z is not finite."""
    nblocks = (points.shape[0] + BLOCK - 1) // BLOCK
    return sum(run_chunks(_frustum_kernel_range, nblocks, points, v, float(umin), float(umax), float(vmin),
                          float(vmax), float(near), float(far), out, min_chunk=16))


@njit(cache=True, nogil=True, error_model="numpy")
def _frustum_kernel_range(blo, bhi, points, v, umin, umax, vmin, vmax, near, far, out):
    n = points.shape[0]
    total = 0
    for b in range(blo, bhi):
        zs = np.empty(BLOCK)
        us = np.empty(BLOCK)
        vs = np.empty(BLOCK)
        b0 = b * BLOCK
        m = min(BLOCK, n - b0)
        _project_block(points[b0:b0 + m], v, zs, us, vs)
        bad = 0
        for j in range(m):
            z = zs[j]
            u = us[j]
            w = vs[j]
            bad += (z - z) != 0.0
            out[b0 + j] = (z > near) & (z <= far) & (u >= umin) & (u < umax) & (w >= vmin) & (w < vmax)
        total += bad
    return total
