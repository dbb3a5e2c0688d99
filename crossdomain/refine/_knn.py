"""Compiled exact k-nearest-neighbour search on the Z-ordered cells of :mod:`._grid`.

Per cell, the points of its 3x3x3 block are copied into one buffer; per point, the candidates
within the *safe* radius (the distance to the block's boundary) are kept and, when at least k,
the k nearest of them picked by a counting sort on squared distance (:func:`_select`): they
are exact, nothing outside the block can be nearer. Cells whose block holds many points are
split into their 8 children (dense parts of a scan get small cells); a point a small cell
cannot certify tries its parent's block, then rings widen around the top cell, then cells
8x, 64x, ... wider, then cKDTree (far outliers). A child's neighbours are the children of its
parent's, so only the top level is hashed.

Why not cKDTree: on 1M surface points on 2 cores ``cKDTree`` (build + ``query(k=20,
workers=-1)``) took 6.2x as long as this grid, nanoflann (pgeof) 5.6x on shuffled and 1.3x on
spatially sorted input (``benchmarks/refine.py``, docs/refine.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crossdomain._threads import run_chunks
from crossdomain.refine._grid import MIN_CHUNK, _find, _morton


@njit(cache=True)
def _before(d, j, bd, bi, q, rows):
    """Whether (d, j) goes before entry q of a best list: nearer, or as near with a lower input row."""
    return bd[q] > d or (bd[q] == d and rows[bi[q]] > rows[j])


@njit(cache=True)
def _insert(d, j, bd, bi, nfound, k, rows):
    """Insert (d, j) into the best list, ascending by (distance, input row ``rows[j]``);
    returns the new count. With a full list the caller has checked that (d, j) beats the last."""
    if nfound < k:
        q = nfound
        nfound += 1
    else:
        q = k - 1
    while q > 1 and _before(d, j, bd, bi, q - 1, rows):  # slot 0 holds the point itself
        bd[q] = bd[q - 1]
        bi[q] = bi[q - 1]
        q -= 1
    bd[q] = d
    bi[q] = j
    return nfound


@njit(cache=True)
def _scan(ps, i, x, y, z, s, e, bd, bi, nfound, k, rows):
    """Insertion top-k of point i (coordinates x, y, z in the frame of ``ps``) over rows s:e."""
    for j in range(s, e):
        if j == i:
            continue
        dx = ps[j, 0] - x
        dy = ps[j, 1] - y
        dz = ps[j, 2] - z
        d = dx * dx + dy * dy + dz * dz
        if nfound < k or _before(d, j, bd, bi, k - 1, rows):
            nfound = _insert(d, j, bd, bi, nfound, k, rows)
    return nfound


@njit(cache=True)
def _box_d2(x, y, z, a, b, c, h, tol):
    """Squared distance from local (x, y, z) to cell (a, b, c) of side h, less ``tol`` a side."""
    ex = max(a * h - x - tol, 0.0, x - (a + 1) * h - tol)
    ey = max(b * h - y - tol, 0.0, y - (b + 1) * h - tol)
    ez = max(c * h - z - tol, 0.0, z - (c + 1) * h - tol)
    return ex * ex + ey * ey + ez * ez


@njit(cache=True)
def _safe2(x, y, z, a, b, c, ring, h, tol):
    """Squared radius around local (x, y, z) certified by the cells within Chebyshev distance
    ``ring`` of its cell (a, b, c): its distance to their boundary, less ``tol`` (the local
    frame's rounding against the caller's) and a relative 1e-12 (cells come from a rounded x / h)."""
    safe = min(x - (a - ring) * h, (a + ring + 1) * h - x, y - (b - ring) * h,
               (b + ring + 1) * h - y, z - (c - ring) * h, (c + ring + 1) * h - z) - tol
    return safe * safe * (1.0 - 1e-12) if safe > 0.0 else -1.0


#: The selection of a point first takes the candidates within this times the previous
#: point's squared k-th distance (1.2² in distance), where k of them usually lie.
GUESS_WIDEN = 1.44

#: Buckets of the selection in :func:`knn_kernel` (squared distances in [0, safe²]).
SELECT_BUCKETS = 64


@njit(cache=True)
def _scan_shell(ps, i, origin, tol, a, b, c, ring, h, keys, table, bits, start, bd, bi, nfound, k, rows):
    """Insertion top-k over the cells of the shell at Chebyshev distance ``ring`` around cell
    (a, b, c) of side h, skipping cells farther than the current k-th distance (a cell as far
    may hold a point of lower row at that distance, so it is scanned)."""
    x = ps[i, 0] - origin[0]
    y = ps[i, 1] - origin[1]
    z = ps[i, 2] - origin[2]
    for da in range(-ring, ring + 1):
        for db in range(-ring, ring + 1):
            edge = da == -ring or da == ring or db == -ring or db == ring
            dc = -ring
            while dc <= ring:
                ca = a + da
                cb = b + db
                cc = c + dc
                if ca >= 0 and cb >= 0 and cc >= 0 and (nfound < k or _box_d2(x, y, z, ca, cb, cc, h, tol) <= bd[k - 1]):
                    cj = _find(_morton(ca, cb, cc), keys, table, bits)
                    if cj >= 0:
                        nfound = _scan(ps, i, ps[i, 0], ps[i, 1], ps[i, 2], start[cj], start[cj + 1], bd, bi,
                                       nfound, k, rows)
                dc += 1 if edge else 2 * ring
    return nfound


@njit(cache=True)
def _ring_search(ps, i, origin, tol, a, b, c, h, k, rs, re, nr, max_ring, keys, table, bits, start, bd, bi, rows):
    """Insertion top-k over the 3x3x3 block (slices ``rs``/``re``), widened ring by ring until
    certified; returns (count found, still pending)."""
    bd[0] = 0.0
    bi[0] = i
    nfound = np.int64(1)
    for r in range(nr):
        nfound = _scan(ps, i, ps[i, 0], ps[i, 1], ps[i, 2], rs[r], re[r], bd, bi, nfound, k, rows)
    x = ps[i, 0] - origin[0]
    y = ps[i, 1] - origin[1]
    z = ps[i, 2] - origin[2]
    ring = 1
    while True:
        if nfound == k and bd[k - 1] <= _safe2(x, y, z, a, b, c, ring, h, tol):
            return nfound, False
        ring += 1
        if ring > max_ring:
            return nfound, True
        nfound = _scan_shell(ps, i, origin, tol, a, b, c, ring, h, keys, table, bits, start, bd, bi, nfound, k,
                             rows)


@njit(cache=True)
def _select(fd, fj, cnt, k, i, t2, fb, hist, sd, sj, rows):
    """The k smallest of ``fd[:cnt]`` (all <= t2, point ``i`` among them) into ``sd``/``sj``,
    ascending by (distance, input row ``rows[j]``), point ``i`` first.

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
            if sj[u] != i and k > 1 and (nf < k or _before(sd[u], sj[u], fd, fj, k - 1, rows)):
                nf = _insert(sd[u], sj[u], fd, fj, nf, k, rows)
        for u in range(k):
            sd[u] = fd[u]
            sj[u] = fj[u]
        return
    for u in range(1, acc):
        dv = sd[u]
        jv = sj[u]
        v = u
        while v > 0 and (sd[v - 1] > dv or (sd[v - 1] == dv and rows[sj[v - 1]] > rows[jv])):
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
def _compact(sd, cj, m, t2, fd, fj):
    """Branch-free: the candidates of ``sd[:m]`` within ``t2`` into ``fd``/``fj``; their count."""
    cnt = np.int64(0)
    for j in range(m):
        d = sd[j]
        fd[cnt] = d
        fj[cnt] = cj[j]
        cnt += d <= t2
    return cnt


