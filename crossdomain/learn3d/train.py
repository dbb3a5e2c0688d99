"""Training the 3D network on labelled clouds (transferred labels: -1 ignored, confidence-weighted).

Each step draws ``batch_size`` blocks around random labelled points
(:class:`~crossdomain.learn3d.blocks.TrainingBlocks`), augments them (rotation about z, scale,
jitter) and minimises the cross-entropy of each point weighted by its ``confidence`` and by its
class's balancing weight, over the points whose label is not -1, plus PointNet's feature
transform regulariser. Adam, learning rate annealed along a cosine. After each epoch the
validation clouds are labelled exactly as :func:`~crossdomain.learn3d.predict.predict_labels`
labels them and their mIoU is computed.

Every step's randomness (blocks, augmentation, dropout) is seeded by (seed, step), and a
checkpoint written atomically after every epoch holds the parameters, the optimiser state and
the step: a run resumed from it makes the same next step as the uninterrupted run.

Outputs: the weights file (:mod:`crossdomain.learn3d.weights`; the best epoch by validation
mIoU, else the last), ``OUT.ckpt.pt`` (the checkpoint) and ``OUT.history.json`` (configuration
and per-epoch loss and mIoU).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.atomic import write_atomic
from crossdomain.learn3d.blocks import LabelledCloud, TrainingBlocks
from crossdomain.learn3d.config import TrainConfig
from crossdomain.learn3d.weights import (ModelInfo, class_map_dict, load_model, load_state, read_torch_file, save_weights,
                                         weights_payload)
from crossdomain.segmenters.training import EpochStats  # one epoch record for the 2D and the 3D trainer

CHECKPOINT_FORMAT = "crossdomain.learn3d.checkpoint"
#: TrainConfig fields that may change when a run is resumed.
RESUMABLE_CHANGES = ("epochs", "device")


@dataclass(frozen=True)
class TrainResult:
    """Where the model went and how training went (``step_losses``: one per step of this call).

    Examples
    --------
    >>> r = TrainResult(Path("model.pt"), checkpoint_path("model.pt"), Path("model.history.json"),
    ...                 ClassMap(("ground", "car")), [], [0.7, 0.5], 0)
    >>> r.checkpoint_path.name, r.class_map.names, r.step_losses[-1]
    ('model.ckpt.pt', ('ground', 'car'), 0.5)
    """

    weights_path: Path
    checkpoint_path: Path
    history_path: Path
    class_map: ClassMap
    epochs: list[EpochStats]
    step_losses: list[float]
    best_epoch: int


def checkpoint_path(out: str | os.PathLike) -> Path:
    """``model.pt`` -> ``model.ckpt.pt``.

    Examples
    --------
    >>> checkpoint_path("runs/model.pt").as_posix()
    'runs/model.ckpt.pt'
    """
    out = Path(out)
    return out.with_name(out.stem + ".ckpt.pt")


def class_weights(counts: np.ndarray) -> np.ndarray:
    """Balancing weights 1 / sqrt(share) per class (0 for a class without points), float32,
    scaled so that the largest class weighs 1.

    ENet's 1 / ln(1.2 + share), used before, weighs a class of 3 % of the points 3.2 times one
    of 77 %, not enough to learn it (docs/learn3d.md); with class-balanced block centres
    (:class:`~crossdomain.learn3d.blocks.TrainingBlocks`) the inverse square root is.

    Examples
    --------
    >>> [round(float(w), 3) for w in class_weights(np.array([90, 10, 0]))]
    [1.0, 3.0, 0.0]
    """
    counts = np.asarray(counts, np.float64)
    share = counts / max(counts.sum(), 1)
    w = np.divide(1.0, np.sqrt(share), out=np.zeros_like(share), where=share > 0)
    return (w / w[w > 0].min() if (w > 0).any() else w).astype(np.float32)


def point_loss(logits: Any, labels: Any, confidence: Any, class_weight: Any) -> Any:
    """Weighted mean cross-entropy: sum_i w_i CE_i / sum_i w_i with w_i = confidence_i *
    class_weight[label_i], and w_i = 0 where label_i is -1.

    Parameters
    ----------
    logits : (B, N, C) tensor; labels : (B, N) int64, -1 ignored; confidence : (B, N) float;
    class_weight : (C,) float.

    Examples
    --------
    >>> import torch
    >>> logits = torch.tensor([[[2.0, 0.0], [0.0, 2.0], [5.0, -5.0]]])
    >>> loss = point_loss(logits, torch.tensor([[0, 0, -1]]), torch.tensor([[1.0, 0.5, 1.0]]), torch.ones(2))
    >>> round(float(loss), 4)  # (1 * 0.1269 + 0.5 * 2.1269) / 1.5
    0.7936
    """
    import torch.nn.functional as F

    C = logits.shape[-1]
    valid = labels >= 0
    safe = labels.clamp(min=0)
    w = confidence * class_weight[safe] * valid
    ce = F.cross_entropy(logits.reshape(-1, C), safe.reshape(-1), reduction="none")
    return (ce * w.reshape(-1)).sum() / w.sum().clamp_min(1e-12)


def precise_batchnorm(net: Any, sampler: TrainingBlocks, config: TrainConfig, *, rng: np.random.Generator,
                      device: Any) -> None:
    """Replace every BatchNorm's running mean and variance by their averages over
    ``config.precise_bn_batches`` training batches (forward passes in training mode, no
    gradients, parameters unchanged).

    Examples
    --------
    >>> import torch
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> from crossdomain.learn3d.config import BlockConfig, NetConfig
    >>> _ = torch.manual_seed(0)
    >>> xyz = np.random.default_rng(0).uniform(0, 4, (20, 3))
    >>> clouds = labelled_clouds([PointCloud(xyz, {"labels": (xyz[:, 2] > 2).astype(np.int32)})], what="train")
    >>> net = PointNetSeg(NetConfig(num_classes=2, k=4).scaled(0.125))
    >>> cfg = TrainConfig(batch_size=2, precise_bn_batches=3, blocks=BlockConfig(num_points=8))
    >>> precise_batchnorm(net, TrainingBlocks(clouds, cfg.blocks), cfg, rng=np.random.default_rng(0), device="cpu")
    >>> bn = next(m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d))
    >>> bn.num_batches_tracked.item(), bn.momentum  # 3 batches averaged, momentum restored
    (3, 0.1)
    """
    import torch

    bns = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    saved = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    net.train()
    with torch.no_grad():
        for _ in range(config.precise_bn_batches):
            feats, _, _ = sampler.sample(config.batch_size, rng, config)
            net(torch.from_numpy(feats).to(device))
    for m, mom in zip(bns, saved):
        m.momentum = mom


def labelled_clouds(clouds: Sequence[PointCloud | LabelledCloud | str | os.PathLike], *, what: str,
                    num_classes: int | None = None, config: TrainConfig = TrainConfig(),
                    features: tuple | None = None) -> list[LabelledCloud]:
    """Clouds (or cloud files) with labels as :class:`LabelledCloud` objects (those given as
    such pass through), their labels read from ``config.label_field`` and their input features
    ``config.features`` with the widths of ``features`` (the specs; when None, of the first cloud).

    Examples
    --------
    >>> cloud = PointCloud(np.zeros((3, 3)), {"labels": np.array([0, 1, -1])})
    >>> [(c.name, c.labels.tolist()) for c in labelled_clouds([cloud], what="train")]
    [('train cloud 0', [0, 1, -1])]
    """
    from crossdomain.io import read_cloud
    from crossdomain.learn3d.features import feature_specs

    out = []
    for k, c in enumerate(clouds):
        if isinstance(c, LabelledCloud):
            out.append(c)
            continue
        name = f"{what} cloud {k}" if isinstance(c, PointCloud) else str(c)
        cloud = c if isinstance(c, PointCloud) else read_cloud(c)
        if features is None:
            features = feature_specs(cloud.fields, config.features, what=name)
        out.append(LabelledCloud.from_cloud(cloud, name=name, num_classes=num_classes, label_field=config.label_field,
                                            binary_labels=config.binary_labels, features=features))
    return out


def _lr(config: TrainConfig, step: int, total: int) -> float:
    return config.lr * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / max(total, 1))))


def _comparable(config_dict: dict) -> dict:
    return {k: v for k, v in config_dict.items() if k not in RESUMABLE_CHANGES}


def validation_miou(net: Any, clouds: Sequence[LabelledCloud], *, config: TrainConfig, num_classes: int) -> float:
    """mIoU of the network's labels on the labelled points of ``clouds`` (all clouds pooled).

    Examples
    --------
    >>> import torch
    >>> from crossdomain.learn3d.ablations import PointNetSeg
    >>> from crossdomain.learn3d.config import BlockConfig, NetConfig
    >>> xyz = np.random.default_rng(0).uniform(0, 4, (20, 3))
    >>> clouds = labelled_clouds([PointCloud(xyz, {"labels": (xyz[:, 2] > 2).astype(np.int32)})], what="val")
    >>> net = PointNetSeg(NetConfig(num_classes=2, k=4).scaled(0.125))
    >>> with torch.no_grad():  # a network that says class 0 everywhere: IoUs 0.5 and 0
    ...     _ = net.classifier.weight.zero_(), net.classifier.bias.copy_(torch.tensor([1.0, 0.0]))
    >>> validation_miou(net, clouds, config=TrainConfig(blocks=BlockConfig(num_points=8)), num_classes=2)
    0.25
    """
    from crossdomain.learn3d.predict import predict_labels
    from crossdomain.metrics import segmentation_scores

    preds, truths = [], []
    for c in clouds:
        preds.append(predict_labels(c.xyz, net, blocks=config.blocks, batch_size=config.batch_size, seed=config.seed,
                                    features=c.features).labels)
        truths.append(c.labels)
    return float(segmentation_scores(np.concatenate(preds), np.concatenate(truths), num_classes=num_classes)["miou"])


def train_network(train: Sequence[PointCloud | str | os.PathLike], out_path: str | os.PathLike, *,
                  class_map: ClassMap | None = None, config: TrainConfig = TrainConfig(),
                  val: Sequence[PointCloud | str | os.PathLike] = (), resume: bool = False,
                  init: str | os.PathLike | None = None, progress: bool = True,
                  on_epoch: Callable[[EpochStats], None] | None = None) -> TrainResult:
    """Train one 3D network (``config.arch``, DGPointNet by default) on labelled clouds (see the
    module docstring); :func:`~crossdomain.learn3d.ensemble.train_ensemble` trains an ensemble.

    Parameters
    ----------
    train : clouds or cloud files with ``labels`` (int, -1 unlabelled) and optionally
        ``confidence`` (0..1); our LAS/PLY outputs of ``crossdomain transfer`` as they are.
    out_path : the ``.pt`` weights file to write.
    class_map : the classes; when None, ``"0" .. "C-1"`` for the labels found (or the class map
        of ``init``).
    config : training settings (``config.net.num_classes`` is replaced by the class count).
    val : clouds with ``labels`` scored after each epoch.
    resume : continue from ``OUT.ckpt.pt`` when it exists (same settings except ``epochs`` and
        ``device``).
    init : start from the parameters (and the architecture and blocks) of a weights file with
        the same classes.
    progress : tqdm bar per epoch.
    on_epoch : called with each epoch's :class:`EpochStats`.

    Raises
    ------
    ValidationError
        A cloud without labels or with labels outside the class map, a folder at ``out_path``,
        a checkpoint of other settings, an ``init`` file of another class count.
    FileFormatError
        An ``init`` file or checkpoint that is not ours or does not fit.

    Examples
    --------
    Two classes split by height, a few steps of a narrow network:

    >>> import tempfile
    >>> from crossdomain.learn3d.config import BlockConfig, NetConfig
    >>> xyz = np.random.default_rng(0).uniform(0, 10, (2000, 3))
    >>> cloud = PointCloud(xyz, {"labels": (xyz[:, 2] > 5).astype(np.int32)})
    >>> cfg = TrainConfig(net=NetConfig(k=8).scaled(0.125), blocks=BlockConfig(num_points=128), epochs=1,
    ...                   steps_per_epoch=3, batch_size=2)
    >>> r = train_network([cloud], Path(tempfile.mkdtemp()) / "m.pt", config=cfg, progress=False)
    >>> r.weights_path.name, r.checkpoint_path.name, len(r.step_losses), r.class_map.names
    ('m.pt', 'm.ckpt.pt', 3, ('0', '1'))
    """
    import torch

    from crossdomain.learn3d.arch_configs import build_network
    from crossdomain.segmenters._torch import torch_device

    out = _check_output(out_path, config, train)
    device = torch_device(config.device)
    run = _prepare_run(train, val, class_map=class_map, config=config, init=init)
    config, class_map = run.config, run.class_map
    torch.manual_seed(config.seed)
    net = build_network(config.arch, run.net_config)
    if run.init_net is not None:
        net.load_state_dict(run.init_net.state_dict())
    net = net.to(device)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    ckpt_path, hist_path = checkpoint_path(out), out.with_name(out.stem + ".history.json")
    history: list[EpochStats] = []
    step, best_miou, best_epoch = 0, -math.inf, 0
    if resume and ckpt_path.exists():
        step, best_miou, best_epoch, history = _restore(ckpt_path, net, optimiser, config=config, class_map=class_map)
    step_losses: list[float] = []
    for epoch in range(len(history) + 1, config.epochs + 1):
        t0 = time.perf_counter()
        losses = _train_epoch(net, optimiser, run, epoch=epoch, first_step=step, device=device, progress=progress)
        step += len(losses)
        step_losses.extend(losses)
        miou = _end_of_epoch(net, run, step=step, device=device)
        stats = EpochStats(epoch, float(np.mean(losses)), miou, time.perf_counter() - t0)
        history.append(stats)
        score = -1.0 if math.isnan(miou) else miou
        if not run.val_clouds or score >= best_miou:
            best_miou, best_epoch = score, epoch
            save_weights(out, net, replace(run.info, meta={"epoch": epoch, "step": step,
                                                           "val_miou": None if math.isnan(miou) else miou,
                                                           "train_clouds": [c.name for c in run.clouds]}))
        _save_checkpoint(ckpt_path, net, optimiser, info=run.info, config=config, step=step, history=history,
                         best=(best_miou, best_epoch))
        _write_history(hist_path, run, history, best_epoch)
        if on_epoch is not None:
            on_epoch(stats)
    if not out.exists():
        raise ValidationError(f"resume: {ckpt_path} already holds all {config.epochs} epochs but {out} is missing; "
                              "raise --epochs or train anew")
    return TrainResult(out, ckpt_path, hist_path, class_map, history, step_losses, best_epoch)


@dataclass(eq=False)
class _Run:
    """What one run of :func:`train_network` trains on, as :func:`_prepare_run` sets it up."""

    config: TrainConfig       # ``net.num_classes`` set; the blocks and sizes of ``init`` when given
    class_map: ClassMap
    net_config: Any           # the settings of ``config.arch`` with the class and input channel counts
    clouds: list[LabelledCloud]
    val_clouds: list[LabelledCloud]
    sampler: TrainingBlocks
    class_weight: np.ndarray  # (C,) float32 loss weight per class
    steps: int                # per epoch
    init_net: Any = None      # the network of ``init``, whose parameters the run starts from

    @property
    def info(self) -> ModelInfo:
        return ModelInfo(self.net_config, self.config.blocks, self.class_map, arch=self.config.arch,
                         features=self.clouds[0].feature_specs)


def _check_output(out_path: str | os.PathLike, config: TrainConfig, train: Sequence) -> Path:
    """``out_path`` as a Path, after the checks of :func:`train_network`'s arguments that need no data."""
    out = Path(out_path)
    if config.ensemble != 1:
        raise ValidationError(f"config.ensemble: train_network trains one network, got {config.ensemble}; "
                              "use crossdomain.learn3d.ensemble.train_ensemble")
    if out.suffix != ".pt":
        raise ValidationError(f"out_path: expected a .pt file name, got {out}")
    if out.is_dir():
        raise ValidationError(f"out_path: {out} is a folder")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{out.parent}: no such folder for the output")
    if not train:
        raise ValidationError("train: expected at least one labelled cloud, got none")
    return out


