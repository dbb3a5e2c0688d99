"""The per-point kernels of :func:`crossdomain.transfer.visibility.votes_against`: one pass over
the points that decides visibility and reads each point's label and weight, and the per-pixel
records its margin and crease tests read (the rule: :mod:`crossdomain.transfer.visibility`)."""

from __future__ import annotations

import numba
import numpy as np

from crossdomain._prefetch import prefetch_read
from crossdomain._threads import run_chunks

#: Half-width in pixels of the crease test's window (at least; the silhouette margin where larger).
CREASE_PX = 2
#: Smallest angle between the normals of two surfaces that meet at a crease (module docstring of
#: :mod:`crossdomain.transfer.visibility`).
CREASE_DEG = 60.0
COS_CREASE = float(np.cos(np.deg2rad(CREASE_DEG)))

RECORD = 8   # float32 per pixel: depth, normal spread, normal (3), position (3)
#: Points between a prefetch and its use (the per-pixel reads of the next points are in flight
#: while this one is tested).
AHEAD = 16
#: Fewest deferred points a thread of the second pass takes.
SECOND_PASS_CHUNK = 16384


def _pixel_records(depth0, margin, closed, index0, zpoints, znormals, centre):
    """What the per-point pass reads at a point's canvas pixel, in two images.

    ``hot`` (H, W, 2) float32, read for every point in the image: 0 the enclosed-hole depth
    ``closed``; 1 the nearest depth within :data:`CREASE_PX` pixels and the margin depth
    ``margin`` at the pixel (a point with nothing nearer there skips the scan).

    ``rec`` (H, W, 8) float32, read only where the depth test may pass, and over the scan's
    window: 0 the radius-0 depth ``depth0``; 1 the normal spread (:func:`_normal_spread_rows`);
    2-4 the normal of the pixel's radius-0 winner (``index0`` rows of ``zpoints`` /
    ``znormals``) turned to face the camera ``centre``; 5-7 the winner's position minus
    ``centre`` (float32: micrometres at survey distances, against tolerances of centimetres).

    One record is half a cache line, so one miss per pixel. The split keeps the image read for
    every point small enough for the last-level cache (18 MB at 1080p with the guard band, against
    73 MB of records); :func:`visible_votes` prefetches both (measurements: docs/transfer.md,
    "Cost").
    """
    h, w = index0.shape
    rec = np.empty((h, w, RECORD), np.float32)
    run_chunks(_winner_rows, h, depth0, index0, zpoints, znormals, centre, rec)
    run_chunks(_normal_spread_rows, h, rec, depth0, CREASE_PX)
    hot = np.empty((h, w, 2), np.float32)
    hot[:, :, 0] = closed
    hot[:, :, 1] = _ring_min(depth0, margin, CREASE_PX)
    return hot, rec


@numba.njit(cache=True, nogil=True)
def _winner_rows(lo, hi, depth0, index0, zpoints, znormals, centre, rec):  # pragma: no cover
    """Record fields 0 and 2-7 of rows lo..hi (zeros where no point won the pixel); the winners'
    rows are prefetched a few pixels ahead (they lie anywhere in the cloud)."""
    w = index0.shape[1]
    for r in range(lo, hi):
        for c in range(w):
            if c + AHEAD < w:
                jn = index0[r, c + AHEAD]
                if jn >= 0:
                    prefetch_read(zpoints, jn, 0)
                    prefetch_read(znormals, jn, 0)
            rec[r, c, 0] = depth0[r, c]
            j = index0[r, c]
            if j < 0:
                for k in range(1, RECORD):
                    rec[r, c, k] = 0.0
                continue
            side = (znormals[j, 0] * (centre[0] - zpoints[j, 0]) + znormals[j, 1] * (centre[1] - zpoints[j, 1])
                    + znormals[j, 2] * (centre[2] - zpoints[j, 2]))
            sign = np.float32(1.0) if side >= 0 else np.float32(-1.0)
            rec[r, c, 1] = 0.0
            for k in range(3):
                rec[r, c, 2 + k] = sign * znormals[j, k]
                rec[r, c, 5 + k] = zpoints[j, k] - centre[k]


