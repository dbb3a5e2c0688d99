"""Inference: every point labelled, votes averaged over the overlapping blocks, the labeller."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

torch = pytest.importorskip("torch")

from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.learn3d.blocks import CellIndex  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, NetConfig  # noqa: E402
from crossdomain.learn3d.net import DGPointNet  # noqa: E402
from crossdomain.learn3d.predict import PointLabeller, predict_labels  # noqa: E402
from crossdomain.learn3d.weights import ModelInfo, load_model, save_weights  # noqa: E402
from crossdomain.testing.learn3d import lidar_scan  # noqa: E402


class XLocal(torch.nn.Module):
    """A stand-in network whose class-1 logit is the point's x relative to its block centre."""

    def __init__(self):
        super().__init__()
        self.config = NetConfig(num_classes=2)
        self.w = torch.nn.Parameter(torch.ones(()))

    def forward(self, x):
        return torch.stack([torch.zeros_like(x[..., 0]), self.w * x[..., 0]], dim=-1)


def cloud(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(0, 31, n), rng.uniform(0, 17, n), rng.uniform(0, 3, n)] + [500_000.0, 4_000_000.0, 80.0]


def test_votes_are_the_mean_probability_over_the_four_blocks():
    xyz = cloud()
    blocks = BlockConfig(block_size_m=6.0, num_points=200)
    p = predict_labels(xyz, XLocal(), blocks=blocks, batch_size=3)
    index = CellIndex.build(xyz, 3.0)
    a = np.floor((xyz[:, 0] - index.origin_xy[0]) / 3.0)
    left, right = index.origin_xy[0] + a * 3.0, index.origin_xy[0] + (a + 1) * 3.0  # block centres in x
    sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731
    p1 = (sig(xyz[:, 0] - left) + sig(xyz[:, 0] - right)) / 2
    assert np.array_equal(p.labels, (p1 > 0.5).astype(np.int32))
    assert np.allclose(p.score, np.maximum(p1, 1 - p1), atol=1e-6)


def test_every_point_labelled_deterministic_and_independent_of_batch_size():
    torch.manual_seed(0)
    net = DGPointNet(NetConfig(num_classes=3, k=6).scaled(0.125))
    xyz = cloud(600)
    blocks = BlockConfig(block_size_m=10.0, num_points=128)
    a = predict_labels(xyz, net, blocks=blocks, batch_size=3)
    b = predict_labels(xyz, net, blocks=blocks, batch_size=16)
    assert a.labels.shape == (600,) and a.labels.dtype == np.int32 and a.score.dtype == np.float32
    assert ((a.labels >= 0) & (a.labels < 3)).all() and ((a.score >= 1 / 3 - 1e-6) & (a.score <= 1)).all()
    assert np.array_equal(a.labels, b.labels) and np.allclose(a.score, b.score, atol=1e-5)
    assert len(predict_labels(np.zeros((0, 3)), net, blocks=blocks).labels) == 0


def test_point_labeller_from_a_weights_file(tmp_path):
    torch.manual_seed(0)
    net = DGPointNet(NetConfig(num_classes=2, k=6).scaled(0.125))
    cm = ClassMap(("ground", "wall"))
    path = save_weights(tmp_path / "m.pt", net, ModelInfo(net.config, BlockConfig(12.0, 128), cm, {"epoch": 3}))
    data = torch.load(path, weights_only=True)
    assert data["format"] == "crossdomain.learn3d" and data["class_map"]["names"] == ["ground", "wall"]
    loaded, info = load_model(path)
    assert info.meta == {"epoch": 3} and info.blocks == BlockConfig(12.0, 128) and info.net == net.config
    labeller = PointLabeller(path, crop_m=None, voxel_m=None)  # no per-scan preparation: the whole cloud
    xyz = cloud(500)
    labels = labeller(xyz)
    assert labeller.class_map == cm and labels.shape == (500,) and labels.dtype == np.int32
    expect = predict_labels(xyz, net, blocks=BlockConfig(12.0, 128))
    assert np.array_equal(labels, expect.labels)
    # the frame does not matter: a shifted scan (with its sensor) gets the same labels
    shift = np.array([3.7, -250.0, 11.0])
    scan_labeller = PointLabeller(path)
    local = scan(1500)
    here = scan_labeller.predict(local)
    moved = scan_labeller.predict(local + shift, sensor_xy=shift[:2])
    assert np.mean(moved.labels == here.labels) >= 0.99 and np.abs(moved.score - here.score).max() < 1e-3


def scan(n, seed=0):
    """A lidar-like scan about its sensor at the origin, reaching 25 m (past the 15 m crop)."""
    return lidar_scan(n, reach_m=25.0, walls=2, seed=seed)


