"""OpenCV's lens distortion on normalised coordinates: forward model, Jacobian, the radius of
its one-to-one zone, and an inverse solved to machine precision (NumPy only).

Private to :mod:`crossdomain.core.camera`; the coefficient vector ``c`` is always the 8 values
``k1 k2 p1 p2 k3 k4 k5 k6`` (missing ones zero).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def coefficients(distortion: tuple[float, ...]) -> np.ndarray:
    """(8,) k1 k2 p1 p2 k3 k4 k5 k6."""
    return np.pad(np.asarray(distortion, dtype=np.float64), (0, 8 - len(distortion)))


def radial_factor(r2: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radial factor a / b of OpenCV's rational model, its derivative along r2, and b."""
    k1, k2, _, _, k3, k4, k5, k6 = c
    a = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    b = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    da = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    db = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return a / b, (da * b - a * db) / (b * b), b


def distort_normalised(xy: np.ndarray, c: np.ndarray) -> np.ndarray:
    x, y = xy[:, 0], xy[:, 1]
    p1, p2 = c[2], c[3]
    r2 = x * x + y * y
    radial = radial_factor(r2, c)[0]
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def jacobian(x: np.ndarray, y: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
    """Entries j00, j01 (= j10), j11 of d(x_d, y_d) / d(x, y), and the rational denominator b."""
    p1, p2 = c[2], c[3]
    radial, dradial, b = radial_factor(x * x + y * y, c)
    with np.errstate(invalid="ignore", over="ignore"):
        j00 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        j01 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        j11 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return j00, j01, j11, b


#: Largest normalised radius searched for the end of the one-to-one zone (tan 89.4 deg).
_RADIUS_SEARCH = 100.0
_DIRECTIONS = 360


@lru_cache(maxsize=256)
def valid_radius(distortion: tuple[float, ...]) -> float:
    """Radius of the largest disc around the axis on which the distortion's Jacobian determinant
    stays positive (and the rational denominator too); inf when it does not end below
    :data:`_RADIUS_SEARCH`.

    Without tangential terms the determinant is ``radial * d(r radial) / dr``, so this is the
    first radius where ``r * radial(r^2)`` stops increasing. Searched along 360 directions, each
    refined by bisection.
    """
    c = coefficients(distortion)
    angles = np.linspace(0.0, 2 * np.pi, _DIRECTIONS, endpoint=False)
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]

    def ok(r: np.ndarray) -> np.ndarray:  # r (A, K) along the directions -> (A, K) bool
        j00, j01, j11, b = jacobian(r * cos, r * sin, c)
        with np.errstate(invalid="ignore", over="ignore"):
            return (b > 0) & (j00 * j11 - j01 * j01 > 0)

    r = np.geomspace(1e-4, _RADIUS_SEARCH, 2000)
    good = ok(np.broadcast_to(r, (_DIRECTIONS, r.size)))
    bad_any = ~good.all(axis=1)
    if not bad_any.any():
        return float("inf")
    first = np.argmin(good, axis=1)  # first bad sample along each direction
    if (first[bad_any] == 0).any():
        return 0.0
    lo = np.where(bad_any, r[np.maximum(first - 1, 0)], np.inf)[:, None]
    hi = np.where(bad_any, r[first], np.inf)[:, None]
    for _ in range(48):  # samples are 0.7 % apart: 2^-48 of that is below float64 resolution
        mid = np.where(bad_any[:, None], 0.5 * (lo + hi), 1.0)
        inside = ok(mid)
        lo = np.where(inside & bad_any[:, None], mid, lo)
        hi = np.where(~inside & bad_any[:, None], mid, hi)
    return float(lo.min())


def undistort_normalised(xy_d: np.ndarray, c: np.ndarray, r_max: float) -> np.ndarray:
    """Invert :func:`distort_normalised` inside the valid disc (r < r_max); NaN where no inverse there.

    A bracketed Newton solve of the radial part (unique root on [0, r_max]) gives the start of
    a 2-D Newton solve with the tangential terms; OpenCV's fixed-point iteration instead stops
    after 5 steps and can converge to the folded-back root.
    """
    out = np.full(xy_d.shape, np.nan)
    hi_r = min(r_max, _RADIUS_SEARCH)
    rows = np.flatnonzero(np.isfinite(xy_d).all(axis=1))
    xd = xy_d[rows]
    rd = np.hypot(xd[:, 0], xd[:, 1])
    # the radial part alone reaches at most f(hi_r); tangential terms may reach a little further
    rd_radial = np.minimum(rd, hi_r * radial_factor(np.array([hi_r * hi_r]), c)[0][0])

    r = np.minimum(rd_radial, 0.5 * hi_r)
    active = np.arange(rd.size)
    lo, hi = np.zeros_like(rd), np.full_like(rd, hi_r)
    for _ in range(100):
        ra, rda = r[active], rd_radial[active]
        radial, dradial, _ = radial_factor(ra * ra, c)
        g = ra * radial - rda
        above = g > 0
        hi[active] = np.where(above, ra, hi[active])
        lo[active] = np.where(above, lo[active], ra)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = ra - g / (radial + 2 * ra * ra * dradial)
        new = np.where((step >= lo[active]) & (step <= hi[active]), step, 0.5 * (lo[active] + hi[active]))
        r[active] = new
        moving = np.abs(new - ra) > 4e-15 * np.maximum(new, 1e-3)
        active = active[moving]
        if active.size == 0:
            break
    with np.errstate(divide="ignore", invalid="ignore"):
        x = xd * np.where(rd > 0, r / rd, 1.0)[:, None]

    tol = 1e-15 * np.maximum(rd, 1.0)
    for _ in range(20):
        res = distort_normalised(x, c) - xd
        if not (np.abs(res).max(axis=1, initial=0.0) > tol).any():
            break
        j00, j01, j11, _ = jacobian(x[:, 0], x[:, 1], c)
        with np.errstate(divide="ignore", invalid="ignore"):
            det = j00 * j11 - j01 * j01
            x = x - np.stack([(j11 * res[:, 0] - j01 * res[:, 1]) / det,
                              (j00 * res[:, 1] - j01 * res[:, 0]) / det], axis=1)
    with np.errstate(invalid="ignore"):
        residual = np.abs(distort_normalised(x, c) - xd).max(axis=1, initial=0.0)
        ok = (residual <= 1e-10 * np.maximum(rd, 1.0)) & (np.hypot(x[:, 0], x[:, 1]) < r_max)
    out[rows[ok]] = x[ok]
    return out
