"""The faster inference keeps the outputs: padded blocks run on their distinct points give the
padded forward's scores (the previous implementation, kept in crossdomain.testing.learn3d)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.learn3d.blocks import CellIndex, inference_rows, scene_z_range  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, NetConfig  # noqa: E402
from crossdomain.learn3d.net import DGPointNet, knn_indices  # noqa: E402
from crossdomain.learn3d.predict import predict_labels  # noqa: E402
from crossdomain.testing.learn3d import predict_padded_reference  # noqa: E402


def mixed_density_cloud(seed=0):
    """Dense ground patches, a sparse fringe and a few isolated points: blocks over-full, padded
    and nearly empty."""
    rng = np.random.default_rng(seed)
    dense = np.c_[rng.normal(6, 2, (1500, 2)), rng.normal(0, 0.05, 1500)]
    wall = np.c_[rng.uniform(0, 24, 600), rng.normal(9, 0.02, 600), rng.uniform(0, 3, 600)]
    sparse = np.c_[rng.uniform(0, 24, (150, 2)), rng.uniform(0, 2, 150)]
    return np.concatenate([dense, wall, sparse, [[23.9, 0.1, 5.0], [0.2, 14.0, 1.0]]]) + [300_000.0, 5_000_000.0, 40.0]


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(7)
    net = DGPointNet(NetConfig(num_classes=4, k=10).scaled(0.125))
    for m in net.modules():  # statistics far from the identity, so the folding and the graph matter
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2)
    return net.eval()


@pytest.mark.parametrize("threads", [1, 2])
def test_predict_equals_the_padded_forward_of_every_block(net, threads):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        xyz = mixed_density_cloud()
        blocks = BlockConfig(block_size_m=6.0, num_points=256)
        sizes = [len(s.points) for _, ss in inference_rows(xyz, CellIndex.build(xyz, 3.0), blocks, scene_z_range(xyz))
                 for s in ss]
        assert min(sizes) < 10 and max(sizes) > 128 and len(sizes) > 20  # split, padded, near-empty
        labels, score = predict_padded_reference(xyz, net, blocks=blocks)
        got = predict_labels(xyz, net, blocks=blocks, batch_size=4)
    finally:
        torch.set_num_threads(before)
    assert np.abs(got.score - score).max() <= 1e-5
    assert np.array_equal(got.labels, labels)


def test_counts_give_the_padded_blocks_logits_and_graph(net):
    rng = np.random.default_rng(3)
    for m in (1, 7, 60):
        f = rng.uniform(-3, 3, (2, m, 4)).astype(np.float32)
        counts = 1 + np.stack([np.bincount(rng.integers(0, m, 64 - m), minlength=m) for _ in range(2)])
        padded = np.stack([np.concatenate([f[b], f[b][np.repeat(np.arange(m), counts[b] - 1)]]) for b in range(2)])
        with torch.no_grad():
            want = net(torch.from_numpy(padded))[:, :m]
            got = net(torch.from_numpy(f), counts=torch.from_numpy(counts))
        assert torch.allclose(got, want, atol=1e-5), m
    # the graph: the nearest points while the copies before them number fewer than k
    x = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]]])
    idx = knn_indices(x, 3, torch.tensor([[1, 2, 1, 1]]))
    assert idx[0, 0].tolist() == [0, 1, 0]      # itself and the point counted twice make 3
    assert idx[0, 3].tolist() == [3, 2, 1]
    assert knn_indices(x, 3, torch.tensor([[3, 1, 1, 1]]))[0, 0].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="counts: only in eval mode"):
        net.train()(torch.from_numpy(f), counts=torch.from_numpy(counts))
    net.eval()


def _narrow(arch, in_channels):
    from crossdomain.learn3d.arch_configs import build_network

    torch.manual_seed(11)
    return build_network(arch, NetConfig(num_classes=3, k=6, in_channels=in_channels).scaled(0.125)).eval()


@pytest.mark.parametrize("arch", ["dgpointnet", "dgcnn", "ensemble"])
def test_input_features_with_counts_or_padded_blocks_give_the_padded_forward(arch):
    from crossdomain.learn3d.ensemble_net import Ensemble

    xyz = mixed_density_cloud(1)
    feats = np.random.default_rng(2).uniform(0, 1, (len(xyz), 2)).astype(np.float32)
    net = Ensemble([_narrow("dgpointnet", 6), _narrow("dgpointnet", 6)]).eval() if arch == "ensemble" else _narrow(arch, 6)
    assert getattr(net, "counts_aware", False) == (arch != "dgcnn")  # dgcnn is given the padded blocks
    blocks = BlockConfig(block_size_m=6.0, num_points=256)
    labels, score = predict_padded_reference(xyz, net, blocks=blocks, features=feats)
    got = predict_labels(xyz, net, blocks=blocks, batch_size=4, features=feats)
    assert np.abs(got.score - score).max() <= 1e-5
    assert np.array_equal(got.labels, labels)


def test_an_ensemble_of_networks_without_counts_refuses_them():
    from crossdomain.learn3d.ensemble_net import Ensemble

    net = Ensemble([_narrow("pointnet", 4), _narrow("pointnet", 4)])
    assert not net.counts_aware
    x, counts = torch.rand(1, 8, 4), torch.full((1, 8), 2)
    with pytest.raises(ValueError, match=r"counts: the members \(PointNetSeg\) do not take counts"):
        net(x, counts=counts)