@numba.njit(cache=True, nogil=True)
def _normal_spread_rows(lo, hi, rec, depth0, k):  # pragma: no cover
    """Record field 1: the smallest ``|n . m|`` between the winner normal ``n`` of each pixel and
    the winner normals ``m`` within ``k`` pixels (0 where the pixel has no winner; pixels
    without a winner around it do not count)."""
    h, w = depth0.shape
    for r in range(lo, hi):
        for c in range(w):
            if not depth0[r, c] < np.inf:
                rec[r, c, 1] = 0.0
                continue
            lowest = np.float32(1.0)
            for rr in range(max(0, r - k), min(h, r + k + 1)):
                for cc in range(max(0, c - k), min(w, c + k + 1)):
                    if depth0[rr, cc] < np.inf:
                        dot = abs(rec[r, c, 2] * rec[rr, cc, 2] + rec[r, c, 3] * rec[rr, cc, 3]
                                  + rec[r, c, 4] * rec[rr, cc, 4])
                        lowest = min(lowest, dot)
            rec[r, c, 1] = lowest


def _ring_min(depth0, margin, k):
    """(H, W) float32: the minimum of ``depth0`` over the (2k + 1) x (2k + 1) pixels around each
    pixel and of ``margin`` at the pixel."""
    horiz = np.empty_like(depth0)
    out = np.empty_like(depth0)
    run_chunks(_ring_min_rows, depth0.shape[0], depth0, k, horiz)
    run_chunks(_ring_min_cols, depth0.shape[0], horiz, margin, k, out)
    return out


@numba.njit(cache=True, nogil=True)
def _ring_min_rows(lo, hi, depth0, k, horiz):  # pragma: no cover
    w = depth0.shape[1]
    for r in range(lo, hi):
        row = depth0[r]
        out = horiz[r]
        out[:] = row
        for t in range(1, k + 1):
            for c in range(w - t):
                out[c] = min(out[c], row[c + t])
            for c in range(t, w):
                out[c] = min(out[c], row[c - t])


@numba.njit(cache=True, nogil=True)
def _ring_min_cols(lo, hi, horiz, margin, k, out):  # pragma: no cover
    h, w = horiz.shape
    for r in range(lo, hi):
        o = out[r]
        o[:] = margin[r]
        for rr in range(max(0, r - k), min(h, r + k + 1)):
            src = horiz[rr]
            for c in range(w):
                o[c] = min(o[c], src[c])


