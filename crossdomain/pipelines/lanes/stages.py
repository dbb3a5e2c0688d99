"""The steps of the lane pipeline as functions on arrays (local metric frame, metres).

Each step is usable on its own; :func:`crossdomain.pipelines.lanes.detect_lanes` chains them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.sensor_scale import FULL_SCALES, intensity_full_scale  # noqa: F401 (re-exported)
from crossdomain.core.validation import as_points, positive, positive_int

#: Points per bucket of :func:`voxel_max_intensity` (its hash table stays in a core's cache), the
#: voxels its first table is sized for (it doubles as needed), and bits of the key histogram the
#: buckets are cut from (``crossdomain.pipelines.lanes._voxel``).
BUCKET_POINTS = 2048
BUCKET_VOXELS = 2048
HIST_BITS = 16
#: The few-voxel path of :func:`voxel_max_intensity` (one table per thread, ``crossdomain.
#: pipelines.lanes._voxel_few``) runs when a sample of ``SAMPLE_POINTS`` points spread through
#: the cloud estimates at most ``FEW_VOXELS`` voxels per thread (:func:`estimated_voxels`); a
#: thread whose table passes twice that hands the cloud to the buckets (the estimate is low on
#: clouds whose voxels hold very unequal numbers of points).
SAMPLE_POINTS = 1 << 14
FEW_VOXELS = 1 << 15
#: Hypotheses :func:`ransac_plane` scores at once (in parallel); the result does not depend on it.
RANSAC_BATCH = 8
#: Points the local optimisation of :func:`ransac_plane` scores its moves on (a random sample of
#: larger clouds; the optimised plane is kept when it holds more of all the points).
LO_POINTS = 1 << 14
#: Default probability of the RANSAC stop (:func:`ransac_plane`, :func:`road_surface`): Open3D's
#: ``segment_plane`` default, so that our stop is never looser than its.
RANSAC_PROBABILITY = 0.99999999
#: The least-squares refit of the RANSAC winner replaces it unless it holds more than this
#: fraction fewer inliers (a point or two at the band's edge: the refit is the better estimate).
REFIT_LOSS = 1e-3


@dataclass(eq=False)
class VoxelGrid:
    """One point per occupied voxel.

    Attributes
    ----------
    centroids : (V, 3) float64 mean position of the voxel's points, metres.
    max_intensity : (V,) float32 largest intensity of the voxel's points.
    counts : (V,) int64 points per voxel.
    voxel_of_point : (N,) int64 voxel of every input point.
    """

    centroids: np.ndarray
    max_intensity: np.ndarray
    counts: np.ndarray
    voxel_of_point: np.ndarray

    def __len__(self) -> int:
        return self.centroids.shape[0]


def voxel_max_intensity(xyz: Any, intensity: Any, *, voxel_size_m: float = 0.1) -> VoxelGrid:
    """Voxel downsampling that keeps each voxel's maximum intensity (the lane paper's step 2).

    The paper puts the voxel's point at the voxel centre; here it is the centroid of the
    voxel's points, which is the same to within half a voxel and keeps the road's height
    (a 0.1 m staircase of centres would break a 5 cm plane test) and the lanes' lateral
    positions unquantised.

    Compiled, on all cores, one of two ways chosen from a sample of the keys: one table per
    thread when the voxels are few (many points each), a bucket partition otherwise; the same
    result either way (``docs/lanes.md``, Kernels).

    Parameters
    ----------
    xyz : (N, 3) float64 points, metres.
    intensity : (N,) intensities (any scale).
    voxel_size_m : voxel side.

    Returns
    -------
    VoxelGrid, voxels in the order of their cells ``floor((xyz - xyz.min(axis=0)) / voxel_size_m)``
    sorted lexicographically (x index, then y, then z): the order of ``np.unique`` on the packed
    keys, whose result (centroids included, bit for bit) this equals.

    Raises
    ------
    ValidationError
        Wrong shapes, NaN or inf, or a cloud too large for a 64-bit voxel key at this voxel size
        (:func:`voxel_key_bits`).

    Examples
    --------
    >>> g = voxel_max_intensity(np.array([[0.01, 0, 0], [0.03, 0, 0], [0.5, 0, 0]]), [0.2, 0.9, 0.1])
    >>> g.centroids[:, 0].round(3).tolist(), g.max_intensity.tolist(), g.voxel_of_point.tolist()
    ([0.02, 0.5], [0.8999999761581421, 0.10000000149011612], [0, 0, 1])
    """
    import numba

    from crossdomain._threads import run_chunks
    from crossdomain.pipelines.lanes import _voxel_few

    xyz = as_points(xyz, name="xyz", finite=False)  # finiteness: checked in the bounds pass
    values = np.ascontiguousarray(intensity, dtype=np.float32)
    if values.shape != (xyz.shape[0],):
        raise ValidationError(f"intensity: expected shape ({xyz.shape[0]},), got {values.shape}")
    if not np.isfinite(values).all():
        raise ValidationError(f"intensity: {int((~np.isfinite(values)).sum()):,} values are NaN or inf")
    size = positive(voxel_size_m, name="voxel_size_m")
    n = xyz.shape[0]
    if n == 0:
        return VoxelGrid(np.zeros((0, 3)), np.zeros(0, np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64))
    parts = run_chunks(_voxel_few.bounds_range, n, xyz, min_chunk=_voxel_few.MIN_CHUNK)
    if not all(ok for _, _, ok in parts):
        as_points(xyz, name="xyz")  # raises, naming the rows
    origin = np.min([lo for lo, _, _ in parts], axis=0)
    by, bz, total_bits = voxel_key_bits(np.max([hi for _, hi, _ in parts], axis=0) - origin, size)
    sample = _voxel_few.sample_keys(xyz, origin, size, by, bz, SAMPLE_POINTS)
    voxels = estimated_voxels(sample)
    if voxels <= FEW_VOXELS * numba.get_num_threads():
        grid = _few_voxels(xyz, values, origin, size, by, bz, sample, voxels)
        if grid is not None:
            return grid
    return _bucket_voxels(xyz, values, origin, size, by, bz, total_bits)


def estimated_voxels(sample: np.ndarray) -> int:
    """The number of distinct values in the population that the sorted ``sample`` was drawn from.

    Chao's estimator (bias-corrected Chao1): the ``d`` distinct values seen plus
    ``f1 (f1 - 1) / (2 (f2 + 1))`` unseen, from the ``f1`` values seen once and ``f2`` seen
    twice. Exact when every value repeats; a lower bound when a few voxels hold most points.

    Examples
    --------
    >>> estimated_voxels(np.array([1, 1, 2, 2, 3, 3]))
    3
    >>> estimated_voxels(np.arange(1000))  # all distinct: many more unseen
    500500
    """
    if len(sample) == 0:
        return 0
    edges = np.flatnonzero(np.concatenate([[True], sample[1:] != sample[:-1], [True]]))
    runs = np.diff(edges)
    f1 = int(np.count_nonzero(runs == 1))
    f2 = int(np.count_nonzero(runs == 2))
    return len(runs) + f1 * (f1 - 1) // (2 * (f2 + 1))


def _few_voxels(xyz, values, origin, size, by, bz, sample, voxels) -> VoxelGrid | None:
    """The grid from one table per thread (``crossdomain.pipelines.lanes._voxel_few``), or
    None when a table passes ``2 * FEW_VOXELS`` voxels."""
    import numba

    from crossdomain._threads import run_chunks
    from crossdomain.pipelines.lanes import _voxel_few

    threads = numba.get_num_threads()
    cuts = np.empty(threads + 1, np.uint64)
    cuts[0], cuts[threads] = 0, np.uint64(2 ** 64 - 1)  # keys have 63 bits at most
    cuts[1:threads] = sample[(np.arange(1, threads) * len(sample)) // threads]
    expect = min(voxels, xyz.shape[0]) // threads  # voxels a thread expects: they fill half its first table
    bits = max(4, int(2 * expect).bit_length())
    n = xyz.shape[0]
    voxel_of_point = np.empty(n, np.int64)
    keys = voxel_of_point.view(np.uint64)  # each point's key, then its voxel in place
    run_chunks(_voxel_few.keys_range, n, xyz, origin, size, by, bz, keys, min_chunk=_voxel_few.MIN_CHUNK)
    parts = run_chunks(_voxel_few.table_range, threads, xyz, values, keys, origin, cuts, bits, 2 * FEW_VOXELS,
                       min_chunk=1)
    if not all(ok for *_, ok in parts):
        return None
    voxel_keys, sums, top, counts = (np.concatenate([p[k] for p in parts]) for k in range(4))
    table, bits = _voxel_few.rank_table(voxel_keys)
    run_chunks(_voxel_few.voxel_of_point_range, n, keys, table, bits, voxel_of_point, min_chunk=_voxel_few.MIN_CHUNK)
    return VoxelGrid(sums / counts[:, None] + origin, top, counts, voxel_of_point)


def _bucket_voxels(xyz, values, origin, size, by, bz, total_bits) -> VoxelGrid:
    """The grid from the bucket partition (``crossdomain.pipelines.lanes._voxel``)."""
    import numba

    from crossdomain.pipelines.lanes import _voxel

    n = xyz.shape[0]
    hist_bits = min(total_bits, HIST_BITS)
    hist_shift = total_bits - hist_bits
    nchunk = 4 * numba.get_num_threads()
    counts = _voxel.key_histogram(xyz, origin, size, by, bz, hist_shift, 1 << hist_bits, nchunk)
    bucket_of_bin, starts, offsets = _voxel.bucket_table(counts, BUCKET_POINTS)
    rows = np.empty((n, 4))
    bucket_of_point = np.empty(n, np.int32)
    _voxel.scatter_rows(xyz, values, origin, size, by, bz, hist_shift, bucket_of_bin, offsets, rows, bucket_of_point)
    rank = np.empty(n, np.int32)
    bucket_counts = np.empty(n, np.int32 if n < 2 ** 31 else np.int64)
    nvox = _voxel.bucket_voxels(starts, rows, size, by, bz, rank, bucket_counts, BUCKET_VOXELS)
    nv = int(nvox.sum())
    centroids = np.empty((nv, 3))
    max_intensity = np.empty(nv, np.float32)
    voxel_counts = np.empty(nv, np.int64)
    voxel_of_point = np.empty(n, np.int64)
    _voxel.gather_voxels(starts, nvox, rows, bucket_counts, origin, bucket_of_point, offsets, rank, centroids,
                         max_intensity, voxel_counts, voxel_of_point)
    return VoxelGrid(centroids, max_intensity, voxel_counts, voxel_of_point)


def voxel_key_bits(extent: Any, voxel_size_m: float) -> tuple[int, int, int]:
    """Bits of the y and z cell indices in a packed voxel key, and of the whole key.

    The key of cell ``(a, b, c)`` is ``a << (by + bz) | b << bz | c`` (uint64), each index with
    just the bits the cloud's ``extent`` (3,) metres needs at ``voxel_size_m``.

    Raises
    ------
    ValidationError
        The three indices need more than 63 bits together (at 0.1 m: e.g. 200 km x 200 km x 100 km).

    Examples
    --------
    >>> voxel_key_bits([36.2, 36.2, 36.2], 0.1)  # cells 0..361 along each axis: 9 bits each
    (9, 9, 27)
    """
    extent = np.asarray(extent, np.float64)
    top = np.floor(extent / voxel_size_m)  # the largest cell index along each axis
    bits = [int(t).bit_length() if t < 2.0 ** 63 else 64 for t in top]
    if sum(bits) > 63:  # the all-ones key marks the hash tables' empty slots
        raise ValidationError(
            f"xyz: the cloud's extent "
            f"{' x '.join(f'{e:.6g}' for e in extent)} m in voxels of voxel_size_m={voxel_size_m:g} m needs "
            f"{' + '.join(map(str, bits))} = {sum(bits)} bits per voxel key, more than 63; "
            "use larger voxels or split the cloud")
    return bits[1], bits[2], sum(bits)


def radius_outlier_inliers(xyz: Any, *, radius_m: float = 0.3, min_neighbors: int = 3) -> np.ndarray:
    """(N,) bool, True where at least ``min_neighbors`` other points lie within ``radius_m``.

    The paper's "radius outlier removal", on :func:`crossdomain.refine.radius_counts` (the grid
    of the radius graph, counting only); the same points as Open3D's
    ``remove_radius_outlier(nb_points=min_neighbors, radius=radius_m)``.

    Examples
    --------
    >>> radius_outlier_inliers(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [5, 0, 0]]),
    ...                        radius_m=0.15, min_neighbors=1).tolist()
    [True, True, True, False]
    """
    from crossdomain.refine.neighbors import radius_counts

    xyz = as_points(xyz, name="xyz")
    m = positive_int(min_neighbors, name="min_neighbors", allow_zero=True)
    if m == 0 or len(xyz) == 0:
        return np.ones(len(xyz), bool)
    return radius_counts(xyz, radius_m=radius_m) - 1 >= m


# --- road surface --------------------------------------------------------------------------------

def ransac_plane(points: Any, *, distance_m: float = 0.1, iterations: int = 1000, max_tilt_deg: float = 15.0,
                 probability: float = RANSAC_PROBABILITY, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The plane with most points within ``distance_m`` (LO-RANSAC), refit on its inliers.

    Hypotheses (planes through three random points) are scored in order, each on every point
    (a parallel count). Each hypothesis that beats the best so far is locally optimised
    (LO-RANSAC, Chum et al. 2003): a pattern search of small tilts and shifts that keeps any
    move gaining inliers (``_kernels.local_optimum``). The run stops by the standard adaptive
    rule: after ``k`` hypotheses once ``k >= log(1 - probability) / log(1 - w^3)``, ``w`` the
    best (optimised) inlier fraction so far, or after ``iterations``; ``probability=1`` runs
    all of them. The default probability is Open3D's ``segment_plane`` default (0.99999999,
    the same rule), so the stop is never looser than Open3D's. Planes tilted more than
    ``max_tilt_deg`` from horizontal are never chosen. The best is refit twice by least
    squares on its inliers, and the refit is returned unless it holds more than
    :data:`REFIT_LOSS` fewer points (on a surface that is not quite flat the count is what a
    least-squares fit does not maximise: on ``fragment.pcd`` it loses 5 %).

    Parameters
    ----------
    points : (N, 3) float64, metres, z up.
    distance_m : inlier band (either side of the plane).
    iterations : hypotheses at most.
    probability : wanted probability of drawing an all-inlier triple, in (0, 1].
    rng : source of the triples (seed 0 when None); the result depends only on it.

    Returns
    -------
    plane : (4,) float64 ``(n_x, n_y, n_z, d)``, unit normal with ``n_z > 0``, ``n . p + d = 0``;
        NaN when no plane was found (fewer than 3 points, or every hypothesis too steep).
    inliers : (N,) bool.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> pts = np.column_stack([rng.uniform(0, 10, (500, 2)), np.full(500, 2.0)])
    >>> plane, inl = ransac_plane(np.vstack([pts, [[5, 5, 9.0]]]), rng=rng)
    >>> (np.round(plane, 6) + 0.0).tolist(), int(inl.sum())
    ([0.0, 0.0, 1.0, -2.0], 500)
    """
    return _ransac_plane(points, distance_m=distance_m, iterations=iterations, max_tilt_deg=max_tilt_deg,
                         probability=probability, rng=rng)[:2]


