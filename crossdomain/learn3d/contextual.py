"""The lane paper's segmentation network (``--arch contextual``), in plain torch.

Named after the paper's "contextual point representations". What the lane paper
(``../shared/papers/001_*.txt``, section III and Fig. 3) says, and what we chose where it is
silent (it gives no layer size, no neighbourhood size, no formula). Its wording follows Wang,
He & Ma's "Exploiting local and global structure for point cloud semantic segmentation with
contextual point representations" (NeurIPS 2019), whose backbone is PointNet++; where a choice
was needed we took PointNet++'s, GAT's (Velickovic et al. 2018) and CBAM's (Woo et al. 2018).

1. **Point enrichment by gated fusion** (paper: "a single innovative gated fusion on the point
   and its neighbours"). Each point's input channels go through a shared layer to ``enrich``
   (64, PointNet's first width) channels h_i; its ``enrich_k`` (16) nearest neighbours in x, y,
   z give a context c_i = max_j MLP([h_j, x_j - x_i]) (an EdgeConv-like aggregation); a learned
   gate g_i = sigmoid(W_g [h_i, c_i] + b_g) per channel mixes them:
   e_i = g_i * h_i + (1 - g_i) * c_i (:class:`GatedFusion`). Open: the gate's form, k, widths.
2. **Feature representation** (paper: "the typical encoder-decoder architecture with lateral
   connections"): PointNet++'s (:mod:`crossdomain.learn3d.pointnet2`) four set abstractions and
   four feature propagations with skip links, its sizes, over the enriched points; as in
   PointNet++, whose last skip link carries the input's own channels, the full-resolution
   level holds [input channels, enriched representation]. Open: which encoder-decoder; we took
   the one the NeurIPS paper builds on.
3. **Graph point net module with graph attention** (paper: "composing and updating each point's
   representation inside the local point cloud structure using the graph attention block"):
   after each encoder level, the centres' features are updated on their ``attention_k`` (16)
   nearest centres by one GAT head, z = W f, alpha_ij = softmax_j(LeakyReLU_0.2(a_1 . z_i +
   a_2 . z_j)), f_i' = f_i + ELU(sum_j alpha_ij z_j) (:class:`GraphAttention`; the residual keeps
   the encoder's features). Open: heads (1), graph (kNN on x, y, z), where it sits.
4. **Prediction with channel-wise and spatial-wise attention** (paper: "spatial- and
   channel-wise attention techniques to construct the ensuing semantic label for each
   point"): on the decoder's output F (B, N, C), CBAM's order: channel weights
   s = sigmoid(W_2 ReLU(W_1 mean_N F)) (squeeze-and-excitation, hidden C / ``reduction``, SE's
   16, at least 4; :class:`ChannelAttention`), then a weight per point
   a_i = sigmoid(w . (F s)_i + b) (:class:`SpatialAttention`), F' = F + (F s) a; then a shared
   layer (``head``, 128), dropout 0.5 and the classifier. Open: both attentions' forms, the
   residual.

The network is permutation equivariant (the sampling starts from the point farthest from the
block's centroid) and, with ``in_channels`` > 4, reads the input features
(:mod:`crossdomain.learn3d.features`) in every stage: the lane network sees paint.
"""

from __future__ import annotations

import torch
from torch import nn

from crossdomain.learn3d.config import ContextualConfig
from crossdomain.learn3d.net import Layer, check_input, knn_indices, shared_mlp
from crossdomain.learn3d.pointnet2 import encoder_decoder, gather_rows


class Gate(nn.Module):
    """e = g * h + (1 - g) * c with g = sigmoid(W [h, c] + b), per channel.

    b starts at 2 (g about 0.88): the point keeps its own representation until training finds
    its neighbours worth more (a highway network's carry bias); at 0 a point's paint would enter
    half diluted by its neighbourhood's, and the stripes of the tests take several times as
    many steps to learn.

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> gate = Gate(4)
    >>> h, c = torch.rand(2, 5, 4), torch.rand(2, 5, 4)
    >>> gate(h, c).shape, bool(torch.allclose(gate(h, h), h))
    (torch.Size([2, 5, 4]), True)
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.linear = nn.Linear(2 * channels, channels)
        nn.init.constant_(self.linear.bias, 2.0)

    def forward(self, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        g = torch.sigmoid(self.linear(torch.cat([h, c], dim=-1)))
        return g * h + (1.0 - g) * c


class GatedFusion(nn.Module):
    """Point enrichment: each point's representation gated with its neighbours' (step 1).

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> fusion = GatedFusion(5, 8, k=3).eval()
    >>> fusion(torch.rand(2, 10, 5)).shape
    torch.Size([2, 10, 8])
    """

    def __init__(self, c_in: int, width: int, k: int) -> None:
        super().__init__()
        self.point = Layer(c_in, width)
        self.neighbour = Layer(width + 3, width)
        self.gate = Gate(width)
        self.k = k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, C_in) -> (B, N, width); neighbours by x, y, z (the first three channels)."""
        xyz = x[..., :3].contiguous()
        h = self.point(x)
        idx = knn_indices(xyz, self.k)
        rel = gather_rows(xyz, idx) - xyz.unsqueeze(2)
        c = self.neighbour(torch.cat([gather_rows(h, idx), rel], dim=-1)).amax(dim=2)
        return self.gate(h, c)