def visible_votes(points, rows, cols, depth, valid, closed, zdepth, zindex, rho_rows, rho_cols, off, test,
                  track, hot, rec, label_image, conf, normals, znormals, centre, rho, tile, px_m, ortho, slope, abs_tol,
                  rel_tol, cos_same, max_slope, incidence_weighting, distance_scale):
    """Visibility (the depth test with the slope allowance and the margin scan, or the tracks),
    label and weight of every point; returns (rows, labels, weights) of the visible points in
    row order.

    Two passes. The first (:func:`_first_pass`) decides every point that its pixel's depths
    settle and defers the others: with the margin scan, the points that the slope allowance may
    let through or that have a nearer depth within the margin or crease window. Those read the
    point's normal and the per-pixel records, so the second (:func:`_second_pass`) takes them in
    row order with those reads prefetched; a single pass mixed them with the cheap points, and
    their reads were not in flight in time. The output buffers are NumPy's, which asks the
    kernel for huge pages: arrays allocated in the kernels fault in every 4 KiB page, 20-40
    thousand faults a view at 10M points (0.07-0.1 s of system time on the 2-core machine). The
    second pass's visible points are merged into the first's in place, and the results are
    views of the buffers.
    """
    n = rows.shape[0]
    scan_all = hot.shape[0] > 0   # the records exist: the coverage rule with normals
    idx = np.empty(n, np.int64)
    labels = np.empty(n, np.int32)
    weights = np.empty(n, np.float64)
    later = np.empty(n if scan_all else 0, np.int64)
    m, nl = _first_pass(points, rows, cols, depth, valid, closed, zdepth, zindex, scan_all, off, test, track, hot,
                        label_image, conf, normals, znormals, centre, rho, tile, px_m, ortho, slope, abs_tol,
                        rel_tol, cos_same, max_slope, incidence_weighting, distance_scale, idx, labels, weights, later)
    if nl:
        labels2 = np.empty(nl, np.int32)
        weights2 = np.empty(nl, np.float64)
        segments = np.array(run_chunks(_second_pass, nl, points, rows, cols, depth, off, hot, rec, label_image, conf,
                                       normals, centre, rho_rows, rho_cols, tile, px_m, ortho, abs_tol, rel_tol,
                                       max_slope, incidence_weighting, distance_scale, later, labels2, weights2,
                                       min_chunk=SECOND_PASS_CHUNK), np.int64).reshape(-1, 2)
        m = _merge_back(idx, labels, weights, m, later, labels2, weights2, segments)
    # views of the buffers: only their first m entries were ever touched, so only those hold
    # memory, and a copy would fault in as many new pages
    return idx[:m], labels[:m], weights[:m]


@numba.njit(cache=True, nogil=True)
def _first_pass(points, rows, cols, depth, valid, closed, zdepth, zindex, scan_all, off, test, track, hot, label_image,
                conf, normals, znormals, centre, rho, tile, px_m, ortho, slope, abs_tol, rel_tol,
                cos_same, max_slope, incidence_weighting, distance_scale, idx, out_labels, out_weights,
                later):  # pragma: no cover
    """The first pass of :func:`visible_votes`: the visible points it settles into ``idx``,
    ``out_labels``, ``out_weights``, the deferred ones into ``later``; returns their counts."""
    n = rows.shape[0]
    has_normals = normals.shape[0] == n
    has_conf = conf.shape[0] > 0
    has_track = track.shape[0] == n
    has_closed = closed.shape[0] > 0
    m = nl = 0
    for i in range(n):
        j = i + AHEAD
        if j < n and valid[j]:
            rj, cj = rows[j] + off, cols[j] + off
            if scan_all:
                prefetch_read(hot, rj, cj)
            elif test:
                prefetch_read(zdepth, rj, cj)
                if has_closed:
                    prefetch_read(closed, rj, cj)
                if has_normals:
                    prefetch_read(zindex, rj, cj)
            prefetch_read(label_image, rj - off, cj - off)
        if not valid[i]:
            continue
        r, c = rows[i] + off, cols[i] + off  # z-buffer (canvas) pixel; the label image's is (r, c) - off
        d = np.float64(depth[i])
        seen = has_track and track[i]
        cos_inc = 1.0
        if scan_all and not seen:
            tol = abs_tol + rel_tol * d
            if d > hot[r, c, 0] + tol + (px_m if ortho else d * px_m) * max_slope:
                continue   # behind the enclosing surface by more than any slope allowance
            if d > hot[r, c, 0] + tol or hot[r, c, 1] < d - tol:
                later[nl] = i
                nl += 1
                continue
            seen = True
            if incidence_weighting:
                cos_inc = _cos_incidence(points, normals, centre, i)
        else:
            if test and not seen:
                # the depth test against the splatted (fixed radius) or dilated (coverage rule
                # without normals) z-buffer, with the slope allowance; the pixel's winner and the
                # incidence only where the allowance can decide (most hidden points lie beyond it)
                tol = abs_tol + rel_tol * d
                radius = rho[r // tile, c // tile]
                seen = d <= zdepth[r, c] + tol
                if not seen and radius > 0:
                    pixel = px_m if ortho else d * px_m
                    if has_normals:
                        w = zindex[r, c]
                        if w >= 0 and d <= zdepth[r, c] + tol + radius * pixel * max_slope:
                            same = abs(znormals[w, 0] * normals[i, 0] + znormals[w, 1] * normals[i, 1]
                                       + znormals[w, 2] * normals[i, 2])
                            if same >= cos_same:
                                cos_inc = _cos_incidence(points, normals, centre, i)
                                tan = max_slope
                                if cos_inc > 0:
                                    tan = min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc, max_slope)
                                seen = d <= zdepth[r, c] + tol + radius * pixel * tan
                    else:
                        seen = d <= zdepth[r, c] + tol + radius * pixel * slope
                if has_closed and seen:
                    seen = d <= closed[r, c] + tol
            if seen and has_normals and incidence_weighting:
                cos_inc = _cos_incidence(points, normals, centre, i)
        if not seen:
            continue
        idx[m] = i
        out_labels[m] = label_image[r - off, c - off]
        out_weights[m] = _weight(conf, has_conf, r - off, c - off, incidence_weighting, cos_inc, d, distance_scale)
        m += 1
    return m, nl