def _ransac_plane(points: Any, *, distance_m: float, iterations: int, max_tilt_deg: float, probability: float,
                  rng: np.random.Generator | None, planar: bool = False) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`ransac_plane` and the number of hypotheses it took; ``planar``: the plane chosen as
    a road tile's is (``_kernels.planar_choice``)."""
    from crossdomain.pipelines.lanes import _kernels

    points = as_points(points, name="points")
    distance_m = positive(distance_m, name="distance_m")
    iterations = positive_int(iterations, name="iterations")
    probability = float(probability)
    if not 0.0 < probability <= 1.0:
        raise ValidationError(f"probability: expected a value in (0, 1], got {probability!r}")
    rng = np.random.default_rng(0) if rng is None else rng
    n = points.shape[0]
    if n < 3:
        return np.full(4, np.nan), np.zeros(n, bool), 0
    (x, y, z), center = _kernels.centered_columns(points)
    min_nz = float(np.cos(np.deg2rad(max_tilt_deg)))
    samples = rng.integers(0, n, (iterations, 3))
    lo = np.sort(rng.choice(n, LO_POINTS, replace=False)) if n > LO_POINTS else np.arange(n)
    plane, count, scored, raw = _kernels.ransac_plane_kernel(x, y, z, samples, distance_m, min_nz, probability,
                                                             RANSAC_BATCH, x[lo], y[lo], z[lo])
    if count == 0:
        return np.full(4, np.nan), np.zeros(n, bool), scored
    refit = plane
    for _ in range(2):  # least-squares refit on the inliers (the normal of their scatter matrix)
        m, mu, cov = _kernels.inlier_moments(x, y, z, refit, distance_m)
        if m < 3:
            break
        normal = np.linalg.eigh(cov)[1][:, 0]
        normal = normal if normal[2] >= 0 else -normal
        if normal[2] < min_nz:
            break
        refit = np.array([*normal, -normal @ mu])
    if planar:  # the road: the most inliers among the planes that pass the planarity check
        rows = np.column_stack([x, y, z])
        cand = np.empty((3, 4))
        cand[0], cand[1] = plane, refit
        _kernels._refit_rows(rows, 0, n, raw, distance_m, min_nz, cand[2])
        plane = cand[_kernels.planar_choice(rows, 0, n, cand, distance_m, REFIT_LOSS)]
    elif _kernels.inlier_moments(x, y, z, refit, distance_m)[0] >= (1 - REFIT_LOSS) * count:
        plane = refit  # the better estimate, unless it loses inliers
    inliers = _kernels.within_plane(x, y, z, plane, distance_m)
    return np.array([*plane[:3], plane[3] - plane[:3] @ center]), inliers, scored


