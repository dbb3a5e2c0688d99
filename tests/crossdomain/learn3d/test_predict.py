"""Inference: every point labelled, votes averaged over the overlapping blocks, the labeller."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.learn3d.blocks import CellIndex  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, NetConfig  # noqa: E402
from crossdomain.learn3d.net import DGPointNet  # noqa: E402
from crossdomain.learn3d.predict import PointLabeller, predict_labels  # noqa: E402
from crossdomain.learn3d.weights import ModelInfo, load_model, save_weights  # noqa: E402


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
    labeller = PointLabeller(path)
    xyz = cloud(500)
    labels = labeller(xyz)
    assert labeller.class_map == cm and labels.shape == (500,) and labels.dtype == np.int32
    expect = predict_labels(xyz, net, blocks=BlockConfig(12.0, 128))
    assert np.array_equal(labels, expect.labels)
    # the frame does not matter: a shifted scan gets the same labels
    assert np.array_equal(labeller(xyz - xyz.min(axis=0)), labels)