@numba.njit(cache=True, nogil=True)
def _second_pass(lo, hi, points, rows, cols, depth, off, hot, rec, label_image, conf, normals, centre, rho_rows,
                 rho_cols, tile, px_m, ortho, abs_tol, rel_tol, max_slope, incidence_weighting, distance_scale, later,
                 labels2, weights2):  # pragma: no cover
    """The second pass of :func:`visible_votes` over the deferred rows ``later[lo:hi]``: the
    visible ones overwrite the start of that range in order, their labels and weights go to the
    same places of ``labels2``, ``weights2``; returns ``lo`` and their count."""
    has_conf = conf.shape[0] > 0
    m2 = lo
    for k in range(lo, hi):
        if k + AHEAD < hi:
            j = later[k + AHEAD]
            rj, cj = rows[j] + off, cols[j] + off
            prefetch_read(rec, rj, cj)
            prefetch_read(points, j, 0)
            prefetch_read(normals, j, 0)
            prefetch_read(label_image, rj - off, cj - off)
        i = later[k]
        r, c = rows[i] + off, cols[i] + off
        d = np.float64(depth[i])
        seen, cos_inc = _scan_seen(points, normals, hot, rec, rho_rows, rho_cols, tile, centre, i, r, c, d, px_m,
                                   ortho, abs_tol, rel_tol, max_slope, incidence_weighting)
        if not seen:
            continue
        later[m2] = i   # in place: m2 <= k
        labels2[m2] = label_image[r - off, c - off]
        weights2[m2] = _weight(conf, has_conf, r - off, c - off, incidence_weighting, cos_inc, d, distance_scale)
        m2 += 1
    return lo, m2 - lo


@numba.njit(cache=True, nogil=True)
def _merge_back(idx, labels, weights, m, idx2, labels2, weights2, segments):  # pragma: no cover
    """Merge in row order, in place, the first ``m`` entries of ``idx``, ``labels``, ``weights``
    with the entries ``lo:lo + k`` of ``idx2``, ``labels2``, ``weights2`` for each ``(lo, k)``
    row of ``segments`` (each segment and the segments in turn in row order); returns the merged
    count. Filled from the back: the write position stays above every entry not yet read."""
    total = m
    for s in range(segments.shape[0]):
        total += segments[s, 1]
    t = total - 1
    p = m - 1
    s = segments.shape[0] - 1
    q = segments[s, 0] + segments[s, 1] - 1
    while t > p:
        while q < segments[s, 0]:   # the segment is used up (or empty): the one before
            s -= 1
            q = segments[s, 0] + segments[s, 1] - 1
        if p >= 0 and idx[p] > idx2[q]:
            idx[t], labels[t], weights[t] = idx[p], labels[p], weights[p]
            p -= 1
        else:
            idx[t], labels[t], weights[t] = idx2[q], labels2[q], weights2[q]
            q -= 1
        t -= 1
    return total


