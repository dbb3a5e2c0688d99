"""Settings of the 3D network, its blocks and its training (torch-free, serialisable to YAML/JSON).

The defaults are the disaster-site paper's where it gives them (Kim et al., DGPointNet: input
features x, y, z and the z position normalised over the scene; blocks of 10 x 10 m holding 4,096
points; k = 20 neighbours in the edge convolutions). Its Figure 4 draws the layers but its text
gives no sizes, so the layer sizes are those of the two networks it joins: PointNet's
segmentation network (Qi et al. 2017: T-Nets of 64-128-1024 / 512-256, MLPs 64-64 and
64-128-1024, head 512-256-128) and DGCNN's (Wang et al. 2019: EdgeConv 64-64, 64-64, 64 on k = 20
neighbours, a 1024-wide global feature, LeakyReLU 0.2, dropout 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive, positive_int
from crossdomain.io.config import ConfigFile

#: Channels of a block's points as the network sees them: x, y relative to the block centre,
#: z above the block's lowest point (metres) and z normalised to 0..1 over the block's height
#: context (:attr:`BlockConfig.height_context_m`).
IN_CHANNELS = 4


def _sizes(value, *, name: str) -> tuple[int, ...]:
    sizes = tuple(value)
    if not sizes:
        raise ValidationError(f"{name}: expected at least one layer size, got none")
    for s in sizes:
        positive_int(s, name=name)
    return tuple(int(s) for s in sizes)


#: --arch name -> (settings class, "module:class" of the network); the networks are built by
#: :func:`~crossdomain.learn3d.arch_configs.build_network` (here so that the settings check names).
ARCHS = {
    "dgpointnet": ("NetConfig", "crossdomain.learn3d.net:DGPointNet"),
    "pointnet": ("NetConfig", "crossdomain.learn3d.ablations:PointNetSeg"),
    "dgcnn": ("NetConfig", "crossdomain.learn3d.ablations:DGCNNSeg"),
    "pointnet2": ("PointNet2Config", "crossdomain.learn3d.pointnet2:PointNet2Seg"),
    "contextual": ("ContextualConfig", "crossdomain.learn3d.contextual:ContextualNet"),
}


def check_arch(arch: str) -> str:
    """``arch`` if it is one of :data:`ARCHS`, else a ValidationError naming them.

    Examples
    --------
    >>> check_arch("dgcnn")
    'dgcnn'
    >>> try:
    ...     check_arch("resnet")
    ... except ValidationError as e:
    ...     print(str(e)[:21])
    arch: expected one of
    """
    if arch not in ARCHS:
        raise ValidationError(f"arch: expected one of {sorted(ARCHS)}, got {arch!r}")
    return arch


@dataclass(frozen=True)
class NetConfig:
    """Architecture of :class:`~crossdomain.learn3d.net.DGPointNet` (PointNet + DGCNN branches).

    Width is the layer sizes, depth the number of entries; :meth:`scaled` multiplies every
    width at once.

    Attributes
    ----------
    num_classes : C, the per-point outputs.
    k : neighbours of each point in the edge convolutions (the first on x, y, z, the others on
        the previous layer's features: the dynamic graph).
    input_transform, feature_transform : PointNet's T-Nets on x, y, z (3 x 3) and on the
        first MLP's features.
    tnet_mlp, tnet_fc : the T-Nets' shared MLP (then max pooling) and fully connected layers.
    point_mlp1 : PointNet's shared MLP before the feature transform.
    point_mlp2 : the shared MLP after it; its last width is the global PointNet feature.
    edge_convs : the MLP of each EdgeConv block, one tuple per block.
    edge_global : width of DGCNN's global feature (a shared layer on the concatenated
        EdgeConv outputs, then max pooling).
    head : the shared MLP on [PointNet local, PointNet global, every EdgeConv output, DGCNN
        global] per point; then dropout and a linear layer to C scores.
    dropout : dropout probability before the last layer.
    in_channels : input channels per point: the 4 geometric ones (:data:`IN_CHANNELS`) and
        those of the input features (:mod:`crossdomain.learn3d.features`), set by training.

    Examples
    --------
    >>> NetConfig(num_classes=5).edge_convs
    ((64, 64), (64, 64), (64,))
    >>> NetConfig(num_classes=2).scaled(0.25).point_mlp2
    (16, 32, 256)
    """

    num_classes: int = 8
    k: int = 20
    input_transform: bool = True
    feature_transform: bool = True
    tnet_mlp: tuple[int, ...] = (64, 128, 1024)
    tnet_fc: tuple[int, ...] = (512, 256)
    point_mlp1: tuple[int, ...] = (64, 64)
    point_mlp2: tuple[int, ...] = (64, 128, 1024)
    edge_convs: tuple[tuple[int, ...], ...] = ((64, 64), (64, 64), (64,))
    edge_global: int = 1024
    head: tuple[int, ...] = (512, 256, 128)
    dropout: float = 0.5
    in_channels: int = IN_CHANNELS

    def __post_init__(self) -> None:
        if positive_int(self.in_channels, name="in_channels") < IN_CHANNELS:
            raise ValidationError(f"in_channels: expected at least the {IN_CHANNELS} geometric channels, got {self.in_channels}")
        if positive_int(self.num_classes, name="num_classes") < 2:
            raise ValidationError(f"num_classes: expected at least 2, got {self.num_classes}")
        positive_int(self.k, name="k")
        for name in ("tnet_mlp", "tnet_fc", "point_mlp1", "point_mlp2", "head"):
            object.__setattr__(self, name, _sizes(getattr(self, name), name=name))
        convs = tuple(_sizes(c, name="edge_convs") for c in self.edge_convs)
        if not convs:
            raise ValidationError("edge_convs: expected at least one EdgeConv block, got none")
        object.__setattr__(self, "edge_convs", convs)
        positive_int(self.edge_global, name="edge_global")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValidationError(f"dropout: expected a probability in [0, 1), got {self.dropout!r}")

    def scaled(self, width: float) -> "NetConfig":
        """The same depth with every layer ``width`` times as wide (at least 4 channels)."""
        w = positive(width, name="width")

        def s(sizes: tuple[int, ...]) -> tuple[int, ...]:
            return tuple(max(4, int(round(c * w))) for c in sizes)

        return replace(self, tnet_mlp=s(self.tnet_mlp), tnet_fc=s(self.tnet_fc), point_mlp1=s(self.point_mlp1),
                       point_mlp2=s(self.point_mlp2), edge_convs=tuple(s(c) for c in self.edge_convs),
                       edge_global=s((self.edge_global,))[0], head=s(self.head))


@dataclass(frozen=True)
class BlockConfig:
    """How a cloud is cut into the network's inputs (the same for training and inference).

    Attributes
    ----------
    block_size_m : side of the square blocks in x, y (all heights); inference lays them on a
        grid at half this stride, so each point is voted on by up to four blocks.
    num_points : points per block; a block holding more is split into random subsets of about
        this size at inference (each point in one subset), one holding fewer is padded by
        repeating points.
    height_context_m : the normalised-height channel maps to 0..1 the z range of the cloud's
        points within this distance (x and y) of the block's centre: the block's "scene", a
        square of twice this side (the paper's +-15 m scan crop). The same definition in
        training (on a merged map) and at inference (on a scan cropped to +-15 m about its
        sensor, :class:`~crossdomain.learn3d.predict.PointLabeller`), and it does not depend on
        points far away. None: the whole cloud's z range (weights files written before this
        setting existed).

    Examples
    --------
    >>> BlockConfig(num_points=1024)
    BlockConfig(block_size_m=10.0, num_points=1024, height_context_m=15.0)
    >>> BlockConfig(num_points=1)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: num_points: expected at least 2, got 1
    """

    block_size_m: float = 10.0
    num_points: int = 4096
    height_context_m: float | None = 15.0

    def __post_init__(self) -> None:
        positive(self.block_size_m, name="block_size_m")
        if positive_int(self.num_points, name="num_points") < 2:
            raise ValidationError(f"num_points: expected at least 2, got {self.num_points}")
        if self.height_context_m is not None:
            if positive(self.height_context_m, name="height_context_m") < self.block_size_m / 2:
                raise ValidationError(f"height_context_m: expected at least half the block ({self.block_size_m / 2} m), "
                                      f"got {self.height_context_m}")
            object.__setattr__(self, "height_context_m", float(self.height_context_m))

    @property
    def halo_m(self) -> float:
        """How far (x and y) beyond a set of points the cloud must be known for their blocks to
        be whole and to see their height context."""
        return max(self.block_size_m, self.block_size_m / 2 + (self.height_context_m or 0.0))


@dataclass(frozen=True)
class TrainConfig(ConfigFile):
    """Training settings of :func:`~crossdomain.learn3d.train.train_network`.

    Attributes
    ----------
    net : the sizes of ``dgpointnet``, ``pointnet`` and ``dgcnn`` (``num_classes`` and
        ``in_channels`` are set by training).
    blocks : block size and points per block.
    epochs : passes; each has ``steps_per_epoch`` optimiser steps.
    steps_per_epoch : None: ceil(labelled points / (batch_size * num_points)), so an epoch
        sees about as many points as the training clouds hold labels.
    batch_size : blocks per step, at least 2 (BatchNorm).
    lr : Adam learning rate (PointNet's 0.001), annealed along a cosine to 1 % at the last step.
    weight_decay : Adam weight decay (DGCNN's 1e-4).
    class_balance : centre each block on a point of a class drawn uniformly among the labelled
        classes, and weight each class's loss by 1 / sqrt(its share of the labelled points)
        (:func:`~crossdomain.learn3d.train.class_weights`), so that a class of a few percent
        of the points is learnt.
    rotate : augmentation: a random rotation about the up axis (z) per block.
    scale_range : augmentation: a random isotropic scale per block.
    jitter_m, jitter_clip_m : augmentation: Gaussian noise on each coordinate, clipped
        (PointNet's 0.01 and 0.05).
    feature_transform_weight : weight of PointNet's ||I - A A^T||^2 regulariser.
    precise_bn_batches : after each epoch, BatchNorm's running statistics are recomputed as
        plain averages over this many training batches with the epoch's final weights ("precise
        BN", Wu & Johnson 2021), so that validation and the saved model see the statistics of
        the weights they use rather than an average lagging behind training; 0 keeps PyTorch's
        running averages.
    seed : seeds the initial weights and every step's sampling, augmentation and dropout
        (a step's randomness depends only on the seed and the step number, so a resumed run
        repeats the uninterrupted one).
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    arch : the network (:data:`~crossdomain.learn3d.arch_configs.ARCHS`): ``dgpointnet``,
        ``pointnet`` and ``dgcnn`` take their sizes from ``net``, ``pointnet2`` from
        ``pointnet2``, ``contextual`` (the lane paper's network) from ``contextual``.
    pointnet2, contextual : the settings of those architectures.
    features : fields of the clouds fed to the network besides geometry
        (:mod:`crossdomain.learn3d.features`), e.g. ``("intensity",)``.
    ensemble : bagging without replacement: this many models, each trained on its own share of
        a random split of the training clouds' block cells (:mod:`crossdomain.learn3d.ensemble`).
    label_field : the clouds' field holding the training labels.
    binary_labels : class 1 where ``label_field`` is >= 0, class 0 elsewhere (-1 included): the
        ``lane`` field of ``crossdomain lanes`` (a lane id, -1 off lane) as marking / not marking.

    Examples
    --------
    >>> cfg = TrainConfig(epochs=3, arch="pointnet2", blocks=BlockConfig(num_points=512))
    >>> cfg.epochs, cfg.arch, cfg.blocks.num_points, cfg.net.k
    (3, 'pointnet2', 512, 20)
    """

    net: NetConfig = field(default_factory=NetConfig)
    blocks: BlockConfig = field(default_factory=BlockConfig)
    epochs: int = 50
    steps_per_epoch: int | None = None
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    class_balance: bool = True
    rotate: bool = True
    scale_range: tuple[float, float] = (0.9, 1.1)
    jitter_m: float = 0.01
    jitter_clip_m: float = 0.05
    feature_transform_weight: float = 0.001
    precise_bn_batches: int = 8
    seed: int = 0
    device: str = "cpu"
    arch: str = "dgpointnet"
    pointnet2: "PointNet2Config" = field(default_factory=lambda: PointNet2Config())
    contextual: "ContextualConfig" = field(default_factory=lambda: ContextualConfig())
    features: tuple[str, ...] = ()
    ensemble: int = 1
    label_field: str = "labels"
    binary_labels: bool = False

    def __post_init__(self) -> None:
        from crossdomain.learn3d.features import parse_feature_names

        check_arch(self.arch)
        object.__setattr__(self, "features", parse_feature_names(self.features))
        positive_int(self.ensemble, name="ensemble")
        if not isinstance(self.label_field, str) or not self.label_field:
            raise ValidationError(f"label_field: expected a field name, got {self.label_field!r}")
        if self.label_field in self.features:
            raise ValidationError(f"features: {self.label_field!r} is the label field; a network fed its labels learns nothing")
        positive_int(self.epochs, name="epochs")
        if self.steps_per_epoch is not None:
            positive_int(self.steps_per_epoch, name="steps_per_epoch")
        if positive_int(self.batch_size, name="batch_size") < 2:
            raise ValidationError(f"batch_size: expected at least 2 (BatchNorm needs two samples), got {self.batch_size}")
        positive(self.lr, name="lr")
        positive(self.weight_decay, name="weight_decay", allow_zero=True)
        lo, hi = (float(v) for v in self.scale_range)
        if not 0 < lo <= hi or not math.isfinite(hi):
            raise ValidationError(f"scale_range: expected 0 < low <= high, got {self.scale_range!r}")
        object.__setattr__(self, "scale_range", (lo, hi))
        positive(self.jitter_m, name="jitter_m", allow_zero=True)
        positive(self.jitter_clip_m, name="jitter_clip_m", allow_zero=True)
        positive(self.feature_transform_weight, name="feature_transform_weight", allow_zero=True)
        positive_int(self.precise_bn_batches, name="precise_bn_batches", allow_zero=True)
        from crossdomain.segmenters.base import check_device
        check_device(self.device)

    def arch_config(self, *, num_classes: int, in_channels: int):
        """The settings of :attr:`arch` with the class and input channel counts set."""
        base = {"pointnet2": self.pointnet2, "contextual": self.contextual}.get(self.arch, self.net)
        return replace(base, num_classes=num_classes, in_channels=in_channels)


def _scale(sizes: tuple[int, ...], w: float) -> tuple[int, ...]:
    return tuple(max(4, int(round(c * w))) for c in sizes)


def _check_common(cfg) -> None:
    if positive_int(cfg.num_classes, name="num_classes") < 2:
        raise ValidationError(f"num_classes: expected at least 2, got {cfg.num_classes}")
    if positive_int(cfg.in_channels, name="in_channels") < IN_CHANNELS:
        raise ValidationError(f"in_channels: expected at least {IN_CHANNELS}, got {cfg.in_channels}")
    if positive_int(cfg.sample_ratio, name="sample_ratio") < 2:
        raise ValidationError(f"sample_ratio: expected at least 2, got {cfg.sample_ratio}")
    positive_int(cfg.group_k, name="group_k")
    for name in ("head",):
        object.__setattr__(cfg, name, _sizes(getattr(cfg, name), name=name))
    sa = tuple(_sizes(m, name="sa_mlps") for m in cfg.sa_mlps)
    fp = tuple(_sizes(m, name="fp_mlps") for m in cfg.fp_mlps)
    if not sa or len(fp) != len(sa):
        raise ValidationError(f"fp_mlps: expected one feature propagation per set abstraction ({len(sa)}), got {len(fp)}")
    object.__setattr__(cfg, "sa_mlps", sa)
    object.__setattr__(cfg, "fp_mlps", fp)
    if not 0.0 <= float(cfg.dropout) < 1.0:
        raise ValidationError(f"dropout: expected a probability in [0, 1), got {cfg.dropout!r}")


@dataclass(frozen=True)
class PointNet2Config:
    """PointNet++ segmentation (SSG) settings; see :mod:`crossdomain.learn3d.pointnet2`.

    Attributes
    ----------
    num_classes, in_channels : as :class:`~crossdomain.learn3d.config.NetConfig`.
    sample_ratio : each set abstraction keeps 1 / sample_ratio of its input as centres.
    group_k : points grouped around each centre (nearest neighbours).
    sa_mlps : shared MLP of each set abstraction level.
    fp_mlps : shared MLP of each feature propagation level, from the coarsest up.
    head : shared MLP on the full-resolution features; then dropout and a linear layer.
    dropout : before the last layer.

    Examples
    --------
    >>> PointNet2Config(num_classes=2).scaled(0.25).sa_mlps[0]
    (8, 8, 16)
    """

    num_classes: int = 8
    in_channels: int = IN_CHANNELS
    sample_ratio: int = 4
    group_k: int = 32
    sa_mlps: tuple[tuple[int, ...], ...] = ((32, 32, 64), (64, 64, 128), (128, 128, 256), (256, 256, 512))
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (256, 256), (256, 128), (128, 128, 128))
    head: tuple[int, ...] = (128,)
    dropout: float = 0.5

    def __post_init__(self) -> None:
        _check_common(self)

    def scaled(self, width: float) -> "PointNet2Config":
        """Every layer ``width`` times as wide (at least 4 channels)."""
        w = positive(width, name="width")
        return replace(self, sa_mlps=tuple(_scale(m, w) for m in self.sa_mlps),
                       fp_mlps=tuple(_scale(m, w) for m in self.fp_mlps), head=_scale(self.head, w))


@dataclass(frozen=True)
class ContextualConfig:
    """The lane paper's network; see :mod:`crossdomain.learn3d.contextual`.

    Attributes
    ----------
    num_classes, in_channels : as :class:`~crossdomain.learn3d.config.NetConfig`.
    enrich_k : neighbours fused into each point by the gated point enrichment.
    enrich : width of the enriched point representation.
    sample_ratio, group_k, sa_mlps, fp_mlps : the encoder-decoder, as :class:`PointNet2Config`.
    attention_k : neighbours of each centre in the graph attention after each encoder level.
    reduction : channel attention's bottleneck: C / reduction hidden units (at least 4).
    head, dropout : as :class:`PointNet2Config`.

    Examples
    --------
    >>> ContextualConfig(num_classes=2).scaled(0.5).enrich
    32
    """

    num_classes: int = 8
    in_channels: int = IN_CHANNELS
    enrich_k: int = 16
    enrich: int = 64
    sample_ratio: int = 4
    group_k: int = 32
    sa_mlps: tuple[tuple[int, ...], ...] = ((32, 32, 64), (64, 64, 128), (128, 128, 256), (256, 256, 512))
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (256, 256), (256, 128), (128, 128, 128))
    attention_k: int = 16
    reduction: int = 16
    head: tuple[int, ...] = (128,)
    dropout: float = 0.5

    def __post_init__(self) -> None:
        _check_common(self)
        positive_int(self.enrich_k, name="enrich_k")
        positive_int(self.enrich, name="enrich")
        positive_int(self.attention_k, name="attention_k")
        positive_int(self.reduction, name="reduction")

    def scaled(self, width: float) -> "ContextualConfig":
        """Every layer ``width`` times as wide (at least 4 channels)."""
        w = positive(width, name="width")
        return replace(self, enrich=_scale((self.enrich,), w)[0], sa_mlps=tuple(_scale(m, w) for m in self.sa_mlps),
                       fp_mlps=tuple(_scale(m, w) for m in self.fp_mlps), head=_scale(self.head, w))
