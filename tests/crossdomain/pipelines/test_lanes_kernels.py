"""The lane pipeline's compiled kernels against their references: the voxel max-intensity grid
(bit for bit against NumPy) and the adaptive RANSAC plane (against the full run)."""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.pipelines.lanes import stages
from crossdomain.testing.voxels import voxel_max_reference


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint8)


def _assert_matches_numpy(xyz, intensity, size=0.1):
    grid = stages.voxel_max_intensity(xyz, intensity, voxel_size_m=size)
    centroids, top, counts, inverse = voxel_max_reference(xyz, intensity, size)
    # bit for bit (signed zeros included): the same sums in the same order, the same max
    np.testing.assert_array_equal(_bits(grid.centroids), _bits(centroids))
    np.testing.assert_array_equal(_bits(grid.max_intensity), _bits(top))
    np.testing.assert_array_equal(grid.counts, counts)
    np.testing.assert_array_equal(grid.voxel_of_point, inverse)
    assert grid.centroids.dtype == np.float64 and grid.max_intensity.dtype == np.float32
    assert grid.counts.dtype == np.int64 and grid.voxel_of_point.dtype == np.int64
    return grid


@pytest.fixture(params=[1, 2], ids=["1 thread", "2 threads"])
def threads(request):
    if request.param > numba.config.NUMBA_NUM_THREADS:
        pytest.skip(f"numba has {numba.config.NUMBA_NUM_THREADS} threads")
    before = numba.get_num_threads()
    numba.set_num_threads(request.param)
    yield request.param
    numba.set_num_threads(before)


@pytest.fixture(params=["default", "few-voxel tables", "tiny tables", "buckets", "tiny buckets"])
def path(request, monkeypatch, threads):
    """Each way to the grid on 1 and 2 threads: the default choice; the per-thread tables
    always; tables starting at 16 rows that grow, and hand clouds of more than 8 voxels per
    thread to the buckets; the buckets always; buckets of 64 points whose tables start at 4
    voxels (so that most buckets grow their table and many bins share a bucket)."""
    if request.param == "few-voxel tables":
        monkeypatch.setattr(stages, "FEW_VOXELS", 2 ** 40)
    elif request.param == "tiny tables":
        monkeypatch.setattr(stages, "estimated_voxels", lambda sample: 1)
        monkeypatch.setattr(stages, "FEW_VOXELS", 4)
    elif request.param in ("buckets", "tiny buckets"):
        monkeypatch.setattr(stages, "FEW_VOXELS", -1)
    if request.param == "tiny buckets":
        monkeypatch.setattr(stages, "BUCKET_POINTS", 64)
        monkeypatch.setattr(stages, "BUCKET_VOXELS", 4)
    return request.param


def test_voxels_equal_numpy_on_random_points(path):
    rng = np.random.default_rng(0)
    _assert_matches_numpy(rng.uniform(0, 3, (20000, 3)), rng.random(20000))


def test_voxels_equal_numpy_on_clustered_points(path):
    rng = np.random.default_rng(1)  # a few dense blobs: many points per voxel, most voxels empty
    centers = rng.uniform(0, 50, (5, 3))
    xyz = (centers[rng.integers(0, 5, 30000)] + rng.normal(0, 0.15, (30000, 3)))
    grid = _assert_matches_numpy(xyz, rng.random(30000) * 100)
    assert grid.counts.max() > 20


def test_voxels_equal_numpy_on_few_voxels_of_many_points(path):
    rng = np.random.default_rng(6)  # 6 x 5 x 4 voxels of ~300 points, in random order
    xyz = rng.uniform(0, 1, (36000, 3)) * [0.6, 0.5, 0.4] + [-3.0, 7.0, -0.2]
    grid = _assert_matches_numpy(xyz, rng.random(36000).astype(np.float32))
    assert len(grid) == 120 and grid.counts.min() > 200


def test_voxels_equal_numpy_when_every_point_has_its_own_voxel(path):
    rng = np.random.default_rng(2)  # the worst case: distinct cells, shuffled
    cells = np.column_stack(np.unravel_index(rng.permutation(40 ** 3)[:20000], (40, 40, 40))) + 1
    xyz = np.vstack([cells * 0.1 + 0.05 + rng.uniform(-0.02, 0.02, (20000, 3)), [[0.0, 0.0, 0.0]]])
    grid = _assert_matches_numpy(xyz, rng.random(20001))
    assert len(grid) == 20001 and (grid.counts == 1).all()


