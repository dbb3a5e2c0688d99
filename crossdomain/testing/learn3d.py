"""The reference formulation of DGPointNet's layers, as the PointNet and DGCNN reference code
writes them, run on the parameters of a :class:`~crossdomain.learn3d.net.DGPointNet`.

EdgeConv builds every edge feature [x_j - x_i, x_i] (B, N, k, 2C) and applies its first layer
to each; kNN is the DGCNN code's -||x_i - x_j||^2 top-k with autograd on; the head repeats the
global feature at every point and applies its first layer to the concatenation. The network
must give the same outputs (to float rounding) and gradients; ``benchmarks/learn3d.py`` times
both.
"""

from __future__ import annotations

from typing import Any


def knn_reference(x: Any, k: int) -> Any:
    """DGCNN's ``knn``: (B, N, k) indices of the largest -||x_i - x_j||^2 over (B, N, C) ``x``."""
    inner = -2 * x @ x.transpose(1, 2)
    sq = (x ** 2).sum(dim=-1, keepdim=True)
    pairwise = -sq - inner - sq.transpose(1, 2)
    return pairwise.topk(k=min(k, x.shape[1]), dim=-1).indices


def edge_conv_reference(edge: Any, x: Any, idx: Any) -> Any:
    """One EdgeConv by the concatenation: MLP([x_j - x_i, x_i]) per edge, max over j."""
    import torch

    from crossdomain.learn3d.net import gather_neighbours

    neighbours = gather_neighbours(x, idx)
    centre = x.unsqueeze(2).expand_as(neighbours)
    e = edge.first(torch.cat([neighbours - centre, centre], dim=-1))
    return edge.rest(e).max(dim=2).values


def forward_reference(net: Any, x: Any, *, knn: Any = None) -> Any:
    """(B, N, C) logits of ``net`` on (B, N, 4) ``x`` by the reference formulation.

    ``knn(h, k)`` gives the neighbour indices (:func:`knn_reference` when None; pass
    ``crossdomain.learn3d.net.knn_indices`` to compare the layers on the same graph).
    """
    import torch

    knn = knn_reference if knn is None else knn
    if net.input_tnet is not None:
        pn_in = torch.cat([x[..., :3] @ net.input_tnet(x[..., :3]), x[..., 3:]], dim=-1)
    else:
        pn_in = x
    f = net.mlp1(pn_in)
    if net.feature_tnet is not None:
        f = f @ net.feature_tnet(f)
    pn_global = net.mlp2(f).max(dim=1).values
    outs, h = [], x
    for i, edge in enumerate(net.edges):
        idx = knn(h[..., :3] if i == 0 else h, net.config.k)
        h = edge_conv_reference(edge, h, idx)
        outs.append(h)
    edge_local = torch.cat(outs, dim=-1)
    edge_global = net.edge_global(edge_local).max(dim=1).values
    N = x.shape[1]
    glob = torch.cat([pn_global, edge_global], dim=-1).unsqueeze(1).expand(-1, N, -1)
    h = net.head_rest(net.head_first(torch.cat([f, edge_local, glob], dim=-1)))
    return net.classifier(net.dropout(h))


def predict_padded_reference(points: Any, net: Any, *, blocks: Any, seed: int = 0,
                             features: Any = None) -> tuple[Any, Any]:
    """(labels (N,) int32, score (N,) float32) of a cloud as ``predict_labels`` gave them before it
    ran padded blocks on their distinct points: every block subset padded to P points
    (:meth:`~crossdomain.learn3d.blocks.BlockSubset.padded`), one forward pass each, the
    softmax probabilities of the distinct points averaged per point over their blocks;
    ``features`` (N, F) float32 input features appended to each point's channels."""
    import numpy as np
    import torch

    from crossdomain.learn3d.blocks import CellIndex, inference_rows, scene_z_range

    xyz = np.asarray(points, np.float64)
    net = net.eval()
    index = CellIndex.build(xyz, blocks.block_size_m / 2)
    acc = np.zeros((len(xyz), net.config.num_classes), np.float64)
    with torch.inference_mode():
        for _, subsets in inference_rows(xyz, index, blocks, scene_z_range(xyz), seed, features=features):
            for s in subsets:
                prob = torch.softmax(net(torch.from_numpy(s.padded())[None]), dim=-1)[0].numpy()
                acc[s.points] += prob[:len(s.points)]
    return acc.argmax(axis=1).astype(np.int32), (acc.max(axis=1) / acc.sum(axis=1)).astype(np.float32)


def lidar_scan(n: int, *, reach_m: float = 15.0, walls: int = 1, seed: int = 0) -> Any:
    """(n, 3) float64 points of a lidar-like scan about its sensor at the origin, reaching
    ``reach_m``: ground 1 m below the sensor (uniform over the disc), a wall along y = 6 m
    (a quarter of the points; a fifth each with ``walls=2``, the second along x = -9 m)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    r = reach_m * np.sqrt(rng.uniform(0.002 * (15.0 / reach_m) ** 2, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    xyz = np.c_[r * np.cos(a), r * np.sin(a), rng.normal(-1.0, 0.02, n)]
    k = n // 4 if walls == 1 else n // 5
    xyz[:k, 1], xyz[:k, 2] = 6 + rng.normal(0, 0.01, k), rng.uniform(-1, 3, k)
    if walls == 2:
        xyz[k:2 * k, 0], xyz[k:2 * k, 2] = -9 + rng.normal(0, 0.01, k), rng.uniform(-1, 4, k)
    return xyz