def _prepare_run(train: Sequence, val: Sequence, *, class_map: ClassMap | None, config: TrainConfig,
                 init: str | os.PathLike | None) -> _Run:
    """The clouds, classes, settings and block sampler of a run (``init``'s classes, blocks and
    sizes when given)."""
    from crossdomain.learn3d.config import IN_CHANNELS
    from crossdomain.learn3d.features import feature_channels

    init_net = init_info = None
    if init is not None:
        init_net, init_info = load_model(init)
        class_map = class_map or init_info.class_map
    clouds = labelled_clouds(train, what="training", num_classes=None if class_map is None else len(class_map),
                             config=config)
    specs = clouds[0].feature_specs
    if class_map is None:
        C = max(2, max(int(c.labels.max()) for c in clouds) + 1)
        class_map = ClassMap(tuple(str(i) for i in range(C)))
    C = len(class_map)
    if C < 2:
        raise ValidationError(f"class_map: expected at least 2 classes, got {list(class_map.names)}")
    if init_info is not None:
        if init_info.net.num_classes != C:
            raise ValidationError(f"init: {init} has {init_info.net.num_classes} classes {list(init_info.class_map.names)}, "
                                  f"the training data {C} {list(class_map.names)}")
        if init_info.arch != config.arch or init_info.features != specs:
            raise ValidationError(f"init: {init} is a {init_info.arch} on features {[f.name for f in init_info.features]}, "
                                  f"this run a {config.arch} on {list(config.features)}")
        arch_field = {"pointnet2": "pointnet2", "contextual": "contextual"}.get(config.arch, "net")
        config = replace(config, blocks=init_info.blocks, **{arch_field: init_info.net})
    config = replace(config, net=replace(config.net, num_classes=C))
    net_config = config.arch_config(num_classes=C, in_channels=IN_CHANNELS + feature_channels(specs))
    val_clouds = labelled_clouds(val, what="validation", num_classes=C, config=config, features=specs)
    sampler = TrainingBlocks(clouds, config.blocks)
    weights_c = class_weights(sampler.class_counts(C)) if config.class_balance else np.ones(C, np.float32)
    steps = config.steps_per_epoch or max(1, math.ceil(sampler.num_labelled / (config.batch_size * config.blocks.num_points)))
    return _Run(config, class_map, net_config, clouds, val_clouds, sampler, weights_c, steps, init_net)


