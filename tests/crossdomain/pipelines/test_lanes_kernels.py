"""The lane pipeline's compiled kernels against their references: the voxel max-intensity grid
(bit for bit against NumPy) and the adaptive RANSAC plane (against the full run)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.pipelines.lanes import stages
from crossdomain.testing.voxels import voxel_max_reference


def _assert_matches_numpy(xyz, intensity, size=0.1):
    grid = stages.voxel_max_intensity(xyz, intensity, voxel_size_m=size)
    centroids, top, counts, inverse = voxel_max_reference(xyz, intensity, size)
    np.testing.assert_array_equal(grid.centroids, centroids)  # bit for bit: same sums in the same order
    np.testing.assert_array_equal(grid.max_intensity, top)
    np.testing.assert_array_equal(grid.counts, counts)
    np.testing.assert_array_equal(grid.voxel_of_point, inverse)
    assert grid.centroids.dtype == np.float64 and grid.max_intensity.dtype == np.float32
    return grid


@pytest.fixture(params=["default", "tiny buckets"])
def buckets(request, monkeypatch):
    """The default bucketing, and buckets of 64 points whose tables start at 4 voxels (so that
    most buckets grow their table and many bins share a bucket)."""
    if request.param == "tiny buckets":
        monkeypatch.setattr(stages, "BUCKET_POINTS", 64)
        monkeypatch.setattr(stages, "BUCKET_VOXELS", 4)
    return request.param


def test_voxels_equal_numpy_on_random_points(buckets):
    rng = np.random.default_rng(0)
    _assert_matches_numpy(rng.uniform(0, 3, (20000, 3)), rng.random(20000))


def test_voxels_equal_numpy_on_clustered_points(buckets):
    rng = np.random.default_rng(1)  # a few dense blobs: many points per voxel, most voxels empty
    centers = rng.uniform(0, 50, (5, 3))
    xyz = (centers[rng.integers(0, 5, 30000)] + rng.normal(0, 0.15, (30000, 3)))
    grid = _assert_matches_numpy(xyz, rng.random(30000) * 100)
    assert grid.counts.max() > 20


def test_voxels_equal_numpy_when_every_point_has_its_own_voxel(buckets):
    rng = np.random.default_rng(2)  # the worst case: distinct cells, shuffled
    cells = np.column_stack(np.unravel_index(rng.permutation(40 ** 3)[:20000], (40, 40, 40))) + 1
    xyz = np.vstack([cells * 0.1 + 0.05 + rng.uniform(-0.02, 0.02, (20000, 3)), [[0.0, 0.0, 0.0]]])
    grid = _assert_matches_numpy(xyz, rng.random(20001))
    assert len(grid) == 20001 and (grid.counts == 1).all()


def test_voxels_of_negative_coordinates_and_an_offset_origin():
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-7.3, -2.1, (5000, 3)) + [-500000.0, 4000000.0, -12.0]
    _assert_matches_numpy(xyz, rng.random(5000), size=0.25)


def test_voxels_are_sorted_by_cell():
    xyz = np.array([[0.95, 0.0, 0.0], [0.05, 0.95, 0.0], [0.05, 0.05, 0.95], [0.0, 0.0, 0.0]])
    grid = stages.voxel_max_intensity(xyz, [1.0, 2.0, 3.0, 4.0], voxel_size_m=0.1)
    # cells (9,0,0) (0,9,0) (0,0,9) (0,0,0): sorted x, then y, then z
    assert grid.voxel_of_point.tolist() == [3, 2, 1, 0]
    assert grid.max_intensity.tolist() == [4.0, 3.0, 2.0, 1.0]


def test_voxel_keys_at_the_packing_limit():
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


def test_voxels_of_empty_and_single_point_input():
    grid = stages.voxel_max_intensity(np.zeros((0, 3)), np.zeros(0))
    assert len(grid) == 0 and grid.centroids.shape == (0, 3) and grid.voxel_of_point.shape == (0,)
    one = _assert_matches_numpy(np.array([[1.0, 2.0, 3.0]]), np.array([0.5]))
    assert one.centroids.tolist() == [[1.0, 2.0, 3.0]]


def test_voxels_reject_bad_intensity():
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
    np.testing.assert_array_equal(inliers, full_inliers)
    np.testing.assert_allclose(plane, full, atol=1e-12)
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