def test_prepare_scan_crops_about_the_sensor_and_keeps_one_point_per_cube():
    from crossdomain.core.errors import ValidationError
    from crossdomain.learn3d.predict import prepare_scan

    xyz = scan(4000) + [100.0, 50.0, 0.0]
    kept, of_point = prepare_scan(xyz, sensor_xy=(100.0, 50.0), crop_m=15.0, voxel_m=0.5)
    inside = (np.abs(xyz[:, :2] - [100.0, 50.0]) <= 15.0).all(axis=1)
    assert np.array_equal(of_point >= 0, inside) and of_point.max() == len(kept) - 1 < inside.sum()
    for row in (0, len(kept) // 2, len(kept) - 1):  # each kept point: the centroid of its cube's points
        members = xyz[of_point == row]
        assert np.allclose(kept[row], members.mean(axis=0))
        assert (np.floor((members - [100.0, 50.0, 0.0]) / 0.5) == np.floor((members[0] - [100.0, 50.0, 0.0]) / 0.5)).all()
    with pytest.raises(ValidationError, match="sensor_xy"):
        prepare_scan(xyz, sensor_xy=(1.0,))
    with pytest.raises(ValidationError, match="voxel_m"):
        prepare_scan(xyz, voxel_m=0.0)


def test_a_scan_gets_its_labels_alone_or_among_points_more_than_30_m_away(tmp_path):
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.learn3d.config import TrainConfig
    from crossdomain.learn3d.train import train_network

    train = scan(6000, seed=2)  # a network briefly trained on ground / low wall / high wall
    truth = np.where(train[:, 2] < -0.9, 0, np.where(train[:, 2] < 1.0, 1, 2)).astype(np.int32)
    cfg = TrainConfig(net=NetConfig(k=8).scaled(0.125), blocks=BlockConfig(num_points=256), epochs=1,
                      steps_per_epoch=12, batch_size=4, precise_bn_batches=2)
    path = train_network([PointCloud(train, {"labels": truth})], tmp_path / "m.pt", config=cfg, progress=False).weights_path
    labeller = PointLabeller(path)
    points = scan(6000)
    rng = np.random.default_rng(1)  # a hillside 6-14 m higher and a low pit, more than 30 m from the scan
    far = np.r_[np.c_[rng.uniform(-80, -50, (3000, 2)), rng.uniform(6, 14, 3000)],
                np.c_[rng.uniform(56, 90, 2000), rng.uniform(-40, 40, 2000), rng.uniform(-9, -5, 2000)]]
    assert cKDTree(points[:, :2]).query(far[:, :2])[0].min() > 30
    alone = labeller.predict(points)
    both = labeller.predict(np.concatenate([points, far]))
    agree = np.mean(both.labels[:len(points)] == alone.labels)
    assert agree >= 0.99, agree
    assert len(np.unique(alone.labels)) >= 2  # near-even scores: labels that follow small changes of the inputs
    assert (alone.score[(np.abs(points[:, :2]) > 15).any(axis=1)] == 0).all()  # outside the crop: score 0


class FeatureLogit(torch.nn.Module):
    """A stand-in network on one input feature: its class-1 logit is the feature minus 0.5."""

    def __init__(self):
        super().__init__()
        self.config = NetConfig(num_classes=2, in_channels=5)
        self.w = torch.nn.Parameter(torch.ones(()))

    def forward(self, x):
        return torch.stack([torch.zeros_like(x[..., 0]), self.w * (x[..., 4] - 0.5)], dim=-1)


def test_point_labeller_gives_each_cube_the_mean_feature_of_its_points(tmp_path):
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.learn3d.features import FeatureSpec

    rng = np.random.default_rng(0)
    cubes = np.unique(np.c_[rng.integers(-120, 120, (800, 2)), rng.integers(0, 30, 800)], axis=0)
    centres = (cubes + 0.5) * 0.1                                           # 0.1 m cubes from the sensor
    xyz = np.concatenate([centres - 0.02, centres + 0.02])                  # two points per cube
    high = rng.uniform(0.75, 1.0, len(centres))                             # one bright point per cube
    low = rng.uniform(0.0, 0.5, len(centres))                               # and one dim
    intensity = np.concatenate([high, low]).astype(np.float32)
    path = tmp_path / "f.pt"
    net = DGPointNet(NetConfig(num_classes=2, k=6, in_channels=5).scaled(0.125))
    save_weights(path, net, ModelInfo(net.config, BlockConfig(6.0, 128), ClassMap(("dim", "bright")),
                                      features=(FeatureSpec("intensity", 1),)))
    labeller = PointLabeller(path)
    labeller.net = FeatureLogit()
    labels = labeller.predict(PointCloud(xyz, {"intensity": intensity})).labels
    mean_bright = (high + low) / 2 > 0.5
    assert np.array_equal(labels, np.tile(mean_bright, 2).astype(np.int32))   # both points: their cube's mean
    assert 0.2 < mean_bright.mean() < 0.8                                     # ... which differs from each point's
    with pytest.raises(ValueError, match=r"reads the fields \['intensity'\]"):
        labeller.predict(xyz)
