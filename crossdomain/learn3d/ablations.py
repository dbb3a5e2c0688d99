"""DGPointNet's two branches alone, as segmentation networks: PointNet and DGCNN (imports torch).

Both read their sizes from :class:`~crossdomain.learn3d.config.NetConfig`, the fields DGPointNet
gives its branches, so ``--arch pointnet`` and ``--arch dgcnn`` at a ``--width`` are exactly the
branches of ``--arch dgpointnet`` at that width:

- :class:`PointNetSeg`, PointNet's segmentation network (Qi et al. 2017, their Fig. 2): input
  T-Net, shared MLP ``point_mlp1`` (64, 64), feature T-Net, shared MLP ``point_mlp2``
  (64, 128, 1024), max pooling; each point's local feature (after the feature transform)
  concatenated with the global one -> shared MLP ``head`` (the paper's 512, 256, 128) ->
  dropout -> C scores. The DGPointNet paper's first baseline.
- :class:`DGCNNSeg`, DGCNN's segmentation network (Wang et al. 2019, their Fig. 3): EdgeConv
  blocks ``edge_convs`` on the dynamic kNN graph (k = 20), their concatenated outputs -> a
  shared layer ``edge_global`` (1024) -> max pooling; local and global features -> ``head`` ->
  dropout -> C scores. DGCNN's own head is (256, 256, 128); ``head`` keeps DGPointNet's
  (512, 256, 128) so that the ablation changes one thing. Our ablation of DGPointNet.
"""

from __future__ import annotations

import torch
from torch import nn

from crossdomain.learn3d.config import NetConfig
from crossdomain.learn3d.net import Layer, TNet, check_input, edge_stack, knn_indices, shared_mlp


def _with_global(local: torch.Tensor, global_: torch.Tensor) -> torch.Tensor:
    """[local (B, N, L), global (B, G) repeated] -> (B, N, L + G)."""
    return torch.cat([local, global_.unsqueeze(1).expand(-1, local.shape[1], -1)], dim=-1)


class PointNetSeg(nn.Module):
    """PointNet's segmentation network; see the module docstring.

    Examples
    --------
    >>> net = PointNetSeg(NetConfig(num_classes=3).scaled(0.125)).eval()
    >>> net(torch.rand(2, 32, 4)).shape
    torch.Size([2, 32, 3])
    """

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = c = config
        self.input_tnet = TNet(3, c.tnet_mlp, c.tnet_fc) if c.input_transform else None
        self.mlp1 = shared_mlp(c.in_channels, c.point_mlp1)
        self.feature_tnet = TNet(c.point_mlp1[-1], c.tnet_mlp, c.tnet_fc) if c.feature_transform else None
        self.mlp2 = shared_mlp(c.point_mlp1[-1], c.point_mlp2)
        self.head = shared_mlp(c.point_mlp1[-1] + c.point_mlp2[-1], c.head)
        self.dropout = nn.Dropout(c.dropout)
        self.classifier = nn.Linear(c.head[-1], c.num_classes)

    def forward(self, x: torch.Tensor, *, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) logits (and the feature transform when ``return_transform``)."""
        check_input(x, self.config.in_channels)
        if self.input_tnet is not None:
            x = torch.cat([x[..., :3] @ self.input_tnet(x[..., :3]), x[..., 3:]], dim=-1)
        f = self.mlp1(x)
        trans = None
        if self.feature_tnet is not None:
            trans = self.feature_tnet(f)
            f = f @ trans
        g = self.mlp2(f).amax(dim=1)
        logits = self.classifier(self.dropout(self.head(_with_global(f, g))))
        return (logits, trans) if return_transform else logits


class DGCNNSeg(nn.Module):
    """DGCNN's segmentation network; see the module docstring.

    Examples
    --------
    >>> net = DGCNNSeg(NetConfig(num_classes=3, k=4).scaled(0.125)).eval()
    >>> net(torch.rand(2, 32, 4)).shape
    torch.Size([2, 32, 3])
    """

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = c = config
        self.edges, edge_dim = edge_stack(c)
        self.edge_global = Layer(edge_dim, c.edge_global, leaky=True)
        self.head = shared_mlp(edge_dim + c.edge_global, c.head)
        self.dropout = nn.Dropout(c.dropout)
        self.classifier = nn.Linear(c.head[-1], c.num_classes)

    def forward(self, x: torch.Tensor, *, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) logits (and None for the transform when ``return_transform``)."""
        check_input(x, self.config.in_channels)
        outs, h = [], x
        for i, edge in enumerate(self.edges):
            h = edge(h, knn_indices(h[..., :3] if i == 0 else h, self.config.k))
            outs.append(h)
        local = torch.cat(outs, dim=-1)
        g = self.edge_global(local).amax(dim=1)
        logits = self.classifier(self.dropout(self.head(_with_global(local, g))))
        return (logits, None) if return_transform else logits
