"""torchvision Mask R-CNN (v1 and v2) as an instance segmenter.

The rule for large photos is a resize, not tiles (instances cut by a tile border would need
merging): the network sees the photo scaled by ``min(1, max_side_px / longest side)`` (never
up), and each kept instance's mask probabilities are resized back to the full photo before
thresholding. torchvision's own resize to an 800 px short side is turned off.

Per-pixel output: instances with score >= ``score_threshold`` are kept, their masks are the
pixels with mask probability >= ``mask_threshold``, and a pixel covered by several takes the
label of the highest-scoring one, with that score as confidence. Uncovered pixels are
background (0) with confidence ``1 - max_i(score_i * p_i)`` over the kept instances.
Mask R-CNN normalises its input itself (ImageNet mean and standard deviation).
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.segmentation import InstanceMask, Segmentation
from crossdomain.core.validation import positive, positive_int
from crossdomain.segmenters._torch import fetch_pretrained, load_into, load_state_dict_file, torch_device
from crossdomain.segmenters.base import BaseSegmenter, as_image, check_segmentation
from crossdomain.segmenters.classes import class_map_from_categories, generic_class_map
from crossdomain.segmenters.torchvision_models import PRETRAINED, check_model_name, resolve_class_map

INSTANCE_MODELS = ("maskrcnn_resnet50_fpn", "maskrcnn_resnet50_fpn_v2")
_HEAD_KEY = "roi_heads.box_predictor.cls_score.weight"


def load_maskrcnn(name: str, weights: str | os.PathLike | None, *, class_map: ClassMap | None = None,
                  num_classes: int | None = None) -> tuple[Any, ClassMap]:
    """Build Mask R-CNN ``name`` with ``weights`` (path, ``"pretrained"`` or None) and its class map.

    Examples
    --------
    Untrained weights need the number of classes, and a weights file must be a Mask R-CNN's:

    >>> load_maskrcnn("maskrcnn_resnet50_fpn", None)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: torchvision maskrcnn_resnet50_fpn with untrained weights: give class_map or num_classes
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "fcn.pt"
    >>> torch.save({"classifier.4.weight": torch.zeros(3, 512, 1, 1)}, path)
    >>> load_maskrcnn("maskrcnn_resnet50_fpn_v2", path)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: ...fcn.pt: not weights of torchvision maskrcnn_resnet50_fpn_v2 (no 'roi_heads.box_predictor.cls_score.weight' parameter)
    """
    from torchvision.models import detection, get_model_weights

    check_model_name(name, INSTANCE_MODELS)
    builder = getattr(detection, name)
    if weights is None:
        if class_map is None and num_classes is None:
            raise ValidationError(f"torchvision {name} with untrained weights: give class_map or num_classes")
        n = len(class_map) if class_map is not None else positive_int(num_classes, name="num_classes")
        return builder(weights=None, weights_backbone=None, num_classes=n), class_map or generic_class_map(n)
    if str(weights) == PRETRAINED:
        w = get_model_weights(name).DEFAULT
        fetch_pretrained(w, name=name)
        own = class_map_from_categories(w.meta["categories"])
        if class_map is not None and len(class_map) != len(own):
            raise ValidationError(f"class_map: torchvision's pretrained {name} has {len(own)} COCO classes, got {len(class_map)}; "
                                  "to map them onto your classes use remap_to")
        return builder(weights=w), class_map or own
    state = load_state_dict_file(weights)
    if _HEAD_KEY not in state:
        raise FileFormatError(f"{weights}: not weights of torchvision {name} (no {_HEAD_KEY!r} parameter)")
    n = int(state[_HEAD_KEY].shape[0])
    cm = resolve_class_map(n, path=weights, class_map=class_map)
    model = builder(weights=None, weights_backbone=None, num_classes=n)
    load_into(model, state, path=weights, what=f"torchvision {name} with {n} classes")
    return model, cm


class MaskRCNNSegmenter(BaseSegmenter):
    """torchvision Mask R-CNN: instance masks plus per-pixel labels (see the module docstring).

    Parameters
    ----------
    model_name : ``"maskrcnn_resnet50_fpn"`` (v1) or ``"maskrcnn_resnet50_fpn_v2"``.
    weights : path of a state dict, ``"pretrained"`` (COCO, downloaded on request) or None.
    class_map, num_classes : as for :class:`~crossdomain.segmenters.torchvision_models.TorchvisionSegmenter`.
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    score_threshold : instances below this detector score are dropped.
    mask_threshold : mask probability at which a pixel belongs to an instance.
    max_side_px : the network sees the photo with its longest side at most this.
    max_instances : most detections kept per image.

    Examples
    --------
    >>> seg = MaskRCNNSegmenter("maskrcnn_resnet50_fpn", weights=None, num_classes=3, score_threshold=0.0)
    >>> out = seg.segment(np.zeros((48, 64, 3), np.uint8))
    >>> out.labels.shape, all(m.mask.shape == (48, 64) for m in out.instances)
    ((48, 64), True)
    """

    def __init__(self, model_name: str = "maskrcnn_resnet50_fpn", *, weights: str | os.PathLike | None = None,
                 class_map: ClassMap | None = None, num_classes: int | None = None, device: str = "cpu",
                 score_threshold: float = 0.5, mask_threshold: float = 0.5, max_side_px: int = 1333,
                 max_instances: int = 100) -> None:
        self._torch_device = torch_device(device)
        model, self.class_map = load_maskrcnn(model_name, weights, class_map=class_map, num_classes=num_classes)
        self.model = model.eval().to(self._torch_device)
        self.model.roi_heads.detections_per_img = positive_int(max_instances, name="max_instances")
        self.model_name = model_name
        self.device = device
        for value, label in ((score_threshold, "score_threshold"), (mask_threshold, "mask_threshold")):
            if not 0.0 <= float(value) <= 1.0:
                raise ValidationError(f"{label}: expected a value in [0, 1], got {value!r}")
        self.score_threshold = float(score_threshold)
        self.mask_threshold = float(mask_threshold)
        self.max_side_px = int(positive(max_side_px, name="max_side_px"))
        self.name = f"torchvision:{model_name}" + (f":{weights}" if weights is not None else "")

    def _forward(self, images: Sequence[np.ndarray]) -> list[dict[str, Any]]:
        import cv2
        import torch

        if len({im.shape for im in images}) > 1:  # torchvision scales a batch by one rule
            return [self._forward([im])[0] for im in images]
        h, w = images[0].shape[:2]
        scale = min(1.0, self.max_side_px / max(h, w))
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        tensors = []
        for im in images:
            if scale < 1.0:
                im = cv2.resize(im, size, interpolation=cv2.INTER_AREA)
            tensors.append(torch.from_numpy(np.ascontiguousarray(im)).to(self._torch_device).permute(2, 0, 1).float().div_(255.0))
        self.model.transform.min_size = (min(size),)
        self.model.transform.max_size = max(size)
        with torch.inference_mode():
            return list(self.model(tensors))

    def _to_segmentation(self, result: dict[str, Any], shape: tuple[int, int]) -> Segmentation:
        keep = result["scores"] >= self.score_threshold
        return instances_to_segmentation(result["scores"][keep], result["labels"][keep], result["masks"][keep], shape,
                                         mask_threshold=self.mask_threshold)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return self._to_segmentation(self._forward([image_rgb])[0], image_rgb.shape[:2])

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        images = [as_image(im, name=f"images_rgb[{i}]") for i, im in enumerate(images_rgb)]
        if not images:
            return []
        return [check_segmentation(self._to_segmentation(r, im.shape[:2]), self.class_map, shape=im.shape[:2], source=self.name)
                for r, im in zip(self._forward(images), images)]


def instances_to_segmentation(scores: Any, labels: Any, mask_probs: Any, shape: tuple[int, int], *,
                              mask_threshold: float = 0.5) -> Segmentation:
    """Per-pixel labels and instances of kept detections, by the rule of the module docstring.

    Parameters
    ----------
    scores : (N,) torch tensor of detector scores in [0, 1].
    labels : (N,) torch integer tensor of class labels (1..C-1).
    mask_probs : (N, 1, h, w) torch tensor of mask probabilities, resized here to ``shape``.
    shape : (H, W) of the photo.
    mask_threshold : mask probability at which a pixel belongs to an instance.

    Returns
    -------
    Segmentation with ``labels`` (H, W) int32, ``confidence`` (H, W) float32 and the instances,
    highest score first.

    Examples
    --------
    Two overlapping detections on a 2x5 photo; the better one wins where they overlap:

    >>> import torch
    >>> probs = torch.zeros(2, 1, 2, 5)
    >>> probs[0, 0, :, :3] = 0.9
    >>> probs[1, 0, :, 2:4] = 0.8
    >>> seg = instances_to_segmentation(torch.tensor([0.5, 0.75]), torch.tensor([1, 2]), probs, (2, 5))
    >>> seg.labels.tolist()
    [[1, 1, 2, 2, 0], [1, 1, 2, 2, 0]]
    >>> seg.confidence[0].round(2).tolist()
    [0.5, 0.5, 0.75, 0.75, 1.0]
    >>> [(m.label, m.score, int(m.mask.sum())) for m in seg.instances]
    [(2, 0.75, 4), (1, 0.5, 6)]
    """
    import torch
    import torch.nn.functional as F

    H, W = shape
    order = torch.argsort(scores)                       # ascending: the best writes last
    label_image = np.zeros((H, W), dtype=np.int32)
    confidence = np.zeros((H, W), dtype=np.float32)
    background_evidence = np.zeros((H, W), dtype=np.float32)
    instances: list[InstanceMask] = []
    for i in order.tolist():
        p = mask_probs[i:i + 1]
        if p.shape[-2:] != (H, W):
            p = F.interpolate(p, size=(H, W), mode="bilinear", align_corners=False)
        p = p[0, 0].float().cpu().numpy()
        score = float(scores[i])
        mask = p >= mask_threshold
        label_image[mask] = int(labels[i])
        confidence[mask] = score
        np.maximum(background_evidence, score * p, out=background_evidence)
        instances.append(InstanceMask(mask=mask, label=int(labels[i]), score=score))
    uncovered = label_image == 0
    confidence[uncovered] = 1.0 - np.clip(background_evidence[uncovered], 0.0, 1.0)
    instances.reverse()                                 # highest score first
    return Segmentation(labels=label_image, confidence=confidence, instances=instances)
