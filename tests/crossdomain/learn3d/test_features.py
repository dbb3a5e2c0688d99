"""Input features: every sensor's scale read as 0-1, refusals that name the field, the training
blocks and inference rows carrying the features beside geometry, the labels from another field."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.learn3d.blocks import CellIndex, LabelledCloud, TrainingBlocks, inference_rows, scene_z_range
from crossdomain.learn3d.config import BlockConfig, TrainConfig
from crossdomain.learn3d.features import FeatureSpec, feature_matrix, feature_specs, normalised_field


def test_one_reflectance_on_every_sensor_scale_reads_the_same():
    r = np.random.default_rng(0).uniform(0.0, 0.99, 1000)
    want = normalised_field(r, name="intensity")
    for scale, dtype in ((100.0, np.float32), (255.0, np.uint8), (65535.0, np.uint16)):
        got = normalised_field(np.round(r * scale).astype(dtype), name="intensity")
        assert got.shape == (1000, 1) and np.abs(got - want).max() <= 0.5 / scale + 1e-6, scale
    colours8 = np.random.default_rng(1).integers(0, 256, (50, 3)).astype(np.uint8)
    assert np.allclose(normalised_field(colours8.astype(np.uint16) * 257, name="colors"),
                       normalised_field(colours8, name="colors"), atol=1e-6)
    normals = np.random.default_rng(2).normal(size=(40, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    assert np.allclose(normalised_field(normals, name="normals"), normals, atol=1e-6)


def test_fields_that_are_not_sensor_values_are_refused_by_name():
    with pytest.raises(ValidationError, match="'gps_time' reaches 3.2e\\+08"):
        normalised_field(np.full(10, 3.2e8), name="gps_time")
    with pytest.raises(ValidationError, match="'name' is not numeric"):
        normalised_field(np.array(["a", "b"]), name="name")
    with pytest.raises(ValidationError, match="'labels' is the label field"):
        TrainConfig(features=("intensity", "labels"))
    with pytest.raises(ValidationError, match="named twice"):
        TrainConfig(features="intensity,intensity")
    specs = (FeatureSpec("colors", 3),)
    with pytest.raises(ValidationError, match=r"scan: field 'colors' has shape \(4, 1\).*3 column"):
        feature_matrix({"colors": np.zeros(4)}, specs, what="scan", n=4)
    with pytest.raises(ValidationError, match="no field 'normals' for the input features"):
        feature_specs({"intensity": np.zeros(3)}, ["normals"], what="train.ply")


def _cloud(n=400, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 8, (n, 3))
    lane = np.where(rng.random(n) < 0.2, rng.integers(0, 3, n), -1).astype(np.int32)
    return PointCloud(xyz, {"lane": lane, "intensity": (rng.uniform(0, 100, n)).astype(np.float32),
                            "colors": rng.integers(0, 256, (n, 3)).astype(np.uint8)})


def test_training_blocks_and_inference_rows_carry_the_features_of_their_points():
    cloud = _cloud()
    specs = feature_specs(cloud.fields, ["intensity", "colors"], what="c")
    lc = LabelledCloud.from_cloud(cloud, name="c", label_field="lane", binary_labels=True, features=specs)
    assert lc.labels.tolist() == (cloud.fields["lane"] >= 0).astype(int).tolist()      # -1 off lane -> class 0
    want = np.c_[cloud.fields["intensity"] / 100.0, cloud.fields["colors"] / 255.0].astype(np.float32)
    assert lc.features.shape == (400, 4) and np.allclose(lc.features, want, atol=1e-6)

    blocks = BlockConfig(block_size_m=4.0, num_points=32)
    cfg = TrainConfig(blocks=blocks, rotate=False, scale_range=(1.0, 1.0), jitter_m=0.0)
    feats, labels, _ = TrainingBlocks([lc], blocks).sample(3, np.random.default_rng(0), cfg)
    assert feats.shape == (3, 32, 8)
    key = {tuple(np.round(r, 5)): i for i, r in enumerate(want)}   # each sampled row is one point's features
    for b in range(3):
        for row, lab in zip(feats[b, :, 4:], labels[b]):
            i = key[tuple(np.round(row, 5))]
            assert lab == lc.labels[i]

    index = CellIndex.build(cloud.xyz, 2.0)
    seen = 0
    for _, subsets in inference_rows(cloud.xyz, index, blocks, scene_z_range(cloud.xyz), features=lc.features):
        for s in subsets:
            m = len(s.points)
            assert s.features.shape == (m, 8) and np.array_equal(s.features[:, 4:], lc.features[s.points])
            assert s.padded().shape == (32, 8) and s.counts.sum() == 32   # as the nets without counts see it
            seen += m
    assert seen == 4 * 400   # every point in four blocks