def _rng_devices(device: Any) -> list[int]:
    """The CUDA devices whose random state ``torch.random.fork_rng`` keeps."""
    return [device.index or 0] if device.type == "cuda" else []


def _train_epoch(net: Any, optimiser: Any, run: _Run, *, epoch: int, first_step: int, device: Any,
                 progress: bool) -> list[float]:
    """The ``run.steps`` steps of one epoch from step ``first_step`` (each seeded by (seed,
    step)); their losses."""
    import torch
    from tqdm.auto import tqdm

    from crossdomain.learn3d.net import transform_regulariser

    config = run.config
    total = run.steps * config.epochs
    w_class = torch.from_numpy(run.class_weight).to(device)
    net.train()
    losses: list[float] = []
    bar = tqdm(range(run.steps), desc=f"epoch {epoch}/{config.epochs}", unit="step", disable=not progress, leave=False)
    for k in bar:
        step = first_step + k
        rng = np.random.default_rng([config.seed, step])
        feats, labels, conf = run.sampler.sample(config.batch_size, rng, config)
        x = torch.from_numpy(feats).to(device)
        y = torch.from_numpy(labels).to(device)
        for group in optimiser.param_groups:
            group["lr"] = _lr(config, step, total)
        with torch.random.fork_rng(devices=_rng_devices(device)):
            torch.manual_seed(config.seed * 1_000_003 + step)
            logits, trans = net(x, return_transform=True)
        loss = point_loss(logits, y, torch.from_numpy(conf).to(device), w_class)
        loss = loss + config.feature_transform_weight * transform_regulariser(trans)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    return losses