def road_surface(points: Any, *, distance_m: float = 0.1, iterations: int = 1000, max_tilt_deg: float = 15.0,
                 tile_m: float = 10.0, min_points: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Road points: RANSAC planes per square tile of ``tile_m`` (one plane when ``tile_m`` is 0).

    A tile's plane passes the planarity check when it holds at least ``min_points`` inliers
    whose RMS distance is at most ``distance_m / 2`` (points spread through the band, as on a
    car or a bush, give ``distance_m / sqrt(3)``) and it is tilted at most ``max_tilt_deg``.
    Tiles follow a road whose slope or cross-fall changes; each sees only its own points. The
    road is the largest continuous piece: starting from the tile with most inliers, a
    neighbouring tile joins when the two planes meet within ``distance_m`` half-way between
    their centres (a car roof or a sidewalk 15 cm up that outnumbers the road in its tile does
    not).

    Returns
    -------
    road : (N,) bool.
    planes : (T, 4) float64 the accepted planes.
    """
    road, planes, plane_of, accepted = road_tiles(points, distance_m=distance_m, iterations=iterations,
                                                  max_tilt_deg=max_tilt_deg, tile_m=tile_m, min_points=min_points,
                                                  seed=seed)
    return road, planes[accepted]


def road_tiles(points: Any, *, distance_m: float = 0.1, iterations: int = 1000, max_tilt_deg: float = 15.0,
               tile_m: float = 10.0, min_points: int = 30,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`road_surface` with every tile's plane: ``(road (N,) bool, planes (T, 4), plane_of
    (N,) int64 the tile of each point, accepted (T,) bool)``."""
    from crossdomain.pipelines.lanes import _kernels

    points = as_points(points, name="points")
    tile = positive(tile_m, name="tile_m", allow_zero=True)
    min_points = positive_int(min_points, name="min_points")
    rng = np.random.default_rng(seed)
    n = points.shape[0]
    road = np.zeros(n, bool)
    none = np.zeros(n, np.int64)
    if n == 0:
        return road, np.zeros((0, 4)), none, np.zeros(0, bool)
    if tile == 0:
        plane, inliers, _ = _ransac_plane(points, distance_m=distance_m, iterations=iterations,
                                          max_tilt_deg=max_tilt_deg, probability=RANSAC_PROBABILITY, rng=rng,
                                          planar=True)
        if not np.isfinite(plane).all() or inliers.sum() < min_points:
            return road, plane[None], none, np.zeros(1, bool)
        residual = points[inliers] @ plane[:3] + plane[3]
        if np.sqrt(np.mean(residual ** 2)) > distance_m / 2:
            return road, plane[None], none, np.zeros(1, bool)
        return inliers, plane[None], none, np.ones(1, bool)
    cells = np.floor((points[:, :2] - points[:, :2].min(axis=0)) / tile).astype(np.int64)
    key = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]
    perm = rng.permutation(n)
    order = perm[np.argsort(key[perm], kind="stable")]
    sorted_key = key[order]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(sorted_key)) + 1, [n]]).astype(np.int64)
    local = points[order]
    inliers = np.empty(n, bool)
    planes, rms, counts = _kernels.tile_ransac_kernel(local, starts, rng.random((iterations, 3)), distance_m,
                                                      float(np.cos(np.deg2rad(max_tilt_deg))), RANSAC_PROBABILITY, 20000,
                                                      REFIT_LOSS, inliers)
    ok = np.isfinite(planes).all(axis=1) & (counts >= min_points) & (rms <= distance_m / 2)
    tile_cells = cells[order[starts[:-1]]]
    accepted = _continuous_tiles(planes, ok, counts, tile_cells, points[:, :2].min(axis=0), tile, distance_m / 2)
    tile_of = np.repeat(np.arange(len(starts) - 1), np.diff(starts))
    road[order[inliers & accepted[tile_of]]] = True
    plane_of = np.empty(n, np.int64)
    plane_of[order] = tile_of
    return road, planes, plane_of, accepted


