"""Blocks: the cell index, training blocks, augmentation and the inference grid (NumPy only)."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.learn3d.blocks import (CellIndex, LabelledCloud, TrainingBlocks, augment, block_features,
                                        inference_rows, sample_points)
from crossdomain.learn3d.config import BlockConfig, TrainConfig


def survey(n=4000, seed=0):
    """Irregular points over 37 x 23 m at UTM-sized coordinates, with a dense clump."""
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.uniform(0, 37, n), rng.uniform(0, 23, n), rng.uniform(0, 5, n)]
    xyz[: n // 4, :2] = rng.normal([10, 10], 0.3, (n // 4, 2))
    return xyz + [455_000.0, 5_400_000.0, 300.0]


def test_square_query_matches_brute_force():
    xyz = survey()
    index = CellIndex.build(xyz, 5.0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        centre = xyz[rng.integers(len(xyz)), :2] + rng.uniform(-3, 3, 2)
        got = np.sort(index.square(xyz, centre, 5.0))
        d = np.abs(xyz[:, :2] - centre)
        assert np.array_equal(got, np.flatnonzero((d[:, 0] <= 5) & (d[:, 1] <= 5)))


def test_inference_grid_votes_every_point_exactly_four_times():
    xyz = survey()
    cfg = BlockConfig(block_size_m=10.0, num_points=300, height_context_m=None)  # z normalised over the cloud
    index = CellIndex.build(xyz, cfg.block_size_m / 2)
    seen = np.zeros(len(xyz), np.int64)
    rows = []
    for i, subsets in inference_rows(xyz, index, cfg, (300.0, 305.0), 0):
        rows.append(i)
        for s in subsets:
            m = len(s.points)
            assert s.features.shape == (m, 4) and s.features.dtype == np.float32
            assert len(np.unique(s.points)) == m <= 300 and s.counts.shape == (m,)
            assert s.counts.min() >= 1 and s.counts.sum() == 300  # a block of P points: repeats counted
            assert np.allclose(s.features[:, 3], (xyz[s.points, 2] - 300.0) / 5.0, atol=1e-6)
            assert (np.abs(s.features[:, :2]) <= 5.0 + 1e-6).all() and (s.features[:, 2] >= 0).all()
            padded = s.padded()  # the distinct points first, then their repeats
            assert padded.shape == (300, 4) and np.array_equal(padded[:m], s.features)
            assert np.array_equal(np.sort(np.unique(padded, axis=0, return_counts=True)[1]), np.sort(s.counts))
            seen[s.points] += 1
    assert rows == list(range(-1, index.shape[0]))
    assert (seen == 4).all()


def test_block_features_and_sampling():
    f = block_features(np.array([[3.0, 4.0, 10.0], [1.0, 2.0, 12.0]]), np.array([2.0, 2.0]), 10.0, (8.0, 12.0))
    assert f.tolist() == [[1.0, 2.0, 0.0, 0.5], [-1.0, 0.0, 2.0, 1.0]]
    rng = np.random.default_rng(0)
    few = sample_points(3, 8, rng)
    assert len(few) == 8 and set(few[:3]) == {0, 1, 2}
    many = sample_points(100, 8, rng)
    assert len(set(many)) == 8


def test_augmentation_rotates_about_up_scales_and_jitters():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(500, 4)).astype(np.float32)
    plain = augment(f.copy(), rng, TrainConfig(scale_range=(1.0, 1.0), jitter_m=0.0))
    assert np.allclose(plain[:, 2:], f[:, 2:]) and not np.allclose(plain[:, :2], f[:, :2])
    assert np.allclose(np.hypot(plain[:, 0], plain[:, 1]), np.hypot(f[:, 0], f[:, 1]), atol=1e-5)
    scaled = augment(f.copy(), rng, TrainConfig(rotate=False, scale_range=(2.0, 2.0), jitter_m=0.0))
    assert np.allclose(scaled[:, :3], 2 * f[:, :3]) and np.array_equal(scaled[:, 3], f[:, 3])
    jit = augment(f.copy(), rng, TrainConfig(rotate=False, scale_range=(1.0, 1.0), jitter_m=0.01, jitter_clip_m=0.02))
    d = jit[:, :3] - f[:, :3]
    assert 0 < np.abs(d).max() <= 0.02 + 1e-6 and 0.005 < d.std() < 0.012


def test_training_blocks_centre_on_labelled_points_and_carry_confidence():
    xyz = survey()
    labels = np.full(len(xyz), -1, np.int32)
    labels[xyz[:, 0] > 455_030] = 1  # only the east end is labelled
    conf = np.full(len(xyz), 0.25, np.float32)
    cloud = LabelledCloud.from_cloud(PointCloud(xyz, {"labels": labels, "confidence": conf}), name="c")
    blocks = TrainingBlocks([cloud], BlockConfig(block_size_m=4.0, num_points=64))
    assert blocks.num_labelled == int((labels >= 0).sum())
    assert blocks.class_counts(2).tolist() == [0, int((labels == 1).sum())]
    f, lab, c = blocks.sample(6, np.random.default_rng(0), TrainConfig(rotate=False, scale_range=(1, 1), jitter_m=0))
    assert f.shape == (6, 64, 4) and lab.shape == (6, 64) and c.shape == (6, 64)
    assert (lab >= 0).any(axis=1).all() and set(np.unique(lab)) <= {-1, 1}
    assert np.all(c == 0.25)
    assert (np.abs(f[..., :2]) <= 2.0 + 1e-6).all()


def test_labelled_cloud_bad_input():
    xyz = np.zeros((4, 3))
    with pytest.raises(ValidationError, match="no 'labels' field"):
        LabelledCloud.from_cloud(PointCloud(xyz), name="a")
    with pytest.raises(ValidationError, match="no labelled point"):
        LabelledCloud.from_cloud(PointCloud(xyz, {"labels": [-1] * 4}), name="a")
    with pytest.raises(ValidationError, match="labels down to -2"):
        LabelledCloud.from_cloud(PointCloud(xyz, {"labels": [-2, 0, 0, 0]}), name="a")
    with pytest.raises(ValidationError, match="label 3 outside the 2 classes"):
        LabelledCloud.from_cloud(PointCloud(xyz, {"labels": [3, 0, 0, 0]}), name="a", num_classes=2)
    with pytest.raises(ValidationError, match="'confidence' must be"):
        LabelledCloud.from_cloud(PointCloud(xyz, {"labels": [0] * 4, "confidence": [0, 0.5, 2, 1]}), name="a")
