"""Compiled kernels behind :mod:`crossdomain.geometry.coverage` (private: no validation).

Depth images are (H, W) float32 with +inf where empty. ``px_m`` is the size of a pixel in
metres at depth 1 m for a pinhole camera (``1 / f``, the size at depth ``d`` is ``d * px_m``)
and the constant size for an orthographic one (``ortho`` True). Loops over rows run on all
cores through :func:`crossdomain._threads.run_chunks` (a ``*_rows`` kernel does rows ``lo:hi``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crossdomain._threads import run_chunks

#: Key of an empty pixel (float32 depth bits << 32 | point index), as in ``_zkernels``.
EMPTY_KEY = np.uint64(0xFFFFFFFFFFFFFFFF)
_INF_BITS = np.uint32(0x7F800000)
_LOW32 = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)


@njit(cache=True, inline="always")
def _pixel_m(d, px_m, ortho):
    return px_m if ortho else d * px_m


def gap_histograms(depth, px_m, ortho, abs_tol, rel_tol, slope, gmax, tile, hist) -> None:
    """hist (ty, tx, 2, gmax + 1) int64: per tile, counts of the gap from each filled pixel to
    the next pixel below (dir 0) / to the right (dir 1) whose depth is at most its own plus the
    tolerance and the slope allowance over that distance; gap 0 = none within ``gmax``."""
    hist[:] = 0
    run_chunks(_gap_histograms_rows, hist.shape[0], depth, float(px_m), bool(ortho), float(abs_tol), float(rel_tol),
               float(slope), int(gmax), int(tile), hist)


@njit(cache=True, nogil=True)
def _gap_histograms_rows(lo, hi, depth, px_m, ortho, abs_tol, rel_tol, slope, gmax, tile, hist):
    h, w = depth.shape
    for t in range(lo, hi):
        for r in range(t * tile, min(h, (t + 1) * tile)):
            for c in range(w):
                d = np.float64(depth[r, c])
                if not d < np.inf:
                    continue
                step = _pixel_m(d, px_m, ortho) * slope
                base = d + abs_tol + rel_tol * d
                g = 0
                for k in range(1, min(gmax, h - 1 - r) + 1):
                    if depth[r + k, c] <= base + k * step:
                        g = k
                        break
                hist[t, c // tile, 0, g] += 1
                g = 0
                for k in range(1, min(gmax, w - 1 - c) + 1):
                    if depth[r, c + k] <= base + k * step:
                        g = k
                        break
                hist[t, c // tile, 1, g] += 1


def min_pyramid(depth, levels, pad, table) -> None:
    """table (levels + 1, H + 2 pad, W + 2 pad) float32: level k holds the minimum of the
    depth over the 2^k x 2^k square whose top-left pixel is (r, c) (padded layout, +inf
    outside the image)."""
    for k in range(levels + 1):
        run_chunks(_min_pyramid_rows, table.shape[1], depth, int(pad), table, k)


@njit(cache=True, nogil=True)
def _min_pyramid_rows(lo, hi, depth, pad, table, k):
    """Rows lo:hi of level k of :func:`min_pyramid` (level 0 from the depth, else from k - 1)."""
    h, w = depth.shape
    hp, wp = table.shape[1], table.shape[2]
    if k == 0:
        for r in range(lo, hi):
            for c in range(wp):
                rr, cc = r - pad, c - pad
                table[0, r, c] = depth[rr, cc] if 0 <= rr < h and 0 <= cc < w else np.inf
        return
    s = 1 << (k - 1)
    for r in range(lo, hi):
        for c in range(wp):
            v = table[k - 1, r, c]
            if r + s < hp:
                v = min(v, table[k - 1, r + s, c])
                if c + s < wp:
                    v = min(v, table[k - 1, r + s, c + s])
            if c + s < wp:
                v = min(v, table[k - 1, r, c + s])
            table[k, r, c] = v


def close_enclosed(depth, table, pad, scale_tile, tile, px_m, ortho, abs_tol, rel_tol, slope, min_sides, out,
                   level) -> None:
    """out = depth, except where a filled pixel's surface is enclosed by a nearer one: there out
    is that nearer surface's depth and level the scale index k (square side 2^k) that found it.

    Enclosed at scale S = 2^k: each of the four closed quadrants of side S at the pixel, and at
    least ``min_sides`` of the four side squares of side S (above, below, left, right, centred
    on the pixel's column / row, not touching it), holds a depth below
    ``d - abs_tol - rel_tol d - S * pixel_m(d) * slope``, and the four quadrant minima spread
    less than the farthest of them lies in front of ``d`` (one surface in front, not a
    nearer object on one side and the pixel's own curved surface on the other). Scales 2, 4, ... up to the tile's
    ``scale_tile`` (levels) are tried in order."""
    run_chunks(_close_enclosed_rows, depth.shape[0], depth, table, int(pad), scale_tile, int(tile), float(px_m),
               bool(ortho), float(abs_tol), float(rel_tol), float(slope), int(min_sides), out, level)


@njit(cache=True, nogil=True)
def _close_enclosed_rows(lo, hi, depth, table, pad, scale_tile, tile, px_m, ortho, abs_tol, rel_tol, slope, min_sides,
                         out, level):
    w = depth.shape[1]
    for r in range(lo, hi):
        for c in range(w):
            d = np.float64(depth[r, c])
            out[r, c] = depth[r, c]
            level[r, c] = 0
            kmax = scale_tile[r // tile, c // tile]
            if kmax < 1 or not d < np.inf:          # empty pixels hold no point to hide
                continue
            rp, cp = r + pad, c + pad
            # nothing in the union of the quadrants is nearer than the weakest threshold (S = 2)
            top = 1 << (kmax + 1)
            if table[kmax + 1, rp - top // 2, cp - top // 2] >= d - abs_tol - rel_tol * d - 2 * _pixel_m(d, px_m, ortho) * slope:
                continue
            for k in range(1, kmax + 1):
                s = 1 << k
                half = s // 2
                thr = d - abs_tol - rel_tol * d - s * _pixel_m(d, px_m, ortho) * slope
                q0 = table[k, rp - s + 1, cp - s + 1]
                q1 = table[k, rp - s + 1, cp]
                q2 = table[k, rp, cp - s + 1]
                q3 = table[k, rp, cp]
                q = max(max(q0, q1), max(q2, q3))
                if not q < thr:
                    continue
                if q - min(min(q0, q1), min(q2, q3)) >= d - q:
                    continue  # the minima spread more than they lie in front: not one surface
                sides = np.int64(table[k, rp - s, cp - half] < thr) + np.int64(table[k, rp + 1, cp - half] < thr) \
                    + np.int64(table[k, rp - half, cp - s] < thr) + np.int64(table[k, rp - half, cp + 1] < thr)
                if sides >= min_sides:
                    out[r, c] = q
                    level[r, c] = k
                    break


def dilate_keys(depth_bits, index, rho_rows, rho_cols, tile, out_bits, out_index) -> None:
    """Per pixel that holds a point, the nearest point within (2 a + 1) x (2 b + 1) pixels
    around it (ties: the smallest index; empty pixels stay empty) -> out_bits (float32 depth bits), out_index (-1 where none); ``depth_bits``
    is the float32 depth image viewed as uint32. Separable: a horizontal min of half-width
    ``b`` (the tile's ``rho_cols`` at the pixel), then a vertical min of half-width ``a`` (the
    tile's ``rho_rows``) over those rows."""
    horiz = np.empty(depth_bits.shape, np.uint64)
    run_chunks(_dilate_rows, depth_bits.shape[0], depth_bits, index, rho_cols, int(tile), horiz)
    run_chunks(_dilate_cols, depth_bits.shape[0], horiz, index, rho_rows, int(tile), out_bits, out_index)


@njit(cache=True, nogil=True)
def _dilate_rows(lo, hi, depth_bits, index, rho_cols, tile, horiz):
    h, w = depth_bits.shape
    for r in range(lo, hi):
        key = np.empty(w, np.uint64)
        for c in range(w):
            i = index[r, c]
            key[c] = (np.uint64(depth_bits[r, c]) << _SHIFT) | np.uint64(i) if i >= 0 else EMPTY_KEY
        for c in range(w):
            b = rho_cols[r // tile, c // tile]
            best = key[c]
            for cc in range(max(0, c - b), min(w, c + b + 1)):
                best = min(best, key[cc])
            horiz[r, c] = best


@njit(cache=True, nogil=True)
def _dilate_cols(lo, hi, horiz, index, rho_rows, tile, out_bits, out_index):
    h, w = horiz.shape
    for r in range(lo, hi):
        for c in range(w):
            if index[r, c] < 0:                     # only pixels that hold a point are looked up
                out_bits[r, c] = _INF_BITS
                out_index[r, c] = -1
                continue
            a = rho_rows[r // tile, c // tile]
            best = horiz[r, c]
            for rr in range(max(0, r - a), min(h, r + a + 1)):
                best = min(best, horiz[rr, c])
            if best == EMPTY_KEY:
                out_bits[r, c] = _INF_BITS
                out_index[r, c] = -1
            else:
                out_bits[r, c] = np.uint32(best >> _SHIFT)
                out_index[r, c] = np.int64(best & _LOW32)
