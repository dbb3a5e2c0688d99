"""Segment Anything (SAM, SAM 2) through transformers, prompted by what is already labelled
(the ``sam:DIR`` SPEC).

SAM cuts an image into masks where it is prompted, but knows no classes. Here the prompts come
with classes: labelled seed points (pixels of labelled 3D points the photo sees, see
:mod:`crossdomain.transfer.prompts`) and labelled boxes (projected instances), all in the
OpenCV pixel convention (x = column, y = row, centre of the top-left pixel at (0, 0)). Per photo:

1. the image encoder runs once; the photo is resized by the model's own processor (1024 px
   longest side for SAM), and every mask is resized back to the full photo;
2. **point prompts** (the default): for each class, up to ``points_per_class`` seeds spread
   over the photo (farthest-point order) are positive prompts, each one with the
   ``negatives_per_prompt`` nearest chosen seeds of other classes as negative points; **box
   prompts**: each box alone; or, with ``grid_points_per_side`` > 0, an **automatic grid** of
   single points (SAM's automatic mask generator: 32 per side, masks kept at a predicted IoU
   of at least 0.88);
3. each prompt gives one mask, the best of SAM's three by predicted IoU;
4. each mask takes the **majority class of the seeds inside it** (a point prompt's own seed
   always counts; a box's mask takes the box's class; a grid mask with no seed inside is
   dropped), with confidence ``predicted IoU x the majority's share``;
5. where masks overlap, the one with the higher predicted IoU wins; pixels no mask covers get
   -1 (no decision), so they give no votes.

No instances are returned: several prompts on one object give overlapping masks of it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive_int
from crossdomain.segmenters.base import BaseSegmenter, as_image, check_segmentation

#: Label of a padding point in transformers' SAM prompt encoder.
_PAD = -10


def _array(value: Any, shape: tuple[int, ...], dtype: Any, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=dtype)
    if a.size == 0:
        a = a.reshape((0,) + shape[1:])
    if a.ndim != len(shape) or any(s not in (-1, d) for s, d in zip(shape, a.shape)):
        raise ValidationError(f"{name}: expected shape {tuple('N' if s == -1 else s for s in shape)}, got {a.shape}")
    return a


@dataclass(frozen=True, eq=False)
class Prompts:
    """Labelled prompts for one photo, in pixels (OpenCV convention, x = column, y = row).

    Parameters
    ----------
    points_px : (P, 2) float64 seed points (x, y).
    point_labels : (P,) int32 class label of each seed (>= 0).
    boxes_px : (B, 4) float64 boxes (x0, y0, x1, y1), inclusive pixel extents.
    box_labels : (B,) int32 class label of each box (>= 0).

    Examples
    --------
    >>> p = Prompts(points_px=[[10, 20], [30, 5]], point_labels=[1, 2])
    >>> p.points_px.shape, p.boxes_px.shape
    ((2, 2), (0, 4))
    """

    points_px: Any = field(default_factory=lambda: np.zeros((0, 2)))
    point_labels: Any = field(default_factory=lambda: np.zeros(0, np.int32))
    boxes_px: Any = field(default_factory=lambda: np.zeros((0, 4)))
    box_labels: Any = field(default_factory=lambda: np.zeros(0, np.int32))

    def __post_init__(self) -> None:
        pts = _array(self.points_px, (-1, 2), np.float64, "points_px")
        plab = _array(self.point_labels, (-1,), np.int64, "point_labels").astype(np.int32)
        boxes = _array(self.boxes_px, (-1, 4), np.float64, "boxes_px")
        blab = _array(self.box_labels, (-1,), np.int64, "box_labels").astype(np.int32)
        if len(pts) != len(plab) or len(boxes) != len(blab):
            raise ValidationError(f"prompts: {len(pts)} points with {len(plab)} labels, {len(boxes)} boxes with {len(blab)} labels")
        if not (np.isfinite(pts).all() and np.isfinite(boxes).all()):
            raise ValidationError("prompts: points_px and boxes_px must be finite")
        if (plab < 0).any() or (blab < 0).any():
            raise ValidationError("prompts: point_labels and box_labels must be class labels >= 0 (drop unlabelled seeds)")
        for name, value in (("points_px", pts), ("point_labels", plab), ("boxes_px", boxes), ("box_labels", blab)):
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class SAMConfig:
    """How prompts are chosen and masks kept (defaults: SAM's automatic mask generator where it
    has a value; see the module docstring).

    Parameters
    ----------
    points_per_class : positive point prompts per class and photo.
    negatives_per_prompt : negative points (nearest chosen seeds of other classes) per prompt.
    grid_points_per_side : > 0: prompt an automatic n x n grid instead of the seeds (the seeds
        still classify the masks).
    grid_min_predicted_iou : grid masks with a lower predicted IoU are dropped.
    batch_size : prompts per mask-decoder pass.

    Examples
    --------
    >>> SAMConfig(grid_points_per_side=16).grid_min_predicted_iou
    0.88
    >>> SAMConfig(points_per_class=0)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: points_per_class: expected an integer > 0, got 0
    """

    points_per_class: int = 8
    negatives_per_prompt: int = 4
    grid_points_per_side: int = 0
    grid_min_predicted_iou: float = 0.88
    batch_size: int = 32

    def __post_init__(self) -> None:
        positive_int(self.points_per_class, name="points_per_class")
        positive_int(self.negatives_per_prompt, name="negatives_per_prompt", allow_zero=True)
        positive_int(self.grid_points_per_side, name="grid_points_per_side", allow_zero=True)
        positive_int(self.batch_size, name="batch_size")
        if not 0.0 <= float(self.grid_min_predicted_iou) <= 1.0:
            raise ValidationError(f"grid_min_predicted_iou: expected a value in [0, 1], got {self.grid_min_predicted_iou!r}")


def spread_points(points_px: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to ``k`` of ``points_px`` (P, 2) spread out: farthest-point order from the
    point nearest the median (deterministic).

    Examples
    --------
    >>> spread_points(np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]), 2).tolist()
    [1, 2]
    """
    pts = np.asarray(points_px, dtype=np.float64)
    if len(pts) <= k:
        return np.arange(len(pts))
    d = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    chosen = [int(np.argmin(d))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        np.minimum(d, np.linalg.norm(pts - pts[nxt], axis=1), out=d)
    return np.asarray(chosen)


def grid_points(height: int, width: int, n_per_side: int) -> np.ndarray:
    """(n*n, 2) float64 (x, y) pixel centres of SAM's automatic grid over an image.

    Examples
    --------
    >>> grid_points(4, 8, 2).tolist()
    [[1.5, 0.5], [5.5, 0.5], [1.5, 2.5], [5.5, 2.5]]
    """
    xs = (np.arange(n_per_side) + 0.5) * width / n_per_side - 0.5
    ys = (np.arange(n_per_side) + 0.5) * height / n_per_side - 0.5
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def point_prompts(prompts: Prompts, *, points_per_class: int, negatives_per_prompt: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point prompts of the seeds: ``(points (M, 1 + n, 2), point kinds (M, 1 + n), seed (M,))``.

    Point kind 1 is positive, 0 negative, -10 padding (fewer seeds of other classes than
    ``negatives_per_prompt``); ``seed`` is the index in ``prompts.points_px`` of each prompt's
    positive point.

    Examples
    --------
    >>> p = Prompts(points_px=[[0, 0], [1, 0], [9, 0]], point_labels=[1, 1, 2])
    >>> pts, kinds, seed = point_prompts(p, points_per_class=1, negatives_per_prompt=1)
    >>> pts.tolist(), kinds.tolist(), seed.tolist()
    ([[[0.0, 0.0], [9.0, 0.0]], [[9.0, 0.0], [0.0, 0.0]]], [[1, 0], [1, 0]], [0, 2])
    """
    xy, labels = prompts.points_px, prompts.point_labels
    chosen = np.concatenate([np.flatnonzero(labels == c)[spread_points(xy[labels == c], points_per_class)]
                             for c in np.unique(labels)]) if len(labels) else np.zeros(0, np.int64)
    n = 1 + negatives_per_prompt
    pts = np.zeros((len(chosen), n, 2))
    kinds = np.full((len(chosen), n), _PAD, dtype=np.int64)
    for m, i in enumerate(chosen):
        pts[m, 0], kinds[m, 0] = xy[i], 1
        others = chosen[labels[chosen] != labels[i]]
        if negatives_per_prompt and len(others):
            near = others[np.argsort(np.linalg.norm(xy[others] - xy[i], axis=1), kind="stable")[:negatives_per_prompt]]
            pts[m, 1:1 + len(near)], kinds[m, 1:1 + len(near)] = xy[near], 0
    return pts, kinds, chosen.astype(np.int64)


def mask_class(mask: np.ndarray, prompts: Prompts, *, own: int | None = None) -> tuple[int, float]:
    """Majority class of the seeds inside ``mask`` (H, W) bool and its share of them; a prompt's
    own seed ``own`` counts even when SAM left it out. ``(-1, 0.0)`` when no seed counts.

    Examples
    --------
    >>> m = np.zeros((2, 4), bool); m[:, :3] = True
    >>> mask_class(m, Prompts(points_px=[[0, 0], [1, 1], [2, 0], [3, 1]], point_labels=[2, 2, 1, 1]))
    (2, 0.6666666666666666)
    """
    H, W = mask.shape
    xy = prompts.points_px
    cols = np.clip(np.rint(xy[:, 0]).astype(np.int64), 0, W - 1)
    rows = np.clip(np.rint(xy[:, 1]).astype(np.int64), 0, H - 1)
    inside = mask[rows, cols]
    if own is not None:
        inside[own] = True
    if not inside.any():
        return -1, 0.0
    counts = np.bincount(prompts.point_labels[inside])
    label = int(np.argmax(counts))
    if own is not None and counts[prompts.point_labels[own]] == counts[label]:
        label = int(prompts.point_labels[own])          # ties go to the prompt's own class
    return label, float(counts[label] / counts.sum())


class SAMSegmenter(BaseSegmenter):
    """SAM or SAM 2 from a folder saved with ``save_pretrained``, prompted by labelled seeds.

    ``segment(image_rgb, prompts)`` segments one photo; without ``prompts`` it raises (SAM
    cannot tell classes). :class:`crossdomain.transfer.prompts.SeededSegmenter` makes the
    prompts of each view from a partly labelled cloud.

    Parameters
    ----------
    folder : model and processor of a ``sam`` or ``sam2`` model.
    class_map : the classes the prompts' labels stand for (SAM has none of its own).
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    config : prompt choice and mask filters.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from crossdomain.testing.hf_models import tiny_sam
    >>> folder = tiny_sam(Path(tempfile.mkdtemp()) / "sam", image_px=64)
    >>> seg = SAMSegmenter(folder, class_map=ClassMap(("background", "deck")))
    >>> seg.model_type, seg.class_map.names, seg.config.points_per_class
    ('sam', ('background', 'deck'), 8)
    >>> seg.segment(np.zeros((12, 16, 3), np.uint8))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: prompts: sam:...sam needs labelled prompts (a Prompts), got NoneType; in a transfer, give seeds (CLI: --seeds FIELD)
    """

    def __init__(self, folder: str | os.PathLike, *, class_map: ClassMap, device: str = "cpu",
                 config: SAMConfig = SAMConfig()) -> None:
        from crossdomain.segmenters._torch import torch_device
        from crossdomain.segmenters.hf import load_hf_model

        self.name = f"sam:{folder}"
        if not isinstance(class_map, ClassMap):
            raise ValidationError(f"class_map: {self.name}: SAM has no classes of its own; give the classes its prompts' "
                                  "labels stand for (CLI: --classes)")
        if not isinstance(config, SAMConfig):
            raise ValidationError(f"config: expected a SAMConfig, got {type(config).__name__}")
        model, self.processor, _, self.model_type = load_hf_model(folder, spec=self.name, kinds=("promptable",))
        self.class_map = class_map
        self.config = config
        self._torch_device = torch_device(device)
        self.model = model.to(self._torch_device)
        self.device = device

    def segment(self, image_rgb: np.ndarray, prompts: Prompts | None = None) -> Segmentation:
        """Segment one (H, W, 3) uint8 RGB photo from its labelled ``prompts``."""
        image = as_image(image_rgb)
        if not isinstance(prompts, Prompts):
            raise ValidationError(f"prompts: {self.name} needs labelled prompts (a Prompts), got {type(prompts).__name__}; "
                                  "in a transfer, give seeds (CLI: --seeds FIELD)")
        if len(prompts.point_labels) and prompts.point_labels.max() >= len(self.class_map) or \
                len(prompts.box_labels) and prompts.box_labels.max() >= len(self.class_map):
            raise ValidationError(f"prompts: labels outside the class map's 0..{len(self.class_map) - 1}")
        return check_segmentation(self._prompted(image, prompts), self.class_map, shape=image.shape[:2], source=self.name)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return self.segment(image_rgb)

    def _decode(self, image: np.ndarray, embeddings: Any, *, points: np.ndarray | None = None,
                kinds: np.ndarray | None = None, boxes: np.ndarray | None = None) -> tuple[list[Any], np.ndarray, Any]:
        """Best low-resolution mask logits (one (1, 1, 1, h, w) tensor per prompt), their predicted
        IoU (M,) and the processor's size entries for post-processing."""
        import torch

        cfg = self.config
        if points is not None:
            enc = self.processor(images=image, input_points=[points.tolist()], input_labels=[kinds.tolist()], return_tensors="pt")
            inputs = {"input_points": enc["input_points"], "input_labels": enc["input_labels"]}
        else:
            enc = self.processor(images=image, input_boxes=[boxes.tolist()], return_tensors="pt")
            inputs = {"input_boxes": enc["input_boxes"]}
        n = next(iter(inputs.values())).shape[1]
        logits, ious = [], []
        with torch.inference_mode():
            for b0 in range(0, n, cfg.batch_size):
                chunk = {k: v[:, b0:b0 + cfg.batch_size].to(self._torch_device) for k, v in inputs.items()}
                out = self.model(image_embeddings=embeddings, multimask_output=True, **chunk)
                iou = out.iou_scores[0].float()                              # (m, 3)
                best = iou.argmax(-1)
                rows = torch.arange(len(best), device=best.device)
                ious.append(iou[rows, best].cpu())
                logits.extend(out.pred_masks[0][rows, best][:, None, None].float().cpu().unbind(0))
        return [m[None] for m in logits], torch.cat(ious).numpy() if ious else np.zeros(0), enc

    def _full_mask(self, logits: Any, enc: Any) -> np.ndarray:
        if self.model_type == "sam":
            mask = self.processor.post_process_masks(logits, enc["original_sizes"], enc["reshaped_input_sizes"])[0]
        else:
            mask = self.processor.post_process_masks(logits, enc["original_sizes"])[0]
        return mask[0, 0].cpu().numpy().astype(bool)

    def _prompted(self, image: np.ndarray, prompts: Prompts) -> Segmentation:
        import torch

        cfg = self.config
        H, W = image.shape[:2]
        with torch.inference_mode():
            pixel_values = self.processor(images=image, return_tensors="pt")["pixel_values"].to(self._torch_device)
            embeddings = self.model.get_image_embeddings(pixel_values)
        jobs: list[tuple[Any, float, Any, str, int | None]] = []       # (logits, iou, enc, kind, own seed or box label)
        if cfg.grid_points_per_side:
            grid = grid_points(H, W, cfg.grid_points_per_side)[:, None]
            if len(prompts.point_labels):
                logits, ious, enc = self._decode(image, embeddings, points=grid, kinds=np.ones(grid.shape[:2], np.int64))
                jobs += [(m, float(s), enc, "grid", None) for m, s in zip(logits, ious) if s >= cfg.grid_min_predicted_iou]
        elif len(prompts.point_labels):
            pts, kinds, seed = point_prompts(prompts, points_per_class=cfg.points_per_class,
                                             negatives_per_prompt=cfg.negatives_per_prompt)
            logits, ious, enc = self._decode(image, embeddings, points=pts, kinds=kinds)
            jobs += [(m, float(s), enc, "point", int(i)) for m, s, i in zip(logits, ious, seed)]
        if len(prompts.box_labels):
            logits, ious, enc = self._decode(image, embeddings, boxes=prompts.boxes_px)
            jobs += [(m, float(s), enc, "box", int(c)) for m, s, c in zip(logits, ious, prompts.box_labels)]
        labels = np.full((H, W), -1, dtype=np.int32)
        confidence = np.zeros((H, W), dtype=np.float32)
        for logits, iou, enc, kind, own in sorted(jobs, key=lambda j: j[1]):   # ascending: the best writes last
            mask = self._full_mask(logits, enc)
            if kind == "box":
                label, share = int(own), 1.0
            else:
                label, share = mask_class(mask, prompts, own=own)
            if label < 0 or not mask.any():
                continue
            labels[mask] = label
            confidence[mask] = float(np.clip(iou, 0.0, 1.0)) * share
        return Segmentation(labels=labels, confidence=confidence)