class GraphAttention(nn.Module):
    """One graph attention head on a kNN graph with a residual (step 3).

    ``forward(f, idx)``: features (B, M, C) and neighbour indices (B, M, k) -> (B, M, C).

    Examples
    --------
    >>> from crossdomain.learn3d.net import knn_indices
    >>> _ = torch.manual_seed(0)
    >>> f = torch.rand(1, 6, 8)
    >>> GraphAttention(8)(f, knn_indices(torch.rand(1, 6, 3), 3)).shape
    torch.Size([1, 6, 8])
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.w = nn.Linear(channels, channels, bias=False)
        self.a_self = nn.Linear(channels, 1, bias=False)
        self.a_nbr = nn.Linear(channels, 1, bias=False)

    def forward(self, f: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        z = self.w(f)
        e = nn.functional.leaky_relu(self.a_self(z) + gather_rows(self.a_nbr(z), idx).squeeze(-1), 0.2)
        alpha = torch.softmax(e, dim=-1)                        # (B, M, k)
        agg = (alpha.unsqueeze(-1) * gather_rows(z, idx)).sum(dim=2)
        return f + nn.functional.elu(agg)


class ChannelAttention(nn.Module):
    """Squeeze-and-excitation over the points of a block: (B, N, C) -> (B, C) weights in (0, 1).

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> att = ChannelAttention(32, reduction=16)
    >>> att.fc1.out_features, att(torch.rand(2, 10, 32)).shape
    (4, torch.Size([2, 32]))
    """

    def __init__(self, channels: int, reduction: int) -> None:
        super().__init__()
        hidden = max(4, channels // reduction)
        self.fc1 = nn.Linear(channels, hidden)
        self.fc2 = nn.Linear(hidden, channels)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.fc2(torch.relu(self.fc1(f.mean(dim=1)))))


class SpatialAttention(nn.Module):
    """A weight in (0, 1) per point: (B, N, C) -> (B, N, 1).

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> a = SpatialAttention(8)(torch.rand(2, 10, 8))
    >>> a.shape, bool(((a > 0) & (a < 1)).all())
    (torch.Size([2, 10, 1]), True)
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.linear = nn.Linear(channels, 1)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.linear(f))


class ContextualNet(nn.Module):
    """The lane paper's network; see the module docstring.

    Examples
    --------
    >>> net = ContextualNet(ContextualConfig(num_classes=2, in_channels=5).scaled(0.125)).eval()
    >>> net(torch.rand(2, 64, 5)).shape
    torch.Size([2, 64, 2])
    """

    def __init__(self, config: ContextualConfig) -> None:
        super().__init__()
        self.config = c = config
        self.enrich = GatedFusion(c.in_channels, c.enrich, c.enrich_k)
        self.sa, self.fp = encoder_decoder(c.in_channels + c.enrich, c.sa_mlps, c.fp_mlps, ratio=c.sample_ratio,
                                           k=c.group_k)
        self.attention = nn.ModuleList(GraphAttention(m[-1]) for m in c.sa_mlps)
        width = c.fp_mlps[-1][-1]
        self.channel = ChannelAttention(width, c.reduction)
        self.spatial = SpatialAttention(width)
        self.head = shared_mlp(width, c.head)
        self.dropout = nn.Dropout(c.dropout)
        self.classifier = nn.Linear(c.head[-1], c.num_classes)

    def forward(self, x: torch.Tensor, *, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) logits (and None for the transform when ``return_transform``)."""
        check_input(x, self.config.in_channels)
        levels = [(x[..., :3].contiguous(), torch.cat([x, self.enrich(x)], dim=-1))]
        for sa, gat in zip(self.sa, self.attention):
            xyz, f = sa(*levels[-1])
            levels.append((xyz, gat(f, knn_indices(xyz, self.config.attention_k))))
        f = levels[-1][1]
        for i, fp in enumerate(self.fp):
            (fine_xyz, fine_f), coarse_xyz = levels[-2 - i], levels[-1 - i][0]
            f = fp(fine_xyz, coarse_xyz, fine_f, f)
        fc = f * self.channel(f).unsqueeze(1)
        f = f + fc * self.spatial(fc)
        logits = self.classifier(self.dropout(self.head(f)))
        return (logits, None) if return_transform else logits
