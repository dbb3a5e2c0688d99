"""Compiled per-point PCA: neighbourhood covariance and a closed-form 3x3 eigen-decomposition.

Eigenvalues come from the trigonometric solution of the characteristic cubic (Smith 1961),
then the eigenvector of the better separated end of the spectrum from the largest cross product
of two rows of ``C - l I`` and the other two eigenpairs from the 2x2 problem in the plane
normal to it, which keeps full precision near double eigenvalues (lines, discs); tested
against ``numpy.linalg.eigh``. Why not ``eigh``: the NumPy path (gather, covariance, batched
``eigh``) took 8-13 s per 1M points here against 0.3-0.5 s for this kernel, and pgeof's C++
kernel on the same graph 0.3-0.5 s (``benchmarks/refine.py``, stages 2 and 3).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crossdomain._threads import run_chunks

#: Fewest points per thread chunk (below 2x this one thread runs the loop).
MIN_CHUNK = 1 << 13


@njit(cache=True, error_model="numpy")
def _null_vector(r0x, r0y, r0z, r1x, r1y, r1z, r2x, r2y, r2z):
    """Unit vector orthogonal to the three rows (the largest pairwise cross product), and its
    squared norm before normalisation (0 when the rows have rank < 2)."""
    ax = r0y * r1z - r0z * r1y
    ay = r0z * r1x - r0x * r1z
    az = r0x * r1y - r0y * r1x
    bx = r0y * r2z - r0z * r2y
    by = r0z * r2x - r0x * r2z
    bz = r0x * r2y - r0y * r2x
    cx = r1y * r2z - r1z * r2y
    cy = r1z * r2x - r1x * r2z
    cz = r1x * r2y - r1y * r2x
    na = ax * ax + ay * ay + az * az
    nb = bx * bx + by * by + bz * bz
    nc = cx * cx + cy * cy + cz * cz
    if na >= nb and na >= nc:
        vx, vy, vz, nn = ax, ay, az, na
    elif nb >= nc:
        vx, vy, vz, nn = bx, by, bz, nb
    else:
        vx, vy, vz, nn = cx, cy, cz, nc
    if nn > 0.0:
        s = 1.0 / np.sqrt(nn)
        return vx * s, vy * s, vz * s, nn
    return np.nan, np.nan, np.nan, 0.0


@njit(cache=True, error_model="numpy")
def eig3(a00, a01, a02, a11, a12, a22, ux, uy, uz):
    """Eigenvalues l1 >= l2 >= l3 of a symmetric 3x3 matrix and a unit eigenvector of l3.

    The trigonometric eigenvalues are accurate at the end of the spectrum that is well
    separated and only to ~sqrt(eps) at a near-double end. So the eigenvector of the better
    separated end (l1 or l3) is taken from the null space of ``C - l I``, and the other two
    eigenpairs from the 2x2 problem in the plane normal to it (stable formulas). When
    l2 == l3 (a line) the normal is not unique; the one closest to ``u`` (up) is returned.
    When all three are equal the normal is NaN.
    """
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    b00 = a00 - q
    b11 = a11 - q
    b22 = a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    if not p > 0.0:
        return q, q, q, np.nan, np.nan, np.nan
    inv = 1.0 / p
    c00 = b00 * inv
    c11 = b11 * inv
    c22 = b22 * inv
    c01 = a01 * inv
    c02 = a02 * inv
    c12 = a12 * inv
    r = 0.5 * (c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02))
    if r <= -1.0:
        phi = np.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = np.arccos(r) / 3.0
    l1 = q + 2.0 * p * np.cos(phi)
    l3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l2 = 3.0 * q - l1 - l3
    top = l1 - l2 > l2 - l3
    lam = l1 if top else l3
    vx, vy, vz, nn = _null_vector(a00 - lam, a01, a02, a01, a11 - lam, a12, a02, a12, a22 - lam)
    if nn == 0.0:
        return l1, max(l2, 0.0), max(l3, 0.0), np.nan, np.nan, np.nan
    # orthonormal basis (e, f) of the plane normal to v
    if abs(vx) < 0.9:
        ex, ey, ez = 0.0, vz, -vy
    else:
        ex, ey, ez = -vz, 0.0, vx
    s = 1.0 / np.sqrt(ex * ex + ey * ey + ez * ez)
    ex, ey, ez = ex * s, ey * s, ez * s
    fx, fy, fz = vy * ez - vz * ey, vz * ex - vx * ez, vx * ey - vy * ex
    lv = _quad(a00, a01, a02, a11, a12, a22, vx, vy, vz, vx, vy, vz)
    m00 = _quad(a00, a01, a02, a11, a12, a22, ex, ey, ez, ex, ey, ez)
    m11 = _quad(a00, a01, a02, a11, a12, a22, fx, fy, fz, fx, fy, fz)
    m01 = _quad(a00, a01, a02, a11, a12, a22, ex, ey, ez, fx, fy, fz)
    mean = 0.5 * (m00 + m11)
    half = np.hypot(0.5 * (m00 - m11), m01)
    if top:
        l1, l2, l3 = lv, mean + half, mean - half
        if half <= 1e-12 * abs(l1):
            # l2 == l3: the projection of up on the plane normal to the line (any if vertical)
            d = ux * vx + uy * vy + uz * vz
            nx, ny, nz = ux - d * vx, uy - d * vy, uz - d * vz
            if nx * nx + ny * ny + nz * nz < 1e-12:
                nx, ny, nz = ex, ey, ez
        else:
            theta = 0.5 * np.arctan2(2.0 * m01, m00 - m11)  # direction of the larger of the two
            c = np.cos(theta)
            sn = np.sin(theta)
            nx, ny, nz = -sn * ex + c * fx, -sn * ey + c * fy, -sn * ez + c * fz
    else:
        l1, l2, l3 = mean + half, mean - half, lv
        nx, ny, nz = vx, vy, vz
    s = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
    return l1, max(l2, 0.0), max(l3, 0.0), nx * s, ny * s, nz * s


@njit(cache=True, error_model="numpy")
def _quad(a00, a01, a02, a11, a12, a22, x0, x1, x2, y0, y1, y2):
    """x^T A y for the symmetric A."""
    return (x0 * (a00 * y0 + a01 * y1 + a02 * y2) + x1 * (a01 * y0 + a11 * y1 + a12 * y2)
            + x2 * (a02 * y0 + a12 * y1 + a22 * y2))


#: Rows of the ``features`` block the kernels fill (the scalar features of compute_features).
FEATURE_ROWS = ("verticality", "linearity", "planarity", "sphericity", "anisotropy", "curvature",
                "surface_variation", "omnivariance", "eigenentropy")


@njit(cache=True, error_model="numpy")
def ratios(l1, l2, l3, out, col):
    """Write the eigenvalue features (FEATURE_ROWS[1:]) of l1 >= l2 >= l3 into ``out[1:, col]``.

    The formulas of crossdomain.refine.features: linearity (l1 - l2) / l1, planarity
    (l2 - l3) / l1, sphericity l3 / l1, anisotropy (l1 - l3) / l1, curvature l1 / S, surface
    variation l3 / S, omnivariance (e1 e2 e3)^(1/3) and eigenentropy -sum e ln e, e = l / S.
    """
    if not l1 > 0.0:
        for r in range(1, 9):
            out[r, col] = np.nan
        return
    inv = 1.0 / l1
    s = l1 + l2 + l3
    e1 = l1 / s
    e2 = l2 / s
    e3 = l3 / s
    out[1, col] = (l1 - l2) * inv
    out[2, col] = (l2 - l3) * inv
    out[3, col] = l3 * inv
    out[4, col] = (l1 - l3) * inv
    out[5, col] = e1
    out[6, col] = e3
    out[7, col] = np.cbrt(e1 * e2 * e3)
    ent = -e1 * np.log(e1)
    if e2 > 0.0:
        ent -= e2 * np.log(e2)
    if e3 > 0.0:
        ent -= e3 * np.log(e3)
    out[8, col] = ent


@njit(cache=True, nogil=True, error_model="numpy")
def _ratios_range(lo, hi, eigenvalues, out):
    for i in range(lo, hi):
        ratios(eigenvalues[i, 0], eigenvalues[i, 1], eigenvalues[i, 2], out, np.int64(i))


def ratios_kernel(eigenvalues: np.ndarray, out: np.ndarray) -> None:
    """``ratios`` of every row of (N, 3) eigenvalues into the (9, N) block ``out``."""
    run_chunks(_ratios_range, eigenvalues.shape[0], eigenvalues, out, min_chunk=MIN_CHUNK)


@njit(cache=True, error_model="numpy")
def neighbourhood_pca(xyz_sorted, sorted_indptr, sorted_ranks, t, ux, uy, uz):
    """Covariance of sorted point t's neighbourhood (divided by its size m) and :func:`eig3`:
    (m, l1, l2, l3, nx, ny, nz).

    One pass of sums of offsets from the point itself (offsets of the size of the
    neighbourhood, so survey-sized coordinates lose nothing; the cancellation in
    E[dd^T] - E[d]E[d]^T is of order eps * radius^2).
    """
    s = sorted_indptr[t]
    e = sorted_indptr[t + 1]
    ox = xyz_sorted[t, 0]
    oy = xyz_sorted[t, 1]
    oz = xyz_sorted[t, 2]
    sx = 0.0
    sy = 0.0
    sz = 0.0
    sxx = 0.0
    sxy = 0.0
    sxz = 0.0
    syy = 0.0
    syz = 0.0
    szz = 0.0
    for q in range(s, e):
        j = sorted_ranks[q]
        dx = xyz_sorted[j, 0] - ox
        dy = xyz_sorted[j, 1] - oy
        dz = xyz_sorted[j, 2] - oz
        sx += dx
        sy += dy
        sz += dz
        sxx += dx * dx
        sxy += dx * dy
        sxz += dx * dz
        syy += dy * dy
        syz += dy * dz
        szz += dz * dz
    m = e - s
    w = 1.0 / max(m, 1)
    mx = sx * w
    my = sy * w
    mz = sz * w
    l1, l2, l3, nx, ny, nz = eig3(sxx * w - mx * mx, sxy * w - mx * my, sxz * w - mx * mz, syy * w - my * my,
                                  syz * w - my * mz, szz * w - mz * mz, ux, uy, uz)
    return m, l1, l2, l3, nx, ny, nz


def pca_kernel(xyz_sorted, sorted_indptr, sorted_ranks, order, up, viewpoints, eigenvalues, normals, features,
               counts, valid) -> None:
    """Covariance (divided by the neighbourhood size), eigen-decomposition and features per point.

    Points are visited in spatial ``order``: ``xyz_sorted`` is ``xyz[order]`` and row t of
    the sorted CSR lists the positions of point t's neighbours in it, so reads are sequential
    or close in memory (:func:`neighbourhood_pca`). Results go to row t, in spatial order
    (column t of ``features``, a (9, N) block in FEATURE_ROWS order). Normals face ``up`` when ``viewpoints`` is empty, else the
    viewpoint (one row for all, or one per point in caller's order). Neighbourhoods of fewer
    than 3 points or of coincident points are invalid (NaN).
    """
    run_chunks(_pca_range, order.shape[0], xyz_sorted, sorted_indptr, sorted_ranks, order, up, viewpoints,
               eigenvalues, normals, features, counts, valid, min_chunk=MIN_CHUNK)


@njit(cache=True, nogil=True, error_model="numpy")
def _pca_range(lo, hi, xyz_sorted, sorted_indptr, sorted_ranks, order, up, viewpoints, eigenvalues, normals,
               features, counts, valid):
    ux = up[0]
    uy = up[1]
    uz = up[2]
    nview = viewpoints.shape[0]
    for t in range(lo, hi):
        i = t
        m, l1, l2, l3, nx, ny, nz = neighbourhood_pca(xyz_sorted, sorted_indptr, sorted_ranks, np.int64(t), ux, uy, uz)
        counts[i] = m
        ok = m >= 3 and l1 > 0.0
        valid[i] = ok
        if not ok:
            for q in range(3):
                eigenvalues[i, q] = np.nan
                normals[i, q] = np.nan
            for r in range(9):
                features[r, i] = np.nan
            continue
        if nview == 0:
            flip = nx * ux + ny * uy + nz * uz < 0.0
        else:
            v = 0 if nview == 1 else order[t]
            flip = nx * (viewpoints[v, 0] - xyz_sorted[t, 0]) + ny * (viewpoints[v, 1] - xyz_sorted[t, 1]) \
                + nz * (viewpoints[v, 2] - xyz_sorted[t, 2]) < 0.0
        if flip:
            nx, ny, nz = -nx, -ny, -nz
        eigenvalues[i, 0] = l1
        eigenvalues[i, 1] = l2
        eigenvalues[i, 2] = l3
        normals[i, 0] = nx
        normals[i, 1] = ny
        normals[i, 2] = nz
        cos_up = min(abs(nx * ux + ny * uy + nz * uz), 1.0)
        features[0, i] = np.degrees(np.arccos(cos_up))
        ratios(l1, l2, l3, features, np.int64(i))  # int64 everywhere: one compiled version


def growth_features_kernel(xyz_sorted, sorted_indptr, sorted_ranks, up, use_l1, cvp, valid) -> None:
    """Row t of (N, 3) ``cvp`` = [curvature, verticality (degrees), planarity] of sorted point
    t, the three features region growing reads (curvature l1 / S when ``use_l1``, else the
    surface variation l3 / S), and ``valid``; NaN rows where invalid. The values equal
    :func:`pca_kernel`'s (float32 there)."""
    run_chunks(_growth_features_range, sorted_indptr.shape[0] - 1, xyz_sorted, sorted_indptr, sorted_ranks, up,
               bool(use_l1), cvp, valid, min_chunk=MIN_CHUNK)


@njit(cache=True, nogil=True, error_model="numpy")
def _growth_features_range(lo, hi, xyz_sorted, sorted_indptr, sorted_ranks, up, use_l1, cvp, valid):
    ux = up[0]
    uy = up[1]
    uz = up[2]
    for t in range(lo, hi):
        m, l1, l2, l3, nx, ny, nz = neighbourhood_pca(xyz_sorted, sorted_indptr, sorted_ranks, np.int64(t), ux, uy, uz)
        ok = m >= 3 and l1 > 0.0
        valid[t] = ok
        if not ok:
            cvp[t, 0] = np.nan
            cvp[t, 1] = np.nan
            cvp[t, 2] = np.nan
            continue
        sum_l = l1 + l2 + l3  # the expressions of ratios(), so the float32 values are the same
        cvp[t, 0] = np.float32((l1 if use_l1 else l3) / sum_l)
        cvp[t, 1] = np.float32(np.degrees(np.arccos(min(abs(nx * ux + ny * uy + nz * uz), 1.0))))
        cvp[t, 2] = np.float32((l2 - l3) * (1.0 / l1))
