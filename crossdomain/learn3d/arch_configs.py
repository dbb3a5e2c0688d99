"""The architectures that ``crossdomain train3d --arch`` trains, and the settings of those that
do not share DGPointNet's (torch-free, serialisable).

=============  ==========================================================  ====================
``--arch``     network                                                     settings
=============  ==========================================================  ====================
dgpointnet     DGPointNet (Kim et al.): PointNet and DGCNN branches         :class:`NetConfig`
pointnet       PointNet's segmentation network (Qi et al. 2017): the        :class:`NetConfig`
               DGPointNet paper's first baseline, DGPointNet less its
               DGCNN branch
dgcnn          DGCNN's segmentation network (Wang et al. 2019):             :class:`NetConfig`
               DGPointNet less its PointNet branch (our ablation)
pointnet2      PointNet++ (Qi et al. 2017b), the DGPointNet paper's         :class:`PointNet2Config`
               second baseline: set abstraction + feature propagation
contextual     the lane paper's network, named after its "contextual point  :class:`ContextualConfig`
               representations": gated fusion of neighbours, encoder-
               decoder with lateral connections, graph attention, channel-
               and spatial-wise attention (:mod:`crossdomain.learn3d.contextual`)
=============  ==========================================================  ====================

The layer sizes of ``pointnet2`` and ``contextual`` and what the papers leave open are in the
docstrings of :mod:`crossdomain.learn3d.pointnet2` and :mod:`crossdomain.learn3d.contextual`.
"""

from __future__ import annotations

from crossdomain.core.errors import ValidationError
from crossdomain.learn3d.config import ARCHS, ContextualConfig, NetConfig, PointNet2Config, check_arch

__all__ = ["ARCHS", "CONFIG_CLASSES", "build_network", "check_arch", "config_class"]

CONFIG_CLASSES = {"NetConfig": NetConfig, "PointNet2Config": PointNet2Config, "ContextualConfig": ContextualConfig}


def config_class(arch: str) -> type:
    """The settings class of ``arch``.

    Examples
    --------
    >>> config_class("pointnet2").__name__
    'PointNet2Config'
    """
    return CONFIG_CLASSES[ARCHS[check_arch(arch)][0]]


def build_network(arch: str, config) -> "object":
    """The torch network of ``arch`` with ``config`` (imports torch).

    Examples
    --------
    >>> import torch
    >>> net = build_network("pointnet", NetConfig(num_classes=3, k=4).scaled(0.125)).eval()
    >>> net(torch.rand(2, 16, 4)).shape
    torch.Size([2, 16, 3])
    """
    import importlib

    cls_name, target = ARCHS[check_arch(arch)]
    if not isinstance(config, CONFIG_CLASSES[cls_name]):
        raise ValidationError(f"{arch}: expected a {cls_name}, got {type(config).__name__}")
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)(config)
