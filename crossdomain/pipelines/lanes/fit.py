"""Lane geometry from candidate points: road direction, lateral clustering, a curve per lane.

Road frame: for a heading ``theta`` (radians counter-clockwise from the local x axis, east) and
an origin ``c``, a point p has the along-road coordinate ``s = (p - c) . (cos theta, sin theta)``
and the lateral one ``t = (p - c) . (-sin theta, cos theta)`` (left of the heading positive).

Markings are parallel, so all of them satisfy ``t = offset_k + b s + a s^2`` with one common
``(b, a)`` (a bend of radius R has ``a = 1 / (2 R)``): the direction search scores a heading and
a bend by how sharply the straightened offsets ``t - b s - a s^2`` pile up in a histogram of
``bin_m`` bins (the sum of squared bin counts, a Hough accumulator over offsets), coarse to fine.
``pca`` takes the start heading from the candidates' principal axis instead of the coarse
Hough sweep. Lanes are then the DBSCAN clusters of the straightened offsets (dashes of one
marking share its offset, so they join), and each gets a line or a quadratic ``t(s)``, the
quadratic when it lowers the RMS residual by at least ``quadratic_min_gain``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError


def road_coordinates(xy: np.ndarray, theta: float, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) of (N, 2) points in the road frame of heading ``theta`` around ``center``.

    Examples
    --------
    >>> s, t = road_coordinates(np.array([[1.0, 1.0]]), np.pi / 2, np.zeros(2))
    >>> np.round([s[0], t[0]], 6).tolist()
    [1.0, -1.0]
    """
    d = xy - center
    c, s_ = np.cos(theta), np.sin(theta)
    return d[:, 0] * c + d[:, 1] * s_, -d[:, 0] * s_ + d[:, 1] * c


def from_road(s: np.ndarray, t: np.ndarray, theta: float, center: np.ndarray) -> np.ndarray:
    """(N, 2) local xy of road-frame coordinates (the inverse of :func:`road_coordinates`)."""
    c, s_ = np.cos(theta), np.sin(theta)
    return np.column_stack([center[0] + s * c - t * s_, center[1] + s * s_ + t * c])


def _sharpness(t: np.ndarray, bin_m: float) -> np.ndarray:
    """Sum of squared histogram counts of each row of (K, M) offsets."""
    lo = t.min(axis=1, keepdims=True)
    bins = np.floor((t - lo) / bin_m).astype(np.int64)
    width = int(bins.max()) + 1
    flat = bins + (np.arange(t.shape[0]) * width)[:, None]
    counts = np.bincount(flat.ravel(), minlength=t.shape[0] * width).reshape(t.shape[0], width)
    return (counts.astype(np.float64) ** 2).sum(axis=1)


def pca_heading(xy: np.ndarray) -> float:
    """Heading (radians in [0, pi)) of the principal axis of (N >= 2, 2) points.

    Examples
    --------
    >>> round(float(np.rad2deg(pca_heading(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.1]])))), 1)
    46.4
    """
    d = xy - xy.mean(axis=0)
    w, v = np.linalg.eigh(d.T @ d)
    axis = v[:, 1]
    return float(np.arctan2(axis[1], axis[0]) % np.pi)


def heading_peaks(xy: np.ndarray, *, bin_m: float = 0.1, count: int = 3, min_separation_deg: float = 5.0,
                  max_points: int = 4000, rng: np.random.Generator | None = None) -> np.ndarray:
    """Up to ``count`` headings (radians, best first) at which the offsets of (N, 2) points pile
    up most sharply (the Hough sweep of :func:`road_direction`), each a local maximum of the
    sweep at least ``min_separation_deg`` from the better ones.

    Markings are parallel along one road, not across a junction, a lay-by or a scan that sees
    two roads: the lanes of the second heading are found once the first's are taken.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> along = rng.uniform(-20, 20, 2000)
    >>> xy = np.concatenate([np.column_stack([along[:1000], np.repeat([0.0, 3.5], 500)]),
    ...                      np.column_stack([np.repeat([5.0, 8.5], 500), along[1000:]])])
    >>> sorted(np.rad2deg(heading_peaks(xy, count=2)).round().tolist())
    [0.0, 90.0]
    """
    rng = np.random.default_rng(0) if rng is None else rng
    if len(xy) > max_points:
        xy = xy[rng.choice(len(xy), max_points, replace=False)]
    if len(xy) < 2:
        return np.zeros(min(count, 1))
    d = xy - xy.mean(axis=0)
    angles = np.deg2rad(np.arange(0.0, 180.0, 1.0))
    score = _sharpness(-np.outer(np.sin(angles), d[:, 0]) + np.outer(np.cos(angles), d[:, 1]), bin_m)
    local = (score >= np.roll(score, 1)) & (score >= np.roll(score, -1))
    chosen: list[int] = []
    for i in np.argsort(-score, kind="stable"):
        if not local[i]:
            continue
        gap = [min(abs(i - j), 180 - abs(i - j)) for j in chosen]
        if all(g >= min_separation_deg for g in gap):
            chosen.append(int(i))
        if len(chosen) == count:
            break
    return angles[chosen]


