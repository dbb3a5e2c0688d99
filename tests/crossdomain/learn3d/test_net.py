"""DGPointNet: shapes, permutation equivariance, the reference formulation, kNN, configs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.errors import ValidationError  # noqa: E402
from crossdomain.learn3d.config import NetConfig  # noqa: E402
from crossdomain.learn3d.net import DGPointNet, knn_indices, parameter_count, transform_regulariser  # noqa: E402
from crossdomain.testing.learn3d import forward_reference, knn_reference  # noqa: E402

TINY = NetConfig(num_classes=3, k=6).scaled(0.125)


def test_untrained_output_shapes_default_and_tiny():
    torch.manual_seed(0)
    net = DGPointNet(NetConfig(num_classes=5)).eval()  # the published sizes
    x = torch.rand(2, 40, 4)
    logits, trans = net(x, return_transform=True)
    assert logits.shape == (2, 40, 5) and logits.dtype == torch.float32
    assert trans.shape == (2, 64, 64)
    assert parameter_count(net) == 4_377_166  # docs/learn3d.md
    tiny = DGPointNet(TINY).eval()
    assert tiny(torch.rand(3, 17, 4)).shape == (3, 17, 3)
    with pytest.raises(ValueError, match=r"x: expected shape \(B, N, 4\)"):
        tiny(torch.rand(3, 17, 3))


def test_per_point_outputs_are_permutation_equivariant():
    torch.manual_seed(1)
    net = DGPointNet(TINY).eval()
    x = torch.rand(2, 50, 4)
    perm = torch.randperm(50)
    with torch.no_grad():
        a = net(x)[:, perm]
        b = net(x[:, perm])
    assert torch.allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_rearranged_layers_equal_the_reference_formulation(mode):
    torch.manual_seed(2)
    net = DGPointNet(NetConfig(num_classes=3, k=6, dropout=0.0).scaled(0.125))
    getattr(net, mode)()
    x = torch.rand(3, 64, 4)
    ours = net(x)
    ref = forward_reference(net, x, knn=knn_indices)
    assert torch.allclose(ours, ref, atol=1e-5)
    g_ours = torch.autograd.grad(ours.square().sum(), list(net.parameters()))
    g_ref = torch.autograd.grad(ref.square().sum(), list(net.parameters()))
    for a, b in zip(g_ours, g_ref):
        assert float((a - b).norm()) <= 1e-4 * float(a.norm()) + 1e-4  # rounding: (near-)zero gradients differ by ~1e-5
    if mode == "eval":  # the reference's own kNN picks the same neighbours on general points
        assert torch.allclose(ours, forward_reference(net, x), atol=1e-5)


def test_knn_indices_match_brute_force_with_self_first():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 30, 5)).astype(np.float32)
    idx = knn_indices(torch.from_numpy(x), 7).numpy()
    for b in range(2):
        d = ((x[b, :, None] - x[b, None]) ** 2).sum(-1)
        expect = np.argsort(d, axis=1, kind="stable")[:, :7]
        assert (idx[b] == expect).all()
        assert (idx[b, :, 0] == np.arange(30)).all()
    assert torch.equal(torch.from_numpy(idx), knn_reference(torch.from_numpy(x), 7))
    assert knn_indices(torch.from_numpy(x[:, :4]), 20).shape == (2, 4, 4)  # k clipped to N


def test_knn_of_xyz_by_kd_tree_matches_brute_force_and_puts_copies_after_the_point():
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 10, size=(2, 200, 3)).astype(np.float32)
    x[:, 150:] = x[:, :50]  # a padded block: 50 points twice
    idx = knn_indices(torch.from_numpy(x), 9).numpy()  # three channels on the CPU: the k-d tree
    n = np.arange(200)
    copy = np.where(n < 50, n + 150, np.where(n >= 150, n - 150, -1))  # each point's copy, -1: none
    for b in range(2):
        d = ((x[b, :, None].astype(np.float64) - x[b, None]) ** 2).sum(-1)
        assert (idx[b, :, 0] == n).all()
        assert (idx[b, copy >= 0, 1] == copy[copy >= 0]).all()  # the copy at distance 0 comes right after
        got = np.take_along_axis(d, idx[b], axis=1)
        assert np.allclose(got, np.sort(d, axis=1)[:, :9])  # the 9 nearest distances, nearest first
    feats = torch.from_numpy(np.concatenate([x, x[..., :1]], axis=-1))  # four channels: addmm + topk
    d4 = ((feats[0, :, None].double() - feats[0, None].double()) ** 2).sum(-1).numpy()
    i4 = knn_indices(feats, 9)[0].numpy()
    assert (i4[:, 0] == np.arange(200)).all()
    assert np.allclose(np.take_along_axis(d4, i4, axis=1), np.sort(d4, axis=1)[:, :9], atol=1e-4)


def test_eval_folds_batchnorm_into_the_layers_without_changing_outputs(monkeypatch):
    from crossdomain.learn3d.net import Layer

    torch.manual_seed(5)
    net = DGPointNet(NetConfig(num_classes=3, k=6).scaled(0.125))
    for m in net.modules():  # BatchNorm statistics and affine parameters far from the identity
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.5, 2)
            m.weight.data.uniform_(-2, 2)
            m.bias.data.uniform_(-1, 1)
    net.eval()
    x = torch.rand(2, 48, 4)
    with torch.no_grad():
        folded = net(x)
        monkeypatch.setattr(Layer, "folded", lambda self: None)  # BatchNorm applied as its own layer
        plain = net(x)
    assert torch.allclose(folded, plain, atol=1e-5)


def test_tnets_start_as_identity():
    net = DGPointNet(TINY).eval()
    _, trans = net(torch.rand(2, 20, 4), return_transform=True)
    assert torch.allclose(trans, torch.eye(trans.shape[1]).expand_as(trans))
    assert float(transform_regulariser(trans).detach()) == 0.0
    assert transform_regulariser(None) == 0.0


def test_net_config_validation_and_scaling():
    assert NetConfig(num_classes=2).scaled(0.5).edge_convs == ((32, 32), (32, 32), (32,))
    assert NetConfig(num_classes=2).scaled(0.01).head == (5, 4, 4)
    with pytest.raises(ValidationError, match="num_classes: expected at least 2"):
        NetConfig(num_classes=1)
    with pytest.raises(ValidationError, match="edge_convs: expected at least one EdgeConv"):
        NetConfig(edge_convs=())
    with pytest.raises(ValidationError, match="dropout"):
        NetConfig(dropout=1.0)
    deeper = NetConfig(num_classes=2, edge_convs=((8,), (8,), (8,), (8, 8)), k=4).scaled(1.0)
    assert len(DGPointNet(deeper).edges) == 4


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    torch.manual_seed(3)
    net = DGPointNet(TINY).eval()
    x = torch.rand(2, 64, 4)
    cpu = net(x)
    gpu = net.cuda()(x.cuda()).cpu()
    assert torch.allclose(cpu, gpu, atol=1e-4)