def _continuous_tiles(planes: np.ndarray, ok: np.ndarray, counts: np.ndarray, cells: np.ndarray, lower: np.ndarray,
                      tile: float, step_m: float) -> np.ndarray:
    """(T,) bool: the planar tiles joined to the largest one through neighbours (8-connected)
    whose planes meet within ``step_m`` half-way between the tile centres.

    A tile where a car roof, a hood or a sidewalk outnumbers the road has a plane of its own,
    but it does not meet the road's: the road surface is one continuous piece."""
    accepted = np.zeros(len(planes), bool)
    if not ok.any():
        return accepted
    where = {(int(a), int(b)): k for k, (a, b) in enumerate(cells)}
    centers = lower + (cells + 0.5) * tile

    def height(k: int, xy: np.ndarray) -> float:
        a, b, c, d = planes[k]
        return -(a * xy[0] + b * xy[1] + d) / c

    start = int(np.argmax(np.where(ok, counts, -1)))
    accepted[start] = True
    queue = [start]
    while queue:
        k = queue.pop()
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                j = where.get((int(cells[k, 0]) + dx, int(cells[k, 1]) + dy))
                if j is None or accepted[j] or not ok[j]:
                    continue
                mid = (centers[k] + centers[j]) / 2
                if abs(height(k, mid) - height(j, mid)) <= step_m:
                    accepted[j] = True
                    queue.append(j)
    return accepted


