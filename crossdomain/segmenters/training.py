"""Fine-tuning a torchvision semantic model on the user's classes (transfer learning).

The model's last classifier layer is replaced by one for the user's C classes (the auxiliary
head is dropped), then the whole network is trained with AdamW on random ``crop_px`` crops,
mirrored left-right half the time, with cross-entropy ignoring unlabelled (-1) pixels. After
each epoch the validation images are segmented exactly as the saved segmenter will segment
them (whole or tiled, :mod:`crossdomain.segmenters.tiling`) and their mIoU is computed.

Output, written atomically: ``OUT.pt`` (a state dict, loadable with ``torch.load(...,
weights_only=True)`` and by ``get_segmenter("torchvision:NAME:OUT.pt")``), ``OUT.classes.json``
(the class map) and ``OUT.history.json`` (configuration and per-epoch loss and mIoU). With a
validation split the weights of the best epoch by mIoU are kept, otherwise those of the last.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive, positive_int
from crossdomain.io.atomic import write_atomic
from crossdomain.segmenters._torch import load_into, require_torch, load_state_dict_file, to_normalised_batch, torch_device
from crossdomain.segmenters.datasets import (LabelledImage, pair_images_and_masks, random_crop_flip, read_coco_samples,
                                             split_train_val)
from crossdomain.segmenters.tiling import Tiling, segment_tiled
from crossdomain.segmenters.torchvision_models import (PRETRAINED, SEMANTIC_MODELS, build_semantic_model, check_model_name,
                                                       classes_path, num_classes_in, pretrained_semantic_model, replace_head,
                                                       semantic_scores_fn, write_class_map_json)


@dataclass(frozen=True)
class TrainConfig:
    """Fine-tuning settings.

    Parameters
    ----------
    model : one of the torchvision semantic models.
    init : starting weights: None (untrained), ``"pretrained"`` (torchvision's, downloaded on
        this request) or the path of a local state dict of the same model (any class count).
    epochs : passes; each has ``steps_per_epoch`` optimiser steps.
    steps_per_epoch : None: ceil(training images / batch_size).
    batch_size : crops per step, at least 2 (BatchNorm needs two samples).
    crop_px : side of the random square crops, pixels.
    lr : AdamW learning rate.
    weight_decay : AdamW weight decay.
    val_fraction : share of the labelled images held out for validation (0: none).
    seed : seeds the split, the crops and the new head.
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    tiling : how validation images are segmented (as the saved segmenter will).

    Examples
    --------
    >>> TrainConfig(model="lraspp_mobilenet_v3_large", epochs=3).crop_px
    512
    >>> TrainConfig(batch_size=1)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: batch_size: expected at least 2 (BatchNorm layers need two samples per batch), got 1
    """

    model: str = "deeplabv3_resnet50"
    init: str | None = None
    epochs: int = 10
    steps_per_epoch: int | None = None
    batch_size: int = 4
    crop_px: int = 512
    lr: float = 1e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.2
    seed: int = 0
    device: str = "cpu"
    tiling: Tiling = field(default_factory=Tiling)

    def __post_init__(self) -> None:
        check_model_name(self.model, SEMANTIC_MODELS)
        positive_int(self.epochs, name="epochs")
        if self.steps_per_epoch is not None:
            positive_int(self.steps_per_epoch, name="steps_per_epoch")
        if positive_int(self.batch_size, name="batch_size") < 2:
            raise ValidationError(f"batch_size: expected at least 2 (BatchNorm layers need two samples per batch), got {self.batch_size}")
        positive_int(self.crop_px, name="crop_px")
        positive(self.lr, name="lr")
        positive(self.weight_decay, name="weight_decay", allow_zero=True)
        if not 0.0 <= float(self.val_fraction) < 1.0:
            raise ValidationError(f"val_fraction: expected a value in [0, 1), got {self.val_fraction!r}")


@dataclass(frozen=True)
class EpochStats:
    """One epoch: mean training loss, validation mIoU (NaN without validation), seconds.

    Examples
    --------
    >>> s = EpochStats(epoch=1, train_loss=0.72, val_miou=float("nan"), seconds=12.9)
    >>> s.epoch, s.train_loss, math.isnan(s.val_miou)
    (1, 0.72, True)
    """

    epoch: int
    train_loss: float
    val_miou: float
    seconds: float


@dataclass(frozen=True)
class TrainResult:
    """Where the model went and how training went (``step_losses``: one per optimiser step).

    Examples
    --------
    :func:`finetune` returns one; its paths lie side by side:

    >>> r = TrainResult(Path("run/deck.pt"), Path("run/deck.classes.json"), Path("run/deck.history.json"),
    ...                 ClassMap(("background", "deck")), [EpochStats(1, 0.7, 0.5, 3.0)], [0.8, 0.6], best_epoch=1)
    >>> r.weights_path.with_name(r.weights_path.stem + ".classes.json") == r.class_map_path, r.epochs[0].val_miou
    (True, 0.5)
    """

    weights_path: Path
    class_map_path: Path
    history_path: Path
    class_map: ClassMap
    epochs: list[EpochStats]
    step_losses: list[float]
    best_epoch: int


def confusion_matrix(truth: np.ndarray, pred: np.ndarray, num_classes: int) -> np.ndarray:
    """(C, C) int64 counts of (true, predicted) over the pixels where ``truth`` >= 0.

    Examples
    --------
    >>> truth = np.array([[0, 0, 1], [1, -1, 1]])
    >>> pred = np.array([[0, 1, 1], [1, 1, 0]])
    >>> confusion_matrix(truth, pred, 2).tolist()
    [[1, 1], [1, 2]]
    """
    keep = truth >= 0
    idx = truth[keep].astype(np.int64) * num_classes + pred[keep].astype(np.int64)
    return np.bincount(idx, minlength=num_classes * num_classes).reshape(num_classes, num_classes)


def mean_iou(confusion: np.ndarray) -> float:
    """Mean IoU over the classes present in the truth or the prediction (NaN if none).

    Examples
    --------
    >>> mean_iou(np.array([[2, 1], [0, 1]]))
    0.5833333333333333
    """
    tp = np.diag(confusion).astype(np.float64)
    union = confusion.sum(0) + confusion.sum(1) - tp
    present = union > 0
    return float(np.mean(tp[present] / union[present])) if present.any() else float("nan")


def initial_model(config: TrainConfig, num_classes: int) -> Any:
    """The model to fine-tune: ``config.init``'s weights with a head for ``num_classes``.

    Examples
    --------
    Start from a 5-class state dict and fine-tune for 2 classes: the backbone is kept, the head is new.

    >>> import tempfile, torch
    >>> name = "lraspp_mobilenet_v3_large"
    >>> path = Path(tempfile.mkdtemp()) / "five.pt"
    >>> five = build_semantic_model(name, num_classes=5)
    >>> torch.save(five.state_dict(), path)
    >>> model = initial_model(TrainConfig(model=name, init=str(path)), 2)
    >>> model.classifier.low_classifier.out_channels, model.aux_classifier
    (2, None)
    >>> bool(torch.equal(model.backbone["0"][0].weight, five.backbone["0"][0].weight))
    True
    """
    if config.init is None:
        return build_semantic_model(config.model, num_classes=num_classes)
    if str(config.init) == PRETRAINED:
        model, _ = pretrained_semantic_model(config.model)
        return replace_head(model, config.model, num_classes)
    state = load_state_dict_file(config.init)
    n = num_classes_in(state, config.model, path=config.init)
    model = build_semantic_model(config.model, num_classes=n, aux_loss=any(k.startswith("aux_classifier.") for k in state))
    load_into(model, state, path=config.init, what=f"torchvision {config.model} with {n} classes")
    if n != num_classes:
        replace_head(model, config.model, num_classes)
    model.aux_classifier = None
    return model


def _batch(samples: Sequence[LabelledImage], loaded: Callable[[int], tuple[np.ndarray, np.ndarray]], *, config: TrainConfig,
           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    for _ in range(20):  # a crop may hold no labelled pixel when labels are scribbles
        crops = [random_crop_flip(*loaded(int(i)), crop_px=config.crop_px, rng=rng)
                 for i in rng.integers(0, len(samples), size=config.batch_size)]
        labels = np.stack([c[1] for c in crops])
        if (labels >= 0).any():
            break
    return np.stack([c[0] for c in crops]), labels


def _check_finetune_inputs(samples: Sequence[LabelledImage], out_path: str | os.PathLike, class_map: ClassMap) -> Path:
    """``out_path`` as a Path, after the checks of :func:`finetune_samples` that need no model."""
    out = Path(out_path)
    if out.suffix != ".pt":
        raise ValidationError(f"out_path: expected a .pt file name, got {out}")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{out.parent}: no such folder for the output")
    if len(class_map) < 2:
        raise ValidationError(f"class_map: expected at least 2 classes (background and one more), got {list(class_map.names)}")
    if not samples:
        raise ValidationError("samples: expected at least one labelled image, got none")
    return out


def finetune_samples(samples: Sequence[LabelledImage], out_path: str | os.PathLike, *, class_map: ClassMap,
                     config: TrainConfig = TrainConfig(), progress: bool = True,
                     on_epoch: Callable[[EpochStats], None] | None = None) -> TrainResult:
    """Fine-tune on labelled samples (see the module docstring); ``out_path`` is the ``.pt`` file.

    Raises
    ------
    ValidationError
        Fewer than 2 classes, labels outside the class map, too few images for the split,
        an existing folder at ``out_path``.
    MissingDependencyError
        PyTorch / torchvision are not installed (the ``crossdomain[torch]`` extra).

    Examples
    --------
    :func:`finetune` shows a run; the inputs are checked before any model is built:

    >>> import tempfile
    >>> sample = LabelledImage(image=np.zeros((8, 8, 3), np.uint8), labels=np.zeros((8, 8), np.int32))
    >>> finetune_samples([sample], Path(tempfile.mkdtemp()) / "deck.pt", class_map=ClassMap(("background",)))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: class_map: expected at least 2 classes (background and one more), got ['background']
    >>> finetune_samples([sample], "deck.pth", class_map=ClassMap(("background", "deck")))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: out_path: expected a .pt file name, got deck.pth
    """
    require_torch("training a torchvision model")
    import torch
    from tqdm import tqdm

    out = _check_finetune_inputs(samples, out_path, class_map)
    C = len(class_map)
    device = torch_device(config.device)
    train, val = split_train_val(list(samples), val_fraction=config.val_fraction, seed=config.seed)
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def loaded(i: int, pool: Sequence[LabelledImage] = train) -> tuple[np.ndarray, np.ndarray]:
        if i not in cache:
            image, labels = pool[i].load()
            if labels.max() >= C or labels.min() < -1:
                raise ValidationError(f"{pool[i].name}: labels {labels.min()}..{labels.max()} outside -1..{C - 1} of the class map")
            if len(cache) >= 32:
                cache.pop(next(iter(cache)))
            cache[i] = (image, labels)
        return cache[i]

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = initial_model(config, C).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    loss_fn = torch.nn.CrossEntropyLoss(ignore_index=-1)
    steps = config.steps_per_epoch or math.ceil(len(train) / config.batch_size)
    history: list[EpochStats] = []
    step_losses: list[float] = []
    best_miou, best_epoch = -math.inf, 0
    cm_path, hist_path = classes_path(out), out.with_name(out.stem + ".history.json")

    for epoch in range(1, config.epochs + 1):
        t0 = time.perf_counter()
        model.train()
        losses = []
        bar = tqdm(range(steps), desc=f"epoch {epoch}/{config.epochs}", unit="step", disable=not progress, leave=False)
        for _ in bar:
            images, labels = _batch(train, loaded, config=config, rng=rng)
            x = to_normalised_batch(images, device)
            y = torch.from_numpy(labels.astype(np.int64)).to(device)
            loss = loss_fn(model(x)["out"], y)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
        step_losses.extend(losses)
        miou = _validate(model, val, C, device=device, tiling=config.tiling) if val else float("nan")
        stats = EpochStats(epoch, float(np.mean(losses)), miou, time.perf_counter() - t0)
        history.append(stats)
        score = -1.0 if math.isnan(miou) else miou   # validation images with no labelled pixel
        if not val or score >= best_miou:
            best_miou, best_epoch = score, epoch
            state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
            write_atomic(out, lambda tmp: torch.save(state, tmp))
            write_class_map_json(cm_path, class_map, model_name=config.model)
        record = {"config": _config_dict(config), "train_images": len(train), "val_images": len(val),
                  "best_epoch": best_epoch,
                  "epochs": [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(h).items()}
                             for h in history]}
        text = json.dumps(record, indent=2, default=str, allow_nan=False)
        write_atomic(hist_path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
        if on_epoch is not None:
            on_epoch(stats)
    return TrainResult(out, cm_path, hist_path, class_map, history, step_losses, best_epoch)


def _config_dict(config: TrainConfig) -> dict:
    d = asdict(config)
    d["init"] = None if config.init is None else str(config.init)
    return d


def _validate(model: Any, val: Sequence[LabelledImage], num_classes: int, *, device: Any, tiling: Tiling) -> float:
    model.eval()
    scores = semantic_scores_fn(model, device)
    confusion = np.zeros((num_classes, num_classes), dtype=np.int64)
    for sample in val:
        image, truth = sample.load()
        if truth.max() >= num_classes:
            raise ValidationError(f"{sample.name}: labels up to {truth.max()}, outside the class map's 0..{num_classes - 1}")
        pred = segment_tiled(image, scores, num_classes=num_classes, tiling=tiling).labels
        confusion += confusion_matrix(truth, pred, num_classes)
    return mean_iou(confusion)


def finetune(images_dir: str | os.PathLike, masks: str | os.PathLike, out_path: str | os.PathLike, *, class_map: ClassMap,
             config: TrainConfig = TrainConfig(), progress: bool = True,
             on_epoch: Callable[[EpochStats], None] | None = None) -> TrainResult:
    """Fine-tune a torchvision model on a folder of photos and their masks (or a COCO file).

    Parameters
    ----------
    images_dir : folder of photos.
    masks : folder of masks with the photos' file stems (pixel value = class id, 255 = not
        labelled), or a COCO ``.json`` annotation file with polygons (see
        :mod:`crossdomain.segmenters.datasets`).
    out_path : the ``.pt`` weights file to write (with ``.classes.json`` and ``.history.json``
        beside it).
    class_map : the user's classes, background first.
    config : training settings.
    progress : show a tqdm bar per epoch.
    on_epoch : called with each epoch's :class:`EpochStats`.

    Returns
    -------
    TrainResult

    Examples
    --------
    A few steps of LR-ASPP on two synthetic photos (a red square on black):

    >>> import tempfile
    >>> from crossdomain.io.images import write_image, write_mask
    >>> d = Path(tempfile.mkdtemp()); (d / "photos").mkdir(); (d / "masks").mkdir()
    >>> im = np.zeros((32, 32, 3), np.uint8); im[8:24, 8:24, 0] = 255
    >>> for k in range(2):
    ...     _ = write_image(d / "photos" / f"p{k}.png", im)
    ...     _ = write_mask(d / "masks" / f"p{k}.png", (im[..., 0] > 0).astype(int))
    >>> cfg = TrainConfig(model="lraspp_mobilenet_v3_large", epochs=1, steps_per_epoch=2, batch_size=2, crop_px=32)
    >>> r = finetune(d / "photos", d / "masks", d / "model.pt", class_map=ClassMap(("background", "red")), config=cfg, progress=False)
    >>> r.weights_path.name, r.class_map_path.name, len(r.step_losses)
    ('model.pt', 'model.classes.json', 2)
    """
    masks_path = Path(masks)
    if masks_path.suffix.lower() == ".json":
        samples = read_coco_samples(masks_path, images_dir, class_map=class_map)
    else:
        samples = pair_images_and_masks(images_dir, masks_path)
    return finetune_samples(samples, out_path, class_map=class_map, config=config, progress=progress, on_epoch=on_epoch)