def road_direction(xy: np.ndarray, *, method: str = "hough", bin_m: float = 0.1, max_curvature_per_m: float = 0.02,
                   max_points: int = 4000, rng: np.random.Generator | None = None,
                   start_rad: float | None = None) -> tuple[float, float, np.ndarray]:
    """Heading and bend of the markings: ``(theta, a, center)`` with ``t ~ offset + a s^2``.

    Parameters
    ----------
    xy : (N, 2) candidate points, metres.
    method : ``"hough"`` (sweep all headings at 1 degree) or ``"pca"`` (principal axis), then
        both refine heading and bend together.
    bin_m : offset histogram bin.
    max_curvature_per_m : largest bend searched (1 / smallest radius).
    max_points : the search runs on at most this many random candidates.
    start_rad : the start of the refinement (a :func:`heading_peaks` heading) instead of the
        ``method``'s.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> s = rng.uniform(-20, 20, 3000)
    >>> t = np.repeat([-3.5, 0.0, 3.5], 1000) + rng.normal(0, 0.03, 3000)
    >>> h = np.deg2rad(30.0)
    >>> xy = np.column_stack([s * np.cos(h) - t * np.sin(h), s * np.sin(h) + t * np.cos(h)])
    >>> theta, a, _ = road_direction(xy)
    >>> bool(abs(np.rad2deg(theta) - 30.0) < 0.1), bool(abs(a) < 5e-4)
    (True, True)
    """
    if method not in ("hough", "pca"):
        raise ValidationError(f"direction: expected 'hough' or 'pca', got {method!r}")
    rng = np.random.default_rng(0) if rng is None else rng
    if len(xy) > max_points:
        xy = xy[rng.choice(len(xy), max_points, replace=False)]
    center = xy.mean(axis=0)
    d = xy - center
    if start_rad is not None:
        theta0 = float(start_rad)
    elif method == "pca":
        theta0 = pca_heading(xy)
    else:
        angles = np.deg2rad(np.arange(0.0, 180.0, 1.0))
        t = -np.outer(np.sin(angles), d[:, 0]) + np.outer(np.cos(angles), d[:, 1])
        theta0 = float(angles[np.argmax(_sharpness(t, bin_m))])
    # joint refinement of heading and bend, coarse to fine
    theta, a = theta0, 0.0
    span_theta, span_a = np.deg2rad(2.0), max_curvature_per_m / 2
    steps = 15
    for _ in range(4):
        thetas = theta + np.linspace(-span_theta, span_theta, steps)
        bends = a + np.linspace(-span_a, span_a, steps)
        c, s_ = np.cos(thetas), np.sin(thetas)
        s = np.outer(c, d[:, 0]) + np.outer(s_, d[:, 1])            # (steps, M)
        t = -np.outer(s_, d[:, 0]) + np.outer(c, d[:, 1])
        straight = t[:, None, :] - bends[None, :, None] * (s ** 2)[:, None, :]   # (steps, steps, M)
        score = _sharpness(straight.reshape(-1, straight.shape[-1]), bin_m).reshape(steps, steps)
        i, j = np.unravel_index(np.argmax(score), score.shape)
        theta, a = float(thetas[i]), float(bends[j])
        span_theta, span_a = span_theta / 4, span_a / 4
    return theta % np.pi if theta >= 0 else theta + np.pi, a, center