@njit(cache=True)
def _fast(x, y, z, xl, yl, zl, tol, guess2, i, cx, cy, cz, cj, m, a, b, c, h, k, fd, fj, fb, hist, sd, sj, rows,
          out_rank, out_dist):
    """Point ``i`` at (x, y, z), local (xl, yl, zl), against the gathered 3x3x3 block
    (``cx..cj[:m]``) of its cell (a, b, c) of side h: the squared k-th distance and the row
    written when k candidates lie within the safe radius, else -1.

    ``guess2`` is a guess of the squared k-th distance (the previous point's, widened): the
    selection first takes only the candidates within it, which is exact whenever k of them
    are (all points within it lie in the block), and falls back to the safe radius.
    """
    t2 = _safe2(xl, yl, zl, a, b, c, 1, h, tol)
    for j in range(m):  # all distances first (a loop the compiler vectorises), into sd as scratch
        dx = cx[j] - x
        dy = cy[j] - y
        dz = cz[j] - z
        sd[j] = dx * dx + dy * dy + dz * dz
    tt = min(t2, guess2)
    cnt = _compact(sd, cj, m, tt, fd, fj)
    if cnt < k and tt < t2:
        tt = t2
        cnt = _compact(sd, cj, m, tt, fd, fj)
    if cnt < k:
        return -1.0
    _select(fd, fj, cnt, k, i, tt, fb, hist, sd, sj, rows)
    for u in range(k):
        out_rank[i, u] = sj[u]
    if out_dist.shape[0]:  # (0, k): the caller needs no distances
        for u in range(k):
            out_dist[i, u] = np.sqrt(sd[u])
    return sd[k - 1]


