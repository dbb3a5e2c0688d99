"""The five architectures: shapes, permutation equivariance, input channels, weights that say which
network they are; the attention and gating modules against plain torch written here."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.core.errors import FileFormatError  # noqa: E402
from crossdomain.learn3d.arch_configs import ARCHS, build_network  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, ContextualConfig, NetConfig, PointNet2Config  # noqa: E402
from crossdomain.learn3d.contextual import ChannelAttention, Gate, GatedFusion, GraphAttention, SpatialAttention  # noqa: E402
from crossdomain.learn3d.features import FeatureSpec  # noqa: E402
from crossdomain.learn3d.pointnet2 import farthest_point_sample  # noqa: E402
from crossdomain.learn3d.weights import ModelInfo, load_model, save_weights  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def config(arch: str, in_channels: int = 4, num_classes: int = 3):
    if arch == "pointnet2":
        return PointNet2Config(num_classes=num_classes, in_channels=in_channels).scaled(0.125)
    if arch == "contextual":
        return ContextualConfig(num_classes=num_classes, in_channels=in_channels, enrich_k=8,
                                attention_k=6).scaled(0.125)
    return NetConfig(num_classes=num_classes, in_channels=in_channels, k=8).scaled(0.125)


def block(n=96, channels=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(2, n, channels, generator=g) * torch.tensor([4.0, 4.0, 2.0] + [1.0] * (channels - 3))


@pytest.mark.parametrize("arch", sorted(ARCHS))
def test_shapes_and_input_channels(arch):
    torch.manual_seed(0)
    net = build_network(arch, config(arch, in_channels=7))
    logits, trans = net(block(channels=7), return_transform=True)   # training mode: BatchNorm on the batch
    assert logits.shape == (2, 96, 3) and torch.isfinite(logits).all()
    assert (trans is None) == (arch not in ("dgpointnet", "pointnet"))
    logits.sum().backward()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)
    with pytest.raises(ValueError, match=r"expected shape \(B, N, 7\)"):
        net(block(channels=4))


@pytest.mark.parametrize("arch", sorted(ARCHS))
def test_permutation_equivariance(arch):
    torch.manual_seed(1)
    net = build_network(arch, config(arch, in_channels=5)).eval()
    x = block(channels=5, seed=2)
    perm = torch.randperm(x.shape[1], generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        a, b = net(x)[:, perm], net(x[:, perm])
    assert torch.allclose(a, b, atol=1e-5), float((a - b).abs().max())


@pytest.mark.parametrize("arch", sorted(ARCHS))
def test_weights_record_the_architecture_and_features(arch, tmp_path):
    torch.manual_seed(2)
    net = build_network(arch, config(arch, in_channels=5, num_classes=2)).eval()
    info = ModelInfo(net.config, BlockConfig(block_size_m=4.0, num_points=64), ClassMap(("road", "marking")),
                     arch=arch, features=(FeatureSpec("intensity", 1),))
    save_weights(tmp_path / "m.pt", net, info)
    data = torch.load(tmp_path / "m.pt", weights_only=True)
    assert data["arch"] == arch and data["features"] == [["intensity", 1]] and data["net"]["in_channels"] == 5
    again, got = load_model(tmp_path / "m.pt")
    assert got.arch == arch and got.features == info.features and got.net == net.config
    x = block(n=64, channels=5)
    with torch.no_grad():
        assert torch.equal(again(x), net(x))
    other = "contextual" if arch == "pointnet2" else "pointnet2"
    torch.save({**data, "arch": other, "net": {"num_classes": 2, "in_channels": 5}}, tmp_path / "wrong.pt")
    with pytest.raises(FileFormatError, match="does not fit|size mismatch|missing|unexpected"):
        load_model(tmp_path / "wrong.pt")
    torch.save({**data, "features": []}, tmp_path / "nofeat.pt")
    with pytest.raises(FileFormatError, match="5 input channels but features"):
        load_model(tmp_path / "nofeat.pt")


def test_farthest_point_sampling_matches_a_loop():
    pts = np.random.default_rng(0).uniform(0, 1, (50, 3))
    start = int(np.argmax(((pts - pts.mean(0)) ** 2).sum(1)))
    chosen, dist = [start], np.full(50, np.inf)
    for _ in range(11):
        dist = np.minimum(dist, ((pts - pts[chosen[-1]]) ** 2).sum(1))
        chosen.append(int(np.argmax(dist)))
    got = farthest_point_sample(torch.tensor(pts[None], dtype=torch.float64), 12)
    assert got[0].tolist() == chosen


def test_gate_is_a_convex_mix_by_a_sigmoid_of_both():
    torch.manual_seed(0)
    gate = Gate(6)
    h, c = torch.randn(2, 9, 6), torch.randn(2, 9, 6)
    W, b = gate.linear.weight, gate.linear.bias
    g = 1.0 / (1.0 + torch.exp(-(h @ W[:, :6].T + c @ W[:, 6:].T + b)))
    assert torch.allclose(gate(h, c), g * h + (1 - g) * c, atol=1e-6)
    assert torch.allclose(b, torch.full((6,), 2.0))          # starts carrying the point's own features


def test_gated_fusion_against_a_loop_over_points():
    torch.manual_seed(0)
    m = GatedFusion(5, 8, k=4).eval()
    for layer in (m.point, m.neighbour):   # non-trivial BatchNorm statistics
        layer.bn.running_mean.uniform_(-0.5, 0.5)
        layer.bn.running_var.uniform_(0.5, 2.0)
    x = block(n=20, channels=5, seed=4)

    def layer(lyr, v):  # Linear (no bias) + BatchNorm in eval mode + ReLU, written out
        bn = lyr.bn
        y = v @ lyr.linear.weight.T
        return torch.relu((y - bn.running_mean) / torch.sqrt(bn.running_var + bn.eps) * bn.weight + bn.bias)

    with torch.no_grad():
        got = m(x)
        for bi in range(2):
            xyz = x[bi, :, :3]
            h = layer(m.point, x[bi])
            for i in range(20):
                d = ((xyz - xyz[i]) ** 2).sum(1)
                nbrs = torch.argsort(d)[:4]
                c = torch.stack([layer(m.neighbour, torch.cat([h[j], xyz[j] - xyz[i]])) for j in nbrs]).amax(0)
                g = torch.sigmoid(m.gate.linear(torch.cat([h[i], c])))
                assert torch.allclose(got[bi, i], g * h[i] + (1 - g) * c, atol=1e-5)


def test_graph_attention_against_a_loop_over_neighbours():
    torch.manual_seed(0)
    gat = GraphAttention(6)
    f = torch.randn(2, 7, 6)
    idx = torch.randint(0, 7, (2, 7, 3))
    W, a1, a2 = gat.w.weight, gat.a_self.weight[0], gat.a_nbr.weight[0]
    got = gat(f, idx)
    for b in range(2):
        for i in range(7):
            z_i = W @ f[b, i]
            zs = [W @ f[b, j] for j in idx[b, i]]
            e = torch.stack([torch.nn.functional.leaky_relu(a1 @ z_i + a2 @ z_j, 0.2) for z_j in zs])
            alpha = torch.exp(e) / torch.exp(e).sum()
            want = f[b, i] + torch.nn.functional.elu(sum(a * z for a, z in zip(alpha, zs)))
            assert torch.allclose(got[b, i], want, atol=1e-5)


def test_channel_and_spatial_attention_against_their_formulas():
    torch.manual_seed(0)
    ca, sa = ChannelAttention(32, reduction=4), SpatialAttention(32)
    assert ca.fc1.out_features == 8 and ChannelAttention(32, reduction=16).fc1.out_features == 4   # at least 4
    f = torch.randn(3, 11, 32)
    for b in range(3):
        squeeze = f[b].sum(0) / 11
        hidden = torch.clamp(ca.fc1.weight @ squeeze + ca.fc1.bias, min=0)
        want = 1 / (1 + torch.exp(-(ca.fc2.weight @ hidden + ca.fc2.bias)))
        assert torch.allclose(ca(f)[b], want, atol=1e-6)
        for i in range(11):
            w = 1 / (1 + torch.exp(-(sa.linear.weight[0] @ f[b, i] + sa.linear.bias[0])))
            assert torch.allclose(sa(f)[b, i, 0], w, atol=1e-6)
