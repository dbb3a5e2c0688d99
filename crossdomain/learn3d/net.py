"""DGPointNet: PointNet's shared MLPs with T-Nets and DGCNN's edge convolutions on a dynamic kNN
graph, in one network of plain torch (no compiled extension), CPU or CUDA.

Imports torch at module import: import it only where torch is wanted (``crossdomain.learn3d``'s
package namespace does not).

Input (B, N, 4) float32 per block: x, y relative to the block centre, z above the block's floor
(metres) and z normalised over the scene (:mod:`crossdomain.learn3d.blocks`). Output (B, N, C)
class scores (logits). Two branches read the same points:

- PointNet (Qi et al. 2017): input T-Net (3 x 3 on x, y, z) -> shared MLP ``point_mlp1`` ->
  feature T-Net -> shared MLP ``point_mlp2`` -> max pooling: a local feature per point (after the
  feature transform) and a global feature;
- DGCNN (Wang et al. 2019): EdgeConv blocks, each on the kNN graph of its own input (x, y, z for
  the first, the previous block's features after that: the dynamic graph), with edge feature
  h(x_i, x_j) = MLP([x_j - x_i, x_i]) and max over the k neighbours; the concatenated block
  outputs -> a shared layer ``edge_global`` -> max pooling: the DGCNN global feature.

The head is a shared MLP on [PointNet local, PointNet global, every EdgeConv output, DGCNN
global] per point, then dropout and a linear layer to C scores (Figure 4 of the paper: both
branches' intermediate and global features concatenated into a shared MLP).

Two rearrangements make it cheaper than the reference formulation with identical results
(same parameters, outputs equal to float rounding; ``benchmarks/learn3d.py`` measures it against
the reference, kept in :mod:`crossdomain.testing.learn3d`): the first layer of an EdgeConv,
W [x_j - x_i, x_i], is computed as (W_1 x)_j + ((W_2 - W_1) x)_i once per point instead of once
per edge (k times fewer multiply-adds), and the head's first layer applies its global-feature
columns once per block instead of once per point. kNN distances are computed without autograd
(the graph is not differentiated) one block at a time, so memory is N^2 per block, not B N^2.
"""

from __future__ import annotations

import torch
from torch import nn

from crossdomain.learn3d.config import NetConfig