@numba.njit(cache=True, nogil=True, inline="always")
def _weight(conf, has_conf, r, c, incidence_weighting, cos_inc, d, distance_scale):  # pragma: no cover
    weight = 1.0
    if has_conf:
        weight *= min(max(np.float64(conf[r, c]), 0.0), 1.0)
    if incidence_weighting:
        weight *= cos_inc
    if distance_scale > 0:
        weight /= 1.0 + (d / distance_scale) ** 2
    return weight


@numba.njit(cache=True, nogil=True, inline="always")
def _scan_seen(points, normals, hot, rec, rho_rows, rho_cols, tile, centre, i, r, c, d, px_m, ortho, abs_tol,
               rel_tol, max_slope, incidence_weighting):  # pragma: no cover
    """(visible, |cos incidence|) of a point the first pass of :func:`visible_votes` deferred:
    the own-pixel slope allowance, then the margin scan. The cosine is -1 where no test needed
    it and ``incidence_weighting`` is False."""
    tol = abs_tol + rel_tol * d
    pixel = px_m if ortho else d * px_m
    # the incidence only where a test needs it (two square roots and two divisions on the chain
    # that decides the point): most points that the enclosing depth lets through need none
    cos_inc, tan = -1.0, 0.0
    # an enclosed pixel holds the enclosing surface's depth; elsewhere the pixel's own winner is
    # tested as the margin's points are (the point's own surface at a grazing angle puts several
    # points in one pixel)
    seen = d <= hot[r, c, 0] + tol
    if not seen:
        cos_inc, tan = _incidence(points, normals, centre, i, max_slope)
        seen = cos_inc > 0 and d <= hot[r, c, 0] + tol + pixel * tan and hot[r, c, 0] >= rec[r, c, 0]
    if seen and hot[r, c, 1] < d - tol:  # a nearer point within the margin or the crease ring
        a, b = rho_rows[r // tile, c // tile], rho_cols[r // tile, c // tile]
        # a crease needs a winner within the window whose normal is more than CREASE_DEG from
        # the point's: impossible when the point's angle to its pixel's winner plus the window's
        # spread about that winner stays below it (angles between lines obey the triangle
        # inequality); 1e-4 in cosine keeps float32 rounding on the safe side
        crease = a > CREASE_PX or b > CREASE_PX
        if not crease:
            ca = min(abs(rec[r, c, 2] * normals[i, 0] + rec[r, c, 3] * normals[i, 1]
                         + rec[r, c, 4] * normals[i, 2]), 1.0)
            cw = np.float64(rec[r, c, 1])
            crease = ca * cw - np.sqrt(max(1.0 - ca * ca, 0.0)) * np.sqrt(max(1.0 - cw * cw, 0.0)) \
                <= COS_CREASE + 1e-4
        if crease and cos_inc < 0:
            cos_inc, tan = _incidence(points, normals, centre, i, max_slope)
        seen = _margin_clear(points, normals, rec, centre, i, r, c, d, tol, a, b, pixel * tan, crease)
    if seen and cos_inc < 0 and incidence_weighting:
        cos_inc = _cos_incidence(points, normals, centre, i)
    return seen, cos_inc


@numba.njit(cache=True, nogil=True, inline="always")
def _incidence(points, normals, centre, i, max_slope):  # pragma: no cover
    """(|cos|, tan) of point ``i``'s incidence (:func:`_cos_incidence`), tan capped at
    ``max_slope`` and 0 where the cosine is 0."""
    cos_inc = _cos_incidence(points, normals, centre, i)
    tan = 0.0
    if cos_inc > 0:
        tan = min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc, max_slope)
    return cos_inc, tan