@dataclass
class LaneFit:
    """A curve ``t = c0 + c1 s (+ c2 s^2)`` in the road frame, fitted to one lane's points.

    Attributes
    ----------
    model : ``"line"`` or ``"quadratic"``.
    coefficients : (3,) float64 ``(c0, c1, c2)``, ``c2 = 0`` for a line.
    rms_m : RMS lateral residual of the inliers, metres.
    s_range : (2,) float64 first and last along-road coordinate of its points.
    inliers : (M,) bool, points within 3 sigma (at least 5 cm) of the curve, sigma the smaller
        of the RMS and the robust spread (1.4826 MAD) of the residuals.
    dashed : gaps of more than ``dash_gap_m`` between its points, at least two of them.
    coverage : fraction of the 1 m steps of ``s_range`` that hold a point.
    z_coefficients : (3,) float64 height ``z = z0 + z1 s + z2 s^2`` along the lane.
    width_m : twice the 90th percentile of the inliers' absolute lateral residual (a stripe's
        width plus about a voxel).
    inlier_s : (K,) float64 the inliers' along-road coordinates, sorted.
    """

    model: str
    coefficients: np.ndarray
    rms_m: float
    s_range: np.ndarray
    inliers: np.ndarray
    dashed: bool
    coverage: float
    z_coefficients: np.ndarray = field(default_factory=lambda: np.zeros(3))
    width_m: float = 0.0
    inlier_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def lateral(self, s: np.ndarray) -> np.ndarray:
        c0, c1, c2 = self.coefficients
        return c0 + c1 * s + c2 * s * s

    def height(self, s: np.ndarray) -> np.ndarray:
        z0, z1, z2 = self.z_coefficients
        return z0 + z1 * s + z2 * s * s

    def length_m(self) -> float:
        s = np.linspace(self.s_range[0], self.s_range[1], 200)
        slope = self.coefficients[1] + 2 * self.coefficients[2] * s
        return float(np.trapezoid(np.sqrt(1 + slope ** 2), s)) if len(s) > 1 else 0.0


