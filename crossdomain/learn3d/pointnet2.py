"""PointNet++ (Qi, Yi, Su & Guibas 2017, "PointNet++: deep hierarchical feature learning on point
sets in a metric space"), its single-scale-grouping segmentation network, in plain torch.

The DGPointNet paper's second baseline. Set abstraction levels (sampling, grouping, a shared
MLP on [x_j - x_c, f_j] and max pooling over each group) halve the points by ``sample_ratio``
again and again; feature propagation levels interpolate each level's features back onto the
finer one (inverse-distance weights of the 3 nearest coarse points, the paper's Eq. 2) and
concatenate that level's own features (the skip links), then a shared MLP.

Sizes (:class:`~crossdomain.learn3d.config.PointNet2Config`) are those of the paper's
ScanNet / S3DIS segmentation network (its appendix B): four set abstractions with MLPs
(32, 32, 64), (64, 64, 128), (128, 128, 256), (256, 256, 512) keeping 1024, 256, 64 and 16 of
4096 points (``sample_ratio`` 4: the same 1/4 per level at any block size) and 32 points per
group; feature propagation MLPs (256, 256), (256, 256), (256, 128), (128, 128, 128); a 128-wide
layer, dropout 0.5 and the classifier.

Two choices of ours, both to make it independent of the block's size and point density:

- centres are picked by farthest point sampling (the paper's), starting from the point
  farthest from the block's centroid rather than from the first point, so that the network is
  permutation equivariant;
- groups are the ``group_k`` nearest points of each centre (the paper's kNN variant) rather
  than a ball query, whose radii (0.1 to 0.8 in its unit blocks) would have to follow our
  10 m blocks and the sensor's density.
"""

from __future__ import annotations

import torch
from torch import nn

from crossdomain.learn3d.config import PointNet2Config
from crossdomain.learn3d.net import check_input, shared_mlp


def gather_rows(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of ``x`` (B, N, C) at ``idx`` (B, ...) -> (B, ..., C).

    Examples
    --------
    >>> x = torch.arange(12.0).view(2, 3, 2)
    >>> gather_rows(x, torch.tensor([[2, 0], [1, 1]])).tolist()
    [[[4.0, 5.0], [0.0, 1.0]], [[8.0, 9.0], [8.0, 9.0]]]
    """
    B, N, C = x.shape
    flat = idx.reshape(B, -1) + torch.arange(B, device=x.device).view(B, 1) * N
    return x.reshape(B * N, C)[flat.reshape(-1)].view(*idx.shape, C)


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """(B, m) indices of ``m`` points of ``xyz`` (B, N, 3) by farthest point sampling, starting
    from the point farthest from the centroid (so the choice does not depend on the order).

    Examples
    --------
    >>> pts = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [10, 0, 0], [0.1, 0, 0]]])
    >>> farthest_point_sample(pts, 2).tolist()
    [[2, 0]]
    """
    B, N, _ = xyz.shape
    m = min(m, N)
    with torch.no_grad():
        out = torch.empty((B, m), dtype=torch.int64, device=xyz.device)
        far = ((xyz - xyz.mean(dim=1, keepdim=True)) ** 2).sum(-1).argmax(dim=1)
        dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
        rows = torch.arange(B, device=xyz.device)
        for i in range(m):
            out[:, i] = far
            d = ((xyz - xyz[rows, far].unsqueeze(1)) ** 2).sum(-1)
            dist = torch.minimum(dist, d)
            far = dist.argmax(dim=1)
    return out


def knn_between(queries: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(indices (B, M, k), squared distances (B, M, k)) of the k nearest ``points`` (B, N, 3) of
    each of ``queries`` (B, M, 3), nearest first; k is clipped to N. Without autograd.

    Examples
    --------
    >>> pts = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [3, 0, 0]]])
    >>> idx, d2 = knn_between(torch.tensor([[[0.9, 0, 0]]]), pts, 5)
    >>> idx.tolist(), [round(v, 2) for v in d2.ravel().tolist()]
    ([[[1, 0, 2]]], [0.01, 0.81, 4.41])
    """
    k = min(k, points.shape[1])
    with torch.no_grad():
        d = torch.cdist(queries, points) ** 2
        dist, idx = d.topk(k, dim=-1, largest=False, sorted=True)
    return idx, dist