@numba.njit(cache=True, nogil=True, inline="always")
def _cos_incidence(points, normals, centre, i):  # pragma: no cover
    """|cos| of the angle between the ray from ``centre`` to point ``i`` and its normal (1 at the centre)."""
    rx = points[i, 0] - centre[0]
    ry = points[i, 1] - centre[1]
    rz = points[i, 2] - centre[2]
    norm = np.sqrt(rx * rx + ry * ry + rz * rz)
    if norm > 1e-12:
        return abs(rx * normals[i, 0] + ry * normals[i, 1] + rz * normals[i, 2]) / norm
    return 1.0


@numba.njit(cache=True, nogil=True, inline="always")
def _margin_clear(points, normals, rec, centre, i, r, c, d, tol, a, b, reach,
                  crease):  # pragma: no cover
    """True when no point ``q`` of the radius-0 z-buffer ``depth0`` (their
    :func:`_pixel_records` ``rec``) near canvas pixel
    (r, c) lies on a nearer surface than point ``i`` (depth ``d``, module docstring). ``q`` hides
    the point when it is nearer in depth by more than ``tol`` and either (tangent-plane test,
    within ``a`` rows and ``b`` columns) lies in front of the point's tangent plane, on the
    camera's side, by more than ``tol``; or (crease test, within ``max(a, CREASE_PX)`` rows and
    ``max(b, CREASE_PX)`` columns) lies no more than ``tol`` behind that plane, no farther in
    front of the point than the point's own surface reaches over that many pixels
    (``tol + (k + 1) reach``, ``k`` the pixel offset, ``reach`` the depth the point's surface
    gains per pixel), has a normal more than ``CREASE_DEG`` from the point's, and the point lies
    behind ``q``'s own tangent plane, away from the camera, by more than ``tol``. ``crease`` False:
    the caller has shown that no winner in the crease window can pass the normal condition, so
    only the tangent-plane test runs."""
    h, w = rec.shape[0], rec.shape[1]
    px, py, pz = points[i, 0] - centre[0], points[i, 1] - centre[1], points[i, 2] - centre[2]
    side = (normals[i, 0] * (centre[0] - points[i, 0]) + normals[i, 1] * (centre[1] - points[i, 1])
            + normals[i, 2] * (centre[2] - points[i, 2]))
    sign = 1.0 if side >= 0 else -1.0
    ca, cb = (max(a, CREASE_PX), max(b, CREASE_PX)) if crease else (a, b)
    for rr in range(max(0, r - ca), min(h, r + ca + 1)):
        for cc in range(max(0, c - cb), min(w, c + cb + 1)):
            if not np.float64(rec[rr, cc, 0]) < d - tol:
                continue
            inside = abs(rr - r) <= a and abs(cc - c) <= b
            # the crease test's conditions are all needed, so the cheap ones go first
            if not inside:
                if d - np.float64(rec[rr, cc, 0]) > tol + (max(abs(rr - r), abs(cc - c)) + 1) * reach:
                    continue
                cross = rec[rr, cc, 2] * normals[i, 0] + rec[rr, cc, 3] * normals[i, 1] \
                    + rec[rr, cc, 4] * normals[i, 2]
                if abs(cross) >= COS_CREASE:
                    continue
            ex = np.float64(rec[rr, cc, 5]) - px
            ey = np.float64(rec[rr, cc, 6]) - py
            ez = np.float64(rec[rr, cc, 7]) - pz
            s = sign * (normals[i, 0] * ex + normals[i, 1] * ey + normals[i, 2] * ez)
            if s > tol and inside:
                return False
            if s < -tol or not crease:
                continue
            if inside:
                if d - np.float64(rec[rr, cc, 0]) > tol + (max(abs(rr - r), abs(cc - c)) + 1) * reach:
                    continue   # farther behind than the point's own surface reaches from there: not a crease
                cross = rec[rr, cc, 2] * normals[i, 0] + rec[rr, cc, 3] * normals[i, 1] \
                    + rec[rr, cc, 4] * normals[i, 2]
                if abs(cross) >= COS_CREASE:
                    continue
            if rec[rr, cc, 2] * ex + rec[rr, cc, 3] * ey + rec[rr, cc, 4] * ez > tol:
                return False
    return True