# --- intensity -------------------------------------------------------------------------------------

#: Smallest robust spread of the asphalt's normalised intensity (:func:`asphalt_statistics`).
MIN_SPREAD = 0.01


def asphalt_statistics(values: Any) -> tuple[float, float]:
    """Median and robust spread (1.4826 x the median absolute deviation) of the road surface's
    normalised voxel intensities, the spread at least :data:`MIN_SPREAD` (quantised readings:
    an 8-bit scan's asphalt can have a MAD of 0).

    Examples
    --------
    >>> m, s = asphalt_statistics([0.2, 0.25, 0.3, 0.9])
    >>> round(m, 3), round(s, 4)
    (0.275, 0.0741)
    """
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return 0.0, MIN_SPREAD
    med = float(np.median(v))
    return med, max(1.4826 * float(np.median(np.abs(v - med))), MIN_SPREAD)


def otsu_threshold(values: Any) -> float:
    """Otsu's threshold (scikit-image) of the normalised intensities above their median.

    Paint covers a few percent of a road: Otsu on all of it splits the asphalt's own spread
    (0.30 on the synthetic road, whose asphalt is N(0.22, 0.09) and paint N(0.62, 0.13)); on
    the upper half it separates the bright tail from the paint (0.50 there). 1.0 (nothing
    passes) when the values are all equal.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> v = np.concatenate([rng.normal(0.22, 0.09, 9600), rng.normal(0.62, 0.13, 400)])
    >>> 0.4 < otsu_threshold(v) < 0.6
    True
    """
    from skimage.filters import threshold_otsu

    values = np.asarray(values, np.float64)
    if values.size:
        values = values[values >= np.median(values)]
    if values.size == 0 or values.min() == values.max():
        return 1.0
    return float(threshold_otsu(values, nbins=256))