class SetAbstraction(nn.Module):
    """Sampling + kNN grouping + shared MLP on [x_j - x_c, f_j] + max over the group.

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> sa = SetAbstraction(4, (8, 16), ratio=4, k=3).eval()
    >>> xyz = torch.rand(2, 16, 3)
    >>> centres, f = sa(xyz, torch.rand(2, 16, 4))
    >>> centres.shape, f.shape
    (torch.Size([2, 4, 3]), torch.Size([2, 4, 16]))
    """

    def __init__(self, c_in: int, mlp: tuple[int, ...], *, ratio: int, k: int) -> None:
        super().__init__()
        self.mlp = shared_mlp(3 + c_in, mlp)
        self.ratio, self.k = ratio, k

    def forward(self, xyz: torch.Tensor, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3), (B, N, C) -> centres (B, M, 3), features (B, M, C_out); M = max(1, N // ratio)."""
        centres = gather_rows(xyz, farthest_point_sample(xyz, max(1, xyz.shape[1] // self.ratio)))
        idx, _ = knn_between(centres, xyz, self.k)
        grouped = torch.cat([gather_rows(xyz, idx) - centres.unsqueeze(2), gather_rows(f, idx)], dim=-1)
        return centres, self.mlp(grouped).amax(dim=2)


class FeaturePropagation(nn.Module):
    """Inverse-distance interpolation of coarse features onto fine points (3 nearest), the fine
    points' own features concatenated (the skip link), a shared MLP.

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> fp = FeaturePropagation(16, 4, (8,)).eval()
    >>> fine, coarse = torch.rand(2, 16, 3), torch.rand(2, 4, 3)
    >>> fp(fine, coarse, torch.rand(2, 16, 4), torch.rand(2, 4, 16)).shape
    torch.Size([2, 16, 8])
    """

    def __init__(self, c_coarse: int, c_skip: int, mlp: tuple[int, ...]) -> None:
        super().__init__()
        self.mlp = shared_mlp(c_coarse + c_skip, mlp)

    def forward(self, fine_xyz: torch.Tensor, coarse_xyz: torch.Tensor, fine_f: torch.Tensor,
                coarse_f: torch.Tensor) -> torch.Tensor:
        idx, d2 = knn_between(fine_xyz, coarse_xyz, 3)
        w = 1.0 / (d2.sqrt() + 1e-8)
        w = w / w.sum(dim=-1, keepdim=True)
        up = (gather_rows(coarse_f, idx) * w.unsqueeze(-1)).sum(dim=2)
        return self.mlp(torch.cat([up, fine_f], dim=-1))


def encoder_decoder(c_in: int, sa_mlps, fp_mlps, *, ratio: int, k: int) -> tuple[nn.ModuleList, nn.ModuleList]:
    """The set abstraction and feature propagation levels of PointNet++ on ``c_in`` input channels.

    Examples
    --------
    >>> sa, fp = encoder_decoder(4, [(8,), (16,)], [(16,), (8,)], ratio=4, k=3)
    >>> [s.mlp[-1].linear.out_features for s in sa], [f.mlp[0].linear.in_features for f in fp]
    ([8, 16], [24, 20])
    """
    sas, dims, c = [], [c_in], c_in
    for mlp in sa_mlps:
        sas.append(SetAbstraction(c, mlp, ratio=ratio, k=k))
        c = mlp[-1]
        dims.append(c)
    fps = []
    for i, mlp in enumerate(fp_mlps):
        fps.append(FeaturePropagation(c, dims[-2 - i], mlp))
        c = mlp[-1]
    return nn.ModuleList(sas), nn.ModuleList(fps)


class PointNet2Seg(nn.Module):
    """PointNet++ segmentation network; see the module docstring.

    Examples
    --------
    >>> net = PointNet2Seg(PointNet2Config(num_classes=3).scaled(0.125)).eval()
    >>> net(torch.rand(2, 64, 4)).shape
    torch.Size([2, 64, 3])
    """

    def __init__(self, config: PointNet2Config) -> None:
        super().__init__()
        self.config = c = config
        self.sa, self.fp = encoder_decoder(c.in_channels, c.sa_mlps, c.fp_mlps, ratio=c.sample_ratio, k=c.group_k)
        self.head = shared_mlp(c.fp_mlps[-1][-1], c.head)
        self.dropout = nn.Dropout(c.dropout)
        self.classifier = nn.Linear(c.head[-1], c.num_classes)

    def forward(self, x: torch.Tensor, *, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) logits (and None for the transform when ``return_transform``)."""
        check_input(x, self.config.in_channels)
        levels = [(x[..., :3].contiguous(), x)]
        for sa in self.sa:
            levels.append(sa(*levels[-1]))
        f = levels[-1][1]
        for i, fp in enumerate(self.fp):
            (fine_xyz, fine_f), coarse_xyz = levels[-2 - i], levels[-1 - i][0]
            f = fp(fine_xyz, coarse_xyz, fine_f, f)
        logits = self.classifier(self.dropout(self.head(f)))
        return (logits, None) if return_transform else logits
