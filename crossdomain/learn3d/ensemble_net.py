"""The combined network of a bagging ensemble (:mod:`crossdomain.learn3d.ensemble`): members
of one architecture whose softmax probabilities are averaged (imports torch).

Below :mod:`crossdomain.learn3d.weights`, which builds one when it loads an ensemble file, and
above nothing of learn3d but the networks it holds.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from crossdomain.core.errors import ValidationError


class Ensemble(nn.Module):
    """Networks of one architecture whose softmax probabilities are averaged.

    Examples
    --------
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> from crossdomain.learn3d.config import NetConfig
    >>> members = [PointNetSeg(NetConfig(num_classes=3).scaled(0.125)).eval() for _ in range(2)]
    >>> x = torch.rand(1, 16, 4)
    >>> mean = (torch.softmax(members[0](x), -1) + torch.softmax(members[1](x), -1)) / 2
    >>> bool(torch.allclose(torch.softmax(Ensemble(members)(x), -1), mean, atol=1e-6))
    True
    """

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise ValidationError("members: expected at least one network, got none")
        self.members = nn.ModuleList(members)
        self.config = members[0].config
        #: ``forward`` takes ``counts`` when every member does (DGPointNet members)
        self.counts_aware = all(getattr(m, "counts_aware", False) for m in members)

    def forward(self, x: torch.Tensor, *, counts: torch.Tensor | None = None, return_transform: bool = False):
        """(B, N, in_channels) -> (B, N, C) log of the members' mean probabilities.

        ``counts``: passed on to each member (as
        :meth:`~crossdomain.learn3d.net.DGPointNet.forward`); only when :attr:`counts_aware`.
        """
        if counts is None:
            outs = [m(x) for m in self.members]
        elif not self.counts_aware:
            raise ValueError(f"counts: the members ({type(self.members[0]).__name__}) do not take counts; "
                             "pass the padded blocks (BlockSubset.padded)")
        else:
            outs = [m(x, counts=counts) for m in self.members]
        p = torch.stack([torch.softmax(o.float(), dim=-1) for o in outs]).mean(dim=0)
        logits = torch.log(p.clamp_min(1e-30))
        return (logits, None) if return_transform else logits