def _polyfit(s: np.ndarray, t: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    coef = np.polynomial.polynomial.polyfit(s, t, degree)
    return np.pad(coef, (0, 3 - len(coef))), t - np.polynomial.polynomial.polyval(s, coef)


#: Rounds of fit and outlier rejection of :func:`fit_lane` at most (it stops when the inliers repeat).
FIT_ROUNDS = 4


def fit_lane(s: np.ndarray, t: np.ndarray, z: np.ndarray, *, quadratic_min_gain: float = 0.2,
             dash_gap_m: float = 1.5) -> LaneFit:
    """Line or quadratic ``t(s)`` of one lane, with rounds of 3-sigma outlier rejection (sigma
    robust: a few stray voxels in a sparse scan's cluster do not widen it).

    Examples
    --------
    >>> s = np.linspace(0, 30, 200)
    >>> fit = fit_lane(s, 1.0 + 0.002 * s ** 2, np.zeros(200))
    >>> fit.model, (np.round(fit.coefficients, 6) + 0.0).tolist()
    ('quadratic', [1.0, 0.0, 0.002])
    >>> fit_lane(s, 2.0 - 0.1 * s, np.zeros(200)).model
    'line'
    """
    inliers = np.ones(len(s), bool)
    for _ in range(FIT_ROUNDS):
        degree = 2 if len(np.unique(np.round(s[inliers], 1))) > 3 else 1
        fits = {d: _polyfit(s[inliers], t[inliers], d) for d in range(1, degree + 1)}
        rms = {d: float(np.sqrt(np.mean(r ** 2))) for d, (_, r) in fits.items()}
        use = 2 if 2 in fits and rms[2] < (1 - quadratic_min_gain) * rms[1] else 1
        coef = fits[use][0]
        residual = t - (coef[0] + coef[1] * s + coef[2] * s * s)
        spread = 1.4826 * float(np.median(np.abs(residual[inliers] - np.median(residual[inliers]))))
        before = inliers
        inliers = np.abs(residual) <= max(3 * min(rms[use], spread), 0.05)
        if np.array_equal(inliers, before):
            break
    r = residual[inliers]
    ss = np.sort(s[inliers])
    gaps = np.diff(ss) > dash_gap_m
    zc = _polyfit(s[inliers], z[inliers], 2 if len(ss) > 3 else 0)[0] if len(ss) else np.zeros(3)
    steps = np.floor(ss - ss[0]).astype(np.int64) if len(ss) else np.zeros(0, np.int64)
    coverage = len(np.unique(steps)) / (int(steps[-1]) + 1) if len(ss) else 0.0
    return LaneFit("quadratic" if use == 2 else "line", coef, float(np.sqrt(np.mean(r ** 2))) if len(r) else 0.0,
                   np.array([ss[0], ss[-1]]) if len(ss) else np.zeros(2), inliers, bool(gaps.sum() >= 2), coverage, zc,
                   2 * float(np.percentile(np.abs(r), 90)) if len(r) else 0.0,
                   ss)


def _window_counts(xs: np.ndarray, eps_m: float) -> np.ndarray:
    """(N,) points of the sorted ``xs`` within ``eps_m`` of each (itself included), by the exact
    differences ``|xs[j] - xs[i]| <= eps_m`` that scikit-learn's neighbour search compares.

    ``searchsorted(xs, xs + eps_m)`` alone rounds ``xs + eps_m`` and misses (or adds) offsets
    exactly ``eps_m`` away; the bounds it gives are moved until the differences agree.
    """
    n = len(xs)
    rows = np.arange(n)
    hi = np.searchsorted(xs, xs + eps_m, side="right")  # first index past the window
    lo = np.searchsorted(xs, xs - eps_m, side="left")   # first index in the window
    for _ in range(n + 1):
        grow = (hi < n) & (xs[np.minimum(hi, n - 1)] - xs <= eps_m)
        shrink = (hi > rows + 1) & (xs[np.maximum(hi - 1, 0)] - xs > eps_m)
        lower = (lo > 0) & (xs - xs[np.maximum(lo - 1, 0)] <= eps_m)
        raise_ = (lo < rows) & (xs - xs[np.minimum(lo, n - 1)] > eps_m)
        if not (grow.any() or shrink.any() or lower.any() or raise_.any()):
            break
        hi = hi + grow - shrink
        lo = lo - lower + raise_
    return hi - lo


def cluster_offsets(offsets: np.ndarray, *, eps_m: float = 0.2, min_points: int = 10) -> np.ndarray:
    """(N,) int64 DBSCAN clusters of 1-D lateral offsets, -1 for noise, numbered by increasing offset.

    DBSCAN in one dimension, exactly: on the sorted offsets a point is core when at least
    ``min_points`` offsets (itself included) lie within ``eps_m`` (``|x_j - x_i| <= eps_m``,
    the comparison scikit-learn makes, so offsets exactly ``eps_m`` apart count as it counts them); two cores are linked when
    they are within ``eps_m``, so a cluster is a run of cores whose consecutive gaps are at
    most ``eps_m``; a border point joins the cluster of its nearest core within ``eps_m``
    (scikit-learn takes whichever core reaches it first). Same clusters as
    ``sklearn.cluster.DBSCAN(eps, min_samples)`` (tests), in O(N log N): 2-15 ms instead of
    0.1-0.4 s on the 430k-point road's candidates (``benchmarks/lanes.py``).

    Examples
    --------
    >>> cluster_offsets(np.array([0.0, 0.05, 0.1, 3.5, 3.55, 3.6, 9.0]), eps_m=0.2, min_points=3).tolist()
    [0, 0, 0, 1, 1, 1, -1]
    """
    x = np.asarray(offsets, np.float64)
    n = len(x)
    labels = np.full(n, -1, np.int64)
    if n == 0:
        return labels
    order = np.argsort(x, kind="stable")
    xs = x[order]
    counts = _window_counts(xs, eps_m)
    core = np.flatnonzero(counts >= min_points)
    if len(core) == 0:
        return labels
    run = np.concatenate([[0], np.cumsum(np.diff(xs[core]) > eps_m)])  # cluster of each core, by offset
    # every point: its nearest core (the one before or after it in sorted order)
    k = np.searchsorted(xs[core], xs)
    before = np.clip(k - 1, 0, len(core) - 1)
    after = np.clip(k, 0, len(core) - 1)
    d_before, d_after = np.abs(xs - xs[core[before]]), np.abs(xs[core[after]] - xs)
    nearest = np.where(d_before <= d_after, before, after)
    reach = np.minimum(d_before, d_after) <= eps_m
    sorted_labels = np.where(reach, run[nearest], -1)
    labels[order] = sorted_labels
    return labels