def knn_indices(x: torch.Tensor, k: int, counts: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N, k) int64 indices of each point's k nearest points in ``x`` (B, N, C), itself first.

    With ``counts`` ((B, N) int64, each point's multiplicity), the graph is that of the block in
    which point j stands ``counts[b, j]`` times, as EdgeConv's max over the neighbours sees it:
    the nearest points are kept while the copies before them number fewer than k (k clipped to
    the block's total count), and the places of the others hold the point itself (a repeated
    neighbour does not change a max).

    Squared Euclidean distances over the C channels, without autograd (the graph is not
    differentiated), one block at a time; k is clipped to N. Points of up to three channels on
    the CPU (the first EdgeConv's graph on x, y, z) go through a k-d tree
    (:class:`scipy.spatial.cKDTree`, N log N); wider features, and every graph on CUDA, through
    one fused ``addmm`` of |x_j|^2 - 2 x_i . x_j per block (|x_i|^2 is the same along a row, so
    it does not change the ranking) and ``topk`` (memory N^2 per block). Ties are broken
    either way, so points at equal distance (the repeated points of a padded block) may come
    in another order than a stable sort gives.

    Examples
    --------
    >>> x = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [6, 0, 0]]])
    >>> knn_indices(x, 2).tolist()
    [[[0, 1], [1, 0], [2, 1], [3, 2]]]
    """
    B, N, C = x.shape
    idx = _knn(x, min(k, N))
    if counts is None or idx.shape[2] < 2:
        return idx
    with torch.no_grad():
        c = counts.to(idx.device).gather(1, idx.reshape(B, -1)).view(idx.shape)
        before = c.cumsum(dim=2) - c                           # copies of nearer points
        limit = counts.sum(dim=1).clamp(max=k).view(B, 1, 1)
        return torch.where(before < limit, idx, idx[..., :1])


def _knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """:func:`knn_indices` of distinct points."""
    B, N, C = x.shape
    if x.device.type == "cpu" and C <= 3 and N > 0:
        return _knn_kdtree(x, k)
    out = torch.empty((B, N, k), dtype=torch.int64, device=x.device)
    with torch.no_grad():
        d = torch.empty((N, N), dtype=x.dtype, device=x.device)  # reused: a fresh N^2 buffer per block costs page faults
        for b in range(B):
            p = x[b]
            torch.addmm((p * p).sum(-1)[None, :], p, p.T, alpha=-2.0, out=d)
            d.diagonal().fill_(-float("inf"))  # itself first, whatever the rounding
            out[b] = d.topk(k, dim=-1, largest=False, sorted=True).indices
    return out


def _knn_kdtree(x: torch.Tensor, k: int) -> torch.Tensor:
    """:func:`knn_indices` of (B, N, C <= 3) CPU points by a k-d tree per block, itself first."""
    import numpy as np
    from scipy.spatial import cKDTree

    pts = x.detach().numpy().astype(np.float64)
    B, N, _ = pts.shape
    own = np.arange(N)
    out = np.empty((B, N, k), np.int64)
    for b in range(B):
        _, idx = cKDTree(pts[b]).query(pts[b], k, workers=torch.get_num_threads())
        idx = idx.reshape(N, k)
        if not (idx[:, 0] == own).all():  # a copy at distance 0 came first: put the point itself first
            cand = np.concatenate([own[:, None], idx], axis=1)
            keep = np.concatenate([np.ones((N, 1), bool), idx != own[:, None]], axis=1)
            first = np.argsort(~keep, axis=1, kind="stable")[:, :k]
            idx = np.take_along_axis(cand, first, axis=1)
        out[b] = idx
    return torch.from_numpy(out)


def gather_neighbours(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, N, k, C) rows of ``x`` (B, N, C) at ``idx`` (B, N, k).

    Examples
    --------
    >>> x = torch.tensor([[[10.0], [20.0], [30.0]]])
    >>> gather_neighbours(x, torch.tensor([[[0, 2], [1, 0], [2, 2]]]))[..., 0].tolist()
    [[[10.0, 30.0], [20.0, 10.0], [30.0, 30.0]]]
    """
    B, N, C = x.shape
    flat = (idx + torch.arange(B, device=x.device).view(B, 1, 1) * N).reshape(-1)
    return x.reshape(B * N, C)[flat].view(B, N, idx.shape[2], C)