def _end_of_epoch(net: Any, run: _Run, *, step: int, device: Any) -> float:
    """After an epoch's last step (``step`` steps done): BatchNorm's statistics re-estimated
    (:func:`precise_batchnorm`), then the validation mIoU (NaN without validation clouds)."""
    import torch

    config = run.config
    if config.precise_bn_batches:
        with torch.random.fork_rng(devices=_rng_devices(device)):
            torch.manual_seed(config.seed * 1_000_003 + step)
            precise_batchnorm(net, run.sampler, config, rng=np.random.default_rng([config.seed, step, 1]), device=device)
    if not run.val_clouds:
        return float("nan")
    return validation_miou(net, run.val_clouds, config=config, num_classes=len(run.class_map))


def _write_history(path: Path, run: _Run, history: list[EpochStats], best_epoch: int) -> None:
    """``OUT.history.json``: the settings, classes, clouds and per-epoch loss and mIoU, atomically."""
    record = {"config": run.config.to_dict(), "classes": list(run.class_map.names), "steps_per_epoch": run.steps,
              "train_clouds": [c.name for c in run.clouds], "val_clouds": [c.name for c in run.val_clouds],
              "labelled_points": run.sampler.num_labelled, "best_epoch": best_epoch,
              "epochs": [{"epoch": h.epoch, "train_loss": h.train_loss, "seconds": h.seconds,
                          "val_miou": None if math.isnan(h.val_miou) else h.val_miou} for h in history]}
    text = json.dumps(record, indent=2, allow_nan=False)
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _save_checkpoint(path: Path, net: Any, optimiser: Any, *, info: ModelInfo, config: TrainConfig, step: int,
                     history: list[EpochStats], best: tuple[float, int]) -> None:
    import torch

    payload = weights_payload(net, info)
    payload.update({"format": CHECKPOINT_FORMAT, "optimizer": optimiser.state_dict(), "step": step,
                    "config": config.to_dict(), "best_miou": float(best[0]), "best_epoch": int(best[1]),
                    "history": [[h.epoch, h.train_loss, h.val_miou, h.seconds] for h in history]})
    write_atomic(path, lambda tmp: torch.save(payload, tmp))


def _restore(path: Path, net: Any, optimiser: Any, *, config: TrainConfig,
             class_map: ClassMap) -> tuple[int, float, int, list[EpochStats]]:
    data = read_torch_file(path, what="checkpoint")
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise FileFormatError(f"{path}: not a crossdomain 3D training checkpoint")
    saved, asked = _comparable(data.get("config", {})), _comparable(config.to_dict())
    if saved != asked:
        keys = sorted(k for k in set(saved) | set(asked) if saved.get(k) != asked.get(k))
        raise ValidationError(f"resume: {path} was written with other settings ({', '.join(keys)} differ); "
                              "train anew or use the same settings")
    if data.get("class_map", {}).get("names") != class_map_dict(class_map)["names"]:
        raise ValidationError(f"resume: {path} has classes {data.get('class_map', {}).get('names')}, "
                              f"this run {list(class_map.names)}")
    load_state(net, data.get("state_dict"), path=path)
    try:
        optimiser.load_state_dict(data["optimizer"])
        history = [EpochStats(int(e), float(l), float(m), float(s)) for e, l, m, s in data["history"]]
        return int(data["step"]), float(data["best_miou"]), int(data["best_epoch"]), history
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: damaged checkpoint ({exc})") from None