@njit(cache=True, nogil=True)
def _child_table_range(lo, hi, parent_keys_start, child_keys, out):
    for p in range(lo, hi):
        for c in range(parent_keys_start[p], parent_keys_start[p + 1]):
            out[p * 8 + np.int64(child_keys[c] & np.uint64(7))] = c


def child_table(parent_keys_start: np.ndarray, child_keys: np.ndarray) -> np.ndarray:
    """(C_parent * 8,) int32: the child cell in each octant (``child key & 7``) of every parent
    cell, -1 where empty; ``parent_keys_start`` (C_parent + 1,) first child of each parent."""
    npar = parent_keys_start.shape[0] - 1
    out = np.full(npar * 8, -1, np.int32)
    run_chunks(_child_table_range, npar, parent_keys_start, child_keys, out, min_chunk=MIN_CHUNK)
    return out


def knn_kernel(ps, origin, tol, rows, h0, start_all, so, child_all, co, keys_top, table_top, bits_top, k, max_ring,
               descend, out_rank, out_dist, pending) -> None:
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

    Distances are taken in the caller's frame (``ps`` are the caller's coordinates in Z
    order), cells in the local one (``ps - origin``), so a subset of the points (a tile) gets
    the same distances bit for bit; ``tol`` (metres) covers the local frame's rounding. Equal
    distances are ordered by the caller's row ``rows[t]`` (the Z-sort permutation).
    """
    top = so.shape[0] - 2
    ncell_top = int(so[top + 1] - so[top]) - 1
    run_chunks(_knn_cells, ncell_top, ps, origin, float(tol), rows, float(h0), start_all, so, child_all, co, keys_top,
               table_top, int(bits_top), int(k), int(max_ring), int(descend), out_rank, out_dist, pending, min_chunk=64)


@njit(cache=True, nogil=True)
def _knn_cells(first_cell, end_cell, ps, origin, tol, rows, h0, start_all, so, child_all, co, keys_top, table_top, bits_top, k,
               max_ring, descend, out_rank, out_dist, pending):
    """:func:`knn_kernel` for the top cells ``first_cell:end_cell``."""
    nlev = so.shape[0] - 1
    top = nlev - 1
    start_top = start_all[so[top]:so[top + 1]]
    inv0 = 1.0 / h0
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
    for ct in range(first_cell, end_cell):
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
            a = np.int64((ps[s0, 0] - origin[0]) * inv0) >> lv  # as _grid.cell_codes
            b = np.int64((ps[s0, 1] - origin[1]) * inv0) >> lv
            c = np.int64((ps[s0, 2] - origin[2]) * inv0) >> lv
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
            guess2 = np.inf
            for i in range(s0, e0):
                x = ps[i, 0]
                y = ps[i, 1]
                z = ps[i, 2]
                xl = x - origin[0]
                yl = y - origin[1]
                zl = z - origin[2]
                kth2 = -1.0
                u = lv
                while kth2 < 0.0 and u <= top:
                    kth2 = _fast(x, y, z, xl, yl, zl, tol, guess2, i, cx[u], cy[u], cz[u], cj[u], mm[u], la[u], lb[u],
                                 lc[u], h0 * (1 << u), k, fd, fj, fb, hist, sd, sj, rows, out_rank, out_dist)
                    u += 1
                done = kth2 >= 0.0
                if done:
                    guess2 = GUESS_WIDEN * kth2 if kth2 > 0.0 else np.inf  # the next point's, in the same cell
                    pending[i] = False
                    continue
                nfound, still = _ring_search(ps, i, origin, tol, la[top], lb[top], lc[top], h0 * (1 << top), k,
                                             rs[top], re[top], nr[top], max_ring, keys_top, table_top, bits_top,
                                             start_top, bd, bi, rows)
                pending[i] = still
                _write_row(out_rank, out_dist, i, bd, bi, nfound)


@njit(cache=True, nogil=True)
def _knn_points_range(lo, hi, ps, origin, tol, rows, queries, start, keys, table, bits, inv_h, h, shift, k,
                      max_ring, out_rank, out_dist, pending):
    side = np.float64(1 << shift) * h
    for qi in range(lo, hi):
        i = queries[qi]
        x = ps[i, 0] - origin[0]
        y = ps[i, 1] - origin[1]
        z = ps[i, 2] - origin[2]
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
            nfound = _scan_shell(ps, i, origin, tol, a, b, c, ring, side, keys, table, bits, start, bd, bi, nfound, k,
                                 rows)
            if nfound == k and bd[k - 1] <= _safe2(x, y, z, a, b, c, ring, side, tol):
                pending[qi] = False
                break
        _write_row(out_rank, out_dist, i, bd, bi, nfound)


def knn_points_kernel(ps, origin, tol, rows, queries, start, keys, table, bits, inv_h, h, shift, k, max_ring,
                      out_rank, out_dist, pending) -> None:
    """k nearest neighbours of the sorted points ``queries`` on a coarser grid.

    The coarse cells are the fine cells of side ``h`` grouped ``2**shift`` to a side (their
    Morton codes are the fine codes shifted right by ``3 * shift``, so the fine sort order
    serves them). Rings 0..``max_ring`` are scanned with box pruning; ``pending`` marks
    queries still not certified. Frames, ties and outputs as :func:`knn_kernel`.
    """
    run_chunks(_knn_points_range, queries.shape[0], ps, origin, float(tol), rows, queries, start, keys, table, int(bits), float(inv_h),
               float(h), int(shift), int(k), int(max_ring), out_rank, out_dist, pending, min_chunk=256)


@njit(cache=True, nogil=True)
def _unsort_rows_range(lo, hi, ranks, dist, order, out_idx, out_dist):
    for t in range(lo, hi):
        row = order[t]
        for q in range(ranks.shape[1]):
            j = ranks[t, q]
            out_idx[row, q] = order[j] if j >= 0 else -1
            out_dist[row, q] = dist[t, q]


def unsort_rows(ranks: np.ndarray, dist: np.ndarray, order: np.ndarray, out_idx: np.ndarray,
                out_dist: np.ndarray) -> None:
    """Caller-order rows of a sorted kNN graph: row ``order[t]`` gets ``order[ranks[t]]``."""
    run_chunks(_unsort_rows_range, order.shape[0], ranks, dist, order, out_idx, out_dist, min_chunk=MIN_CHUNK)