class Layer(nn.Module):
    """Linear (no bias) + BatchNorm + activation on the last axis of (..., C_in) tensors.

    In eval mode BatchNorm is an affine map per channel, folded into the linear layer
    (:meth:`folded`): one pass over the output instead of three.

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> layer = Layer(3, 5, leaky=True).eval()
    >>> layer(torch.rand(2, 7, 3)).shape, layer.folded()[0].shape
    (torch.Size([2, 7, 5]), torch.Size([5, 3]))
    """

    def __init__(self, c_in: int, c_out: int, *, leaky: bool = False) -> None:
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=False)
        self.bn = nn.BatchNorm1d(c_out)
        self.act = nn.LeakyReLU(0.2) if leaky else nn.ReLU()

    def post(self, y: torch.Tensor) -> torch.Tensor:
        """BatchNorm + activation of pre-activations (..., C_out)."""
        shape = y.shape
        return self.act(self.bn(y.reshape(-1, shape[-1]))).view(shape)

    def folded(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(weight (C_out, C_in), bias (C_out,)) of linear + BatchNorm in eval mode; None while
        training (BatchNorm then normalises by the batch's statistics)."""
        bn = self.bn
        if self.training or bn.running_var is None:
            return None
        scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
        return self.linear.weight * scale[:, None], bn.bias - bn.running_mean * scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.folded()
        if f is None:
            return self.post(self.linear(x))
        return self.act_(nn.functional.linear(x, *f))

    def act_(self, y: torch.Tensor) -> torch.Tensor:
        """The activation, in place."""
        if isinstance(self.act, nn.LeakyReLU):
            return nn.functional.leaky_relu_(y, self.act.negative_slope)
        return torch.relu_(y)


def shared_mlp(c_in: int, sizes: tuple[int, ...], *, leaky: bool = False) -> nn.Sequential:
    """One :class:`Layer` per entry of ``sizes``, the first taking ``c_in`` channels.

    Examples
    --------
    >>> mlp = shared_mlp(4, (8, 6)).eval()
    >>> len(mlp), mlp(torch.rand(1, 5, 4)).shape
    (2, torch.Size([1, 5, 6]))
    """
    layers, c = [], c_in
    for s in sizes:
        layers.append(Layer(c, s, leaky=leaky))
        c = s
    return nn.Sequential(*layers)


class TNet(nn.Module):
    """PointNet's transform net: (B, N, d) -> (B, d, d), the identity before training.

    Examples
    --------
    >>> tnet = TNet(3, (8,), (4,)).eval()
    >>> t = tnet(torch.rand(2, 6, 3))
    >>> t.shape, bool((t == torch.eye(3)).all())
    (torch.Size([2, 3, 3]), True)
    """

    def __init__(self, dim: int, mlp: tuple[int, ...], fc: tuple[int, ...]) -> None:
        super().__init__()
        self.dim = dim
        self.mlp = shared_mlp(dim, mlp)
        self.fc = shared_mlp(mlp[-1], fc)
        self.out = nn.Linear(fc[-1], dim * dim)
        nn.init.zeros_(self.out.weight)
        with torch.no_grad():
            self.out.bias.copy_(torch.eye(dim).reshape(-1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = self.mlp(x).amax(dim=1)
        return self.out(self.fc(g)).view(-1, self.dim, self.dim)


class EdgeConv(nn.Module):
    """DGCNN's EdgeConv: max over the k neighbours j of MLP([x_j - x_i, x_i]).

    Examples
    --------
    >>> _ = torch.manual_seed(0)
    >>> x = torch.rand(1, 6, 3)
    >>> EdgeConv(3, (8, 5)).eval()(x, knn_indices(x, 3)).shape
    torch.Size([1, 6, 5])
    """

    def __init__(self, c_in: int, sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.first = Layer(2 * c_in, sizes[0], leaky=True)
        self.rest = shared_mlp(sizes[0], sizes[1:], leaky=True)
        self.c_in = c_in

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        f = self.first.folded()
        w = self.first.linear.weight if f is None else f[0]
        w_diff, w_self = w[:, :self.c_in], w[:, self.c_in:]
        a = x @ w_diff.T                      # W_1 x_j, once per point
        b = x @ (w_self - w_diff).T           # (W_2 - W_1) x_i
        if f is None:
            e = self.first.post(gather_neighbours(a, idx) + b.unsqueeze(2))
        else:
            e = gather_neighbours(a, idx)
            e = self.first.act_(e.add_((b + f[1]).unsqueeze(2)))
        return self.rest(e).amax(dim=2)


def edge_stack(config: NetConfig) -> tuple[nn.ModuleList, int]:
    """The EdgeConv layers of ``config.edge_convs``, each fed the previous one's output, and the
    width of their outputs concatenated (DGPointNet and the DGCNN ablation share them).

    Examples
    --------
    >>> edges, width = edge_stack(NetConfig(num_classes=2, k=4).scaled(0.125))
    >>> len(edges), width
    (3, 24)
    """
    edges, c_in = [], config.in_channels
    for sizes in config.edge_convs:
        edges.append(EdgeConv(c_in, sizes))
        c_in = sizes[-1]
    return nn.ModuleList(edges), sum(s[-1] for s in config.edge_convs)


class DGPointNet(nn.Module):
    """The point network; see the module docstring.

    Parameters
    ----------
    config : :class:`~crossdomain.learn3d.config.NetConfig` (its defaults: the published sizes).

    Examples
    --------
    >>> net = DGPointNet(NetConfig(num_classes=3, k=4).scaled(0.125)).eval()
    >>> net(torch.rand(2, 32, 4)).shape
    torch.Size([2, 32, 3])
    """

    #: ``forward`` takes ``counts`` (how :func:`~crossdomain.learn3d.predict.predict_labels`
    #: runs a padded block on its distinct points).
    counts_aware = True

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        self.input_tnet = TNet(3, c.tnet_mlp, c.tnet_fc) if c.input_transform else None
        self.mlp1 = shared_mlp(c.in_channels, c.point_mlp1)
        self.feature_tnet = TNet(c.point_mlp1[-1], c.tnet_mlp, c.tnet_fc) if c.feature_transform else None
        self.mlp2 = shared_mlp(c.point_mlp1[-1], c.point_mlp2)
        self.edges, edge_dim = edge_stack(c)
        self.edge_global = Layer(edge_dim, c.edge_global, leaky=True)
        self.local_dim = c.point_mlp1[-1] + edge_dim
        self.head_first = Layer(self.local_dim + c.point_mlp2[-1] + c.edge_global, c.head[0])
        self.head_rest = shared_mlp(c.head[0], c.head[1:])
        self.dropout = nn.Dropout(c.dropout)
        self.classifier = nn.Linear(c.head[-1], c.num_classes)

    def features(self, x: torch.Tensor, counts: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Per-point local features (B, N, L), per-block global features (B, G) and the feature
        transform (B, F, F) or None; ``counts`` as :meth:`forward`."""
        B, N, _ = x.shape
        if self.input_tnet is not None:
            xyz = x[..., :3] @ self.input_tnet(x[..., :3])
            pn_in = torch.cat([xyz, x[..., 3:]], dim=-1)
        else:
            pn_in = x
        f = self.mlp1(pn_in)
        trans = None
        if self.feature_tnet is not None:
            trans = self.feature_tnet(f)
            f = f @ trans
        pn_global = self.mlp2(f).amax(dim=1)
        outs, h = [], x
        for i, edge in enumerate(self.edges):
            idx = knn_indices(h[..., :3] if i == 0 else h, self.config.k, counts)
            h = edge(h, idx)
            outs.append(h)
        edge_local = torch.cat(outs, dim=-1)
        edge_global = self.edge_global(edge_local).amax(dim=1)
        return torch.cat([f, edge_local], dim=-1), torch.cat([pn_global, edge_global], dim=-1), trans

    def head(self, local: torch.Tensor, global_: torch.Tensor) -> torch.Tensor:
        """(B, N, C) logits from local (B, N, L) and global (B, G) features."""
        f = self.head_first.folded()
        w = self.head_first.linear.weight if f is None else f[0]
        per_block = global_ @ w[:, self.local_dim:].T
        if f is not None:
            per_block = per_block + f[1]
        y = local @ w[:, :self.local_dim].T + per_block.unsqueeze(1)
        h = self.head_rest(self.head_first.post(y) if f is None else self.head_first.act_(y))
        return self.classifier(self.dropout(h))

    def forward(self, x: torch.Tensor, *, counts: torch.Tensor | None = None, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) logits (and the feature transform when ``return_transform``).

        ``counts`` ((B, N) int64 >= 1, eval mode only): point j of block b stands for
        ``counts[b, j]`` copies of itself, and the logits are those of the block with the copies
        (the padded block of :class:`~crossdomain.learn3d.blocks.BlockSubset`) at the distinct
        points: every layer but the kNN graph is per point or a max, which copies do not change,
        and the graph counts them (:func:`knn_indices`).
        """
        check_input(x, self.config.in_channels)
        if counts is not None:
            if self.training:
                raise ValueError("counts: only in eval mode (BatchNorm in training mode weighs each row once)")
            if counts.shape != x.shape[:2] or bool((counts < 1).any()):
                raise ValueError(f"counts: expected {tuple(x.shape[:2])} integers >= 1, got shape {tuple(counts.shape)}")
        local, global_, trans = self.features(x, counts)
        logits = self.head(local, global_)
        return (logits, trans) if return_transform else logits


def check_input(x: torch.Tensor, in_channels: int) -> None:
    """A ValueError unless ``x`` is (B, N, in_channels).

    Examples
    --------
    >>> try:
    ...     check_input(torch.zeros(5, 4), 4)
    ... except ValueError as e:
    ...     print(e)
    x: expected shape (B, N, 4), got (5, 4)
    """
    if x.ndim != 3 or x.shape[-1] != in_channels:
        raise ValueError(f"x: expected shape (B, N, {in_channels}), got {tuple(x.shape)}")


def transform_regulariser(trans: torch.Tensor | None) -> torch.Tensor | float:
    """PointNet's ||I - A A^T||_F^2, averaged over the batch (0 without a feature transform).

    Examples
    --------
    >>> transform_regulariser(None)
    0.0
    >>> transform_regulariser(2 * torch.eye(2).expand(3, 2, 2)).item()
    18.0
    """
    if trans is None:
        return 0.0
    eye = torch.eye(trans.shape[1], device=trans.device)
    return ((trans @ trans.transpose(1, 2) - eye) ** 2).sum(dim=(1, 2)).mean()


def parameter_count(net: nn.Module) -> int:
    """Number of trainable parameters.

    Examples
    --------
    >>> parameter_count(nn.Linear(3, 2))
    8
    """
    return sum(p.numel() for p in net.parameters() if p.requires_grad)