def test_voxels_of_negative_coordinates_and_an_offset_origin(path):
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-7.3, -2.1, (5000, 3)) + [-500000.0, 4000000.0, -12.0]
    _assert_matches_numpy(xyz, rng.random(5000), size=0.25)


def test_voxels_of_one_voxel(path):
    rng = np.random.default_rng(4)  # every point in one cell: one thread's key range holds it all
    xyz = rng.uniform(-1.29, -1.21, (3000, 3))
    grid = _assert_matches_numpy(xyz, rng.random(3000))
    assert len(grid) == 1 and grid.counts.tolist() == [3000] and (grid.voxel_of_point == 0).all()


def test_voxels_max_intensity_ties_take_the_later_value_as_numpy(path):
    # equal intensities have equal bits except 0.0 and -0.0: np.maximum keeps the later of a tie
    xyz = np.repeat(np.array([[0.01, 0.0, 0.0], [0.21, 0.0, 0.0], [0.41, 0.0, 0.0], [0.61, 0, 0]]), 3, axis=0)
    intensity = np.array([-0.0, 0.0, -0.0, 0.0, -0.0, -0.0, -0.0, 0.0, 0.0, 0.5, 0.5, 0.5], np.float32)
    grid = _assert_matches_numpy(xyz, intensity)
    assert np.signbit(grid.max_intensity).tolist() == [True, True, False, False]
    assert grid.max_intensity[3] == 0.5


def test_voxels_take_the_few_voxel_path_up_to_the_estimate_limit(threads, monkeypatch):
    rng = np.random.default_rng(5)  # 1000 voxels of 8 points (fewer points than a sample: exact count)
    cells = np.repeat(np.column_stack(np.unravel_index(np.arange(1000), (10, 10, 10))), 8, axis=0)
    order = rng.permutation(8000)
    xyz = (cells * 0.1 + rng.uniform(0.01, 0.09, (8000, 3)))[order]
    intensity = rng.random(8000)
    taken = []
    few = stages._few_voxels
    monkeypatch.setattr(stages, "_few_voxels", lambda *a: taken.append(few(*a)) or taken[-1])
    for limit, expect in ((1000 // threads, True), (1000 // threads - 1, None), (10, False)):
        monkeypatch.setattr(stages, "FEW_VOXELS", limit)
        if expect is False:  # a low estimate: the tables stop past 2 * 10 voxels and the buckets take over
            monkeypatch.setattr(stages, "estimated_voxels", lambda sample: 1)
        taken.clear()
        grid = _assert_matches_numpy(xyz, intensity)
        assert len(grid) == 1000
        if expect is None:
            assert taken == []  # the estimate (exactly 1000) is over the limit: the buckets
        else:
            assert len(taken) == 1 and (taken[0] is not None) == expect


def test_estimated_voxels():
    rng = np.random.default_rng(7)
    assert stages.estimated_voxels(np.zeros(0, np.uint64)) == 0
    assert stages.estimated_voxels(np.sort(np.repeat(np.arange(50), 3))) == 50
    sample = np.sort(rng.integers(0, 40000, 16384))  # uniform over 40,000: Chao1 within 10 %
    assert abs(stages.estimated_voxels(sample) - 40000) < 4000


def test_few_voxel_tables_split_by_key_range_concatenate_in_key_order():
    from crossdomain.pipelines.lanes import _voxel_few

    rng = np.random.default_rng(8)
    xyz = rng.uniform(0, 2, (20000, 3))
    values = rng.random(20000).astype(np.float32)
    origin = xyz.min(axis=0)
    by, bz, _ = stages.voxel_key_bits(xyz.max(axis=0) - origin, 0.1)
    keys = np.empty(20000, np.uint64)
    _voxel_few.keys_range(0, 20000, xyz, origin, 0.1, by, bz, keys)
    one = _voxel_few.table_range(0, 1, xyz, values, keys, origin, np.array([0, 2 ** 64 - 1], np.uint64), 4, 10 ** 6)
    sample = np.sort(keys[::7])
    cuts = np.full(6, 2 ** 64 - 1, np.uint64)  # five key ranges at quantiles of a sample
    cuts[0] = 0
    cuts[1:5] = sample[[len(sample) // 5 * k for k in range(1, 5)]]
    parts = [_voxel_few.table_range(k, k + 1, xyz, values, keys, origin, cuts, 4, 10 ** 6) for k in range(5)]
    assert all(p[4] for p in parts) and one[4] and min(len(p[0]) for p in parts) > 1000
    for k in range(4):
        np.testing.assert_array_equal(np.concatenate([p[k] for p in parts]), one[k])
    assert (np.diff(one[0].astype(np.float64)) > 0).all() and one[3].sum() == 20000


def test_voxels_are_sorted_by_cell():
    xyz = np.array([[0.95, 0.0, 0.0], [0.05, 0.95, 0.0], [0.05, 0.05, 0.95], [0.0, 0.0, 0.0]])
    grid = stages.voxel_max_intensity(xyz, [1.0, 2.0, 3.0, 4.0], voxel_size_m=0.1)
    # cells (9,0,0) (0,9,0) (0,0,9) (0,0,0): sorted x, then y, then z
    assert grid.voxel_of_point.tolist() == [3, 2, 1, 0]
    assert grid.max_intensity.tolist() == [4.0, 3.0, 2.0, 1.0]


def test_voxel_keys_at_the_packing_limit(path):
    size = 1.0  # 2^21 cells along each axis: 21 + 21 + 21 = 63 bits, the most a key holds
    top = 2 ** 21 - 0.5
    corner = np.array([[0.0, 0.0, 0.0], [top, top, top], [5.5, 7.5, 3.5], [5.2, 7.9, 3.1]])
    assert stages.voxel_key_bits(corner.max(axis=0), size) == (21, 21, 63)
    grid = _assert_matches_numpy(corner, np.array([0.1, 0.2, 0.3, 0.4]), size=size)
    assert grid.voxel_of_point.tolist() == [0, 2, 1, 1]
    wider = corner.copy()
    wider[1, 0] = 2 ** 22 - 0.5  # one more bit along x: 64
    with pytest.raises(ValidationError, match=r"xyz: .*voxel_size_m=1 m needs 22 \+ 21 \+ 21 = 64 bits"):
        stages.voxel_max_intensity(wider, np.zeros(4), voxel_size_m=size)
    with pytest.raises(ValidationError, match=r"xyz: .*needs 64 \+ 0 \+ 0 = 64 bits"):
        stages.voxel_max_intensity(np.array([[0.0, 0, 0], [1e300, 0, 0]]), np.zeros(2), voxel_size_m=0.1)


def test_voxels_of_empty_and_single_point_input(path):
    grid = stages.voxel_max_intensity(np.zeros((0, 3)), np.zeros(0))
    assert len(grid) == 0 and grid.centroids.shape == (0, 3) and grid.voxel_of_point.shape == (0,)
    one = _assert_matches_numpy(np.array([[1.0, 2.0, 3.0]]), np.array([0.5]))
    assert one.centroids.tolist() == [[1.0, 2.0, 3.0]]


def test_voxels_reject_bad_input():
    xyz = np.zeros((40000, 3))  # the bounds pass finds it, chunks on every thread
    xyz[31234, 1] = np.inf
    with pytest.raises(ValidationError, match=r"xyz: 1 of 40,000 points have NaN or inf coordinates \(first at row 31234\)"):
        stages.voxel_max_intensity(xyz, np.zeros(40000))
    xyz[5, 2] = np.nan
    with pytest.raises(ValidationError, match=r"xyz: 2 of 40,000 points .* \(first at row 5\)"):
        stages.voxel_max_intensity(xyz, np.zeros(40000))
    with pytest.raises(ValidationError, match=r"intensity: expected shape \(2,\)"):
        stages.voxel_max_intensity(np.zeros((2, 3)), [1.0])
    with pytest.raises(ValidationError, match="intensity: 1 values are NaN or inf"):
        stages.voxel_max_intensity(np.zeros((2, 3)), [1.0, np.nan])
    with pytest.raises(ValidationError, match="voxel_size_m"):
        stages.voxel_max_intensity(np.zeros((2, 3)), [1.0, 2.0], voxel_size_m=0.0)


# --- RANSAC ------------------------------------------------------------------------------------------

def _plane_with_outliers(seed: int):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-20, 20, (6000, 2))
    z = 0.03 * xy[:, 0] + 0.01 * xy[:, 1] - 1.5 + rng.normal(0, 0.01, 6000)
    outliers = rng.uniform(-20, 20, (3000, 3))
    return np.vstack([np.column_stack([xy, z]), outliers])


def test_adaptive_ransac_finds_the_plane_of_the_full_run():
    pts = _plane_with_outliers(4)
    run = dict(distance_m=0.05, iterations=1000, max_tilt_deg=15.0, rng=None)
    plane, inliers, taken = stages._ransac_plane(pts, probability=0.999, **run)
    full, full_inliers, full_taken = stages._ransac_plane(pts, probability=1.0, **run)
    assert full_taken == 1000
    # 2/3 inliers: log(0.001) / log(1 - (2/3)^3) = 19.6 hypotheses once the plane is found
    assert taken < 60
    assert abs(int(inliers.sum()) - int(full_inliers.sum())) <= 2 and (inliers != full_inliers).sum() <= 2
    assert np.degrees(np.arccos(min(1.0, plane[:3] @ full[:3]))) < 0.01 and abs(plane[3] - full[3]) < 1e-3
    truth = np.array([-0.03, -0.01, 1.0]) / np.linalg.norm([-0.03, -0.01, 1.0])
    assert np.degrees(np.arccos(plane[:3] @ truth)) < 0.05
    assert abs(plane[3] - 1.5 / np.linalg.norm([-0.03, -0.01, 1.0])) < 0.005
    assert inliers[:6000].mean() > 0.99 and inliers[6000:].mean() < 0.01


def test_ransac_is_deterministic_with_a_seed_any_thread_count_and_batch(monkeypatch):
    pts = _plane_with_outliers(5)
    runs = []
    threads = numba.get_num_threads()
    try:
        for t, batch in ((threads, 8), (1, 8), (threads, 1), (threads, 5)):  # a batch past the stop is dropped
            numba.set_num_threads(t)
            monkeypatch.setattr(stages, "RANSAC_BATCH", batch)
            runs.append(stages._ransac_plane(pts, distance_m=0.05, iterations=1000, max_tilt_deg=15.0,
                                             probability=0.999, rng=np.random.default_rng(7)))
    finally:
        numba.set_num_threads(threads)
    for plane, inliers, taken in runs[1:]:
        np.testing.assert_array_equal(plane, runs[0][0])
        np.testing.assert_array_equal(inliers, runs[0][1])
        assert taken == runs[0][2]


def test_ransac_rejects_a_bad_probability():
    with pytest.raises(ValidationError, match="probability"):
        stages.ransac_plane(np.zeros((5, 3)), probability=0.0)
    with pytest.raises(ValidationError, match="probability"):
        stages.ransac_plane(np.zeros((5, 3)), probability=1.5)


FRAGMENT = Path(__file__).resolve().parents[4] / "shared" / "data" / "real" / "open3d_rgbd_testdata" / "fragment.pcd"
#: The most inliers within 1 cm any run found on fragment.pcd's dominant plane (the floor,
#: -0.055x -0.101y +0.993z -1.059 = 0): 61,110 (this LO-RANSAC, any seed, probability 1
#: included; Open3D's segment_plane finds 58-59k; the least-squares refit of the best
#: hypothesis, which the old code returned, 55-59k).
FRAGMENT_BEST = 61110


@pytest.fixture(scope="module")
def fragment_xyz():
    if not FRAGMENT.exists():
        pytest.skip(f"real data not available: {FRAGMENT}")
    from crossdomain.io.clouds import read_cloud
    return read_cloud(FRAGMENT).xyz


def test_ransac_plane_defaults_find_the_best_plane_of_a_real_fragment_in_every_seed(fragment_xyz):
    """LO-RANSAC with Open3D's stop: within 1 % of the best count in 10 of 10 seeds (the old
    stop at probability 0.999 and least-squares refit returned 55,448 in seed 0)."""
    counts = []
    for seed in range(10):
        plane, inliers = stages.ransac_plane(fragment_xyz, distance_m=0.01, max_tilt_deg=90,
                                             rng=np.random.default_rng(seed))
        assert (inliers == (np.abs(fragment_xyz @ plane[:3] + plane[3]) <= 0.01)).all()
        counts.append(int(inliers.sum()))
    assert min(counts) >= 0.99 * FRAGMENT_BEST, counts
