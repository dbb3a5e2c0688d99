"""torchvision semantic segmentation models as segmenters (``torchvision:NAME:WEIGHTS``).

Models: DeepLabV3 (ResNet-50, ResNet-101, MobileNetV3-Large), FCN (ResNet-50, ResNet-101) and
LR-ASPP (MobileNetV3-Large). Input is ImageNet-normalised (mean 0.485 0.456 0.406, std 0.229
0.224 0.225 on [0, 1] RGB); the output is the softmax of the ``"out"`` logits, which torchvision
already upsamples to the input size. Large photos are tiled (:mod:`crossdomain.segmenters.tiling`).

Weights, in order of preference:

- a local state dict, read with ``torch.load(..., weights_only=True)`` (what
  :func:`crossdomain.segmenters.training.finetune` writes); its class map is read from the
  ``<stem>.classes.json`` beside it, or given, or else named ``background, class_1, ...``;
- ``"pretrained"``: torchvision's own weights (COCO images with the 21 PASCAL VOC classes),
  downloaded to torch's cache on this explicit request only;
- ``None``: untrained weights (tests, or a start for training).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive_int
from crossdomain.segmenters._torch import fetch_pretrained, load_into, load_state_dict_file, to_normalised_batch, torch_device
from crossdomain.segmenters.base import BaseSegmenter, check_segmentation
from crossdomain.segmenters.classes import class_map_from_categories, generic_class_map, load_class_map
from crossdomain.segmenters.tiling import ScoresFn, Tiling, segment_tiled

SEMANTIC_MODELS = (
    "deeplabv3_resnet50", "deeplabv3_resnet101", "deeplabv3_mobilenet_v3_large",
    "fcn_resnet50", "fcn_resnet101", "lraspp_mobilenet_v3_large",
)
#: The value of ``weights`` that asks for torchvision's pretrained weights (downloads once).
PRETRAINED = "pretrained"


def check_model_name(name: str, names: Sequence[str]) -> str:
    """Return ``name`` if it is one of ``names``, else raise UnsupportedFormatError listing them.

    Examples
    --------
    >>> check_model_name("fcn_resnet50", SEMANTIC_MODELS)
    'fcn_resnet50'
    >>> check_model_name("unet", ("fcn_resnet50", "fcn_resnet101"))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: torchvision model 'unet': expected one of ['fcn_resnet50', 'fcn_resnet101']
    """
    if name not in names:
        raise UnsupportedFormatError(f"torchvision model {name!r}: expected one of {list(names)}")
    return name


def classes_path(weights_path: str | os.PathLike) -> Path:
    """The class map file that goes with a weights file: ``model.pt`` -> ``model.classes.json``.

    Examples
    --------
    >>> classes_path("runs/bridge.pt").as_posix()
    'runs/bridge.classes.json'
    """
    p = Path(weights_path)
    return p.with_name(p.stem + ".classes.json")


def _head_key(name: str) -> str:
    return "classifier.low_classifier.weight" if name.startswith("lraspp") else "classifier.4.weight"


def num_classes_in(state_dict: dict[str, Any], name: str, *, path: str | os.PathLike) -> int:
    """Number of classes of a semantic model's state dict (rows of its last classifier layer).

    Examples
    --------
    >>> import torch
    >>> num_classes_in({"classifier.4.weight": torch.zeros(5, 256, 1, 1)}, "fcn_resnet50", path="m.pt")
    5
    >>> num_classes_in({"backbone.conv1.weight": torch.zeros(1)}, "lraspp_mobilenet_v3_large", path="m.pt")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: m.pt: not weights of torchvision lraspp_mobilenet_v3_large (no 'classifier.low_classifier.weight' parameter)
    """
    key = _head_key(name)
    if key not in state_dict:
        raise FileFormatError(f"{path}: not weights of torchvision {name} (no {key!r} parameter)")
    return int(state_dict[key].shape[0])


def resolve_class_map(n_classes: int, *, path: str | os.PathLike, class_map: ClassMap | None) -> ClassMap:
    """Class map of a weights file holding ``n_classes``: given, else its ``.classes.json``, else generic.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> resolve_class_map(3, path=d / "m.pt", class_map=None).names
    ('background', 'class_1', 'class_2')
    >>> _ = write_class_map_json(d / "m.classes.json", ClassMap(("background", "deck")), model_name="fcn_resnet50")
    >>> resolve_class_map(2, path=d / "m.pt", class_map=None).names
    ('background', 'deck')
    >>> resolve_class_map(3, path=d / "m.pt", class_map=None)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: ...m.pt: holds weights for 3 classes, the class map (...m.classes.json) has 2: ['background', 'deck']
    """
    if class_map is None:
        side = classes_path(path)
        class_map = load_class_map(side) if side.is_file() else generic_class_map(n_classes)
        source = str(side) if side.is_file() else "generic names"
    else:
        source = "class_map argument"
    if len(class_map) != n_classes:
        raise FileFormatError(f"{path}: holds weights for {n_classes} classes, the class map ({source}) has {len(class_map)}: {list(class_map.names)}")
    return class_map


def build_semantic_model(name: str, *, num_classes: int, aux_loss: bool = False) -> Any:
    """A torchvision semantic model with untrained weights (``weights=None, weights_backbone=None``).

    Examples
    --------
    >>> model = build_semantic_model("lraspp_mobilenet_v3_large", num_classes=2)
    >>> type(model).__name__, model.classifier.low_classifier.out_channels
    ('LRASPP', 2)
    """
    from torchvision.models import segmentation as tvseg

    check_model_name(name, SEMANTIC_MODELS)
    kwargs: dict[str, Any] = {"weights": None, "weights_backbone": None, "num_classes": int(num_classes)}
    if not name.startswith("lraspp"):
        kwargs["aux_loss"] = bool(aux_loss)
    return getattr(tvseg, name)(**kwargs)


def pretrained_semantic_model(name: str) -> tuple[Any, ClassMap]:
    """torchvision's pretrained model and its (VOC) class map; downloads on first use.

    Examples
    --------
    The name is checked before anything is fetched:

    >>> pretrained_semantic_model("deeplabv3_resnet18")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: torchvision model 'deeplabv3_resnet18': expected one of ['deeplabv3_resnet50', ...]
    """
    from torchvision.models import get_model_weights
    from torchvision.models import segmentation as tvseg

    check_model_name(name, SEMANTIC_MODELS)
    weights = get_model_weights(name).DEFAULT
    fetch_pretrained(weights, name=name)
    model = getattr(tvseg, name)(weights=weights)
    return model, class_map_from_categories(weights.meta["categories"])


def load_semantic_model(name: str, weights: str | os.PathLike | None, *, class_map: ClassMap | None = None,
                        num_classes: int | None = None) -> tuple[Any, ClassMap]:
    """Build model ``name`` with ``weights`` (path, ``"pretrained"`` or None) and find its class map.

    Examples
    --------
    >>> import tempfile, torch
    >>> name = "lraspp_mobilenet_v3_large"
    >>> model, cm = load_semantic_model(name, None, class_map=ClassMap(("background", "deck")))
    >>> cm.names, model.classifier.high_classifier.out_channels
    (('background', 'deck'), 2)
    >>> d = Path(tempfile.mkdtemp())
    >>> torch.save(model.state_dict(), d / "deck.pt")
    >>> _ = write_class_map_json(d / "deck.classes.json", cm, model_name=name)
    >>> again, cm2 = load_semantic_model(name, d / "deck.pt")
    >>> cm2.names, bool(torch.equal(again.classifier.low_classifier.weight, model.classifier.low_classifier.weight))
    (('background', 'deck'), True)
    """
    check_model_name(name, SEMANTIC_MODELS)
    if weights is None:
        if class_map is None and num_classes is None:
            raise ValidationError(f"torchvision {name} with untrained weights: give class_map or num_classes")
        n = len(class_map) if class_map is not None else positive_int(num_classes, name="num_classes")
        if class_map is not None and num_classes is not None and n != num_classes:
            raise ValidationError(f"num_classes: {num_classes} disagrees with the class map's {n} classes")
        return build_semantic_model(name, num_classes=n), class_map or generic_class_map(n)
    if str(weights) == PRETRAINED:
        model, own = pretrained_semantic_model(name)
        if class_map is not None and len(class_map) != len(own):
            raise ValidationError(
                f"class_map: torchvision's pretrained {name} has {len(own)} classes ({', '.join(own.names)}), "
                f"got {len(class_map)}; to map them onto your classes use remap_to")
        return model, class_map or own
    state = load_state_dict_file(weights)
    n = num_classes_in(state, name, path=weights)
    cm = resolve_class_map(n, path=weights, class_map=class_map)
    model = build_semantic_model(name, num_classes=n, aux_loss=any(k.startswith("aux_classifier.") for k in state))
    load_into(model, state, path=weights, what=f"torchvision {name} with {n} classes")
    return model, cm


def replace_head(model: Any, name: str, num_classes: int) -> Any:
    """Give a semantic model a new, untrained last layer for ``num_classes`` classes, in place.

    The final 1x1 convolution of the classifier (both of them for LR-ASPP) is replaced; the
    auxiliary classifier, used only for an auxiliary training loss, is removed.

    Examples
    --------
    >>> model = build_semantic_model("lraspp_mobilenet_v3_large", num_classes=21)
    >>> head = replace_head(model, "lraspp_mobilenet_v3_large", 3).classifier
    >>> head.low_classifier.out_channels, head.high_classifier.out_channels, model.aux_classifier
    (3, 3, None)
    """
    import torch.nn as nn

    check_model_name(name, SEMANTIC_MODELS)
    n = positive_int(num_classes, name="num_classes")
    if name.startswith("lraspp"):
        head = model.classifier
        head.low_classifier = nn.Conv2d(head.low_classifier.in_channels, n, 1)
        head.high_classifier = nn.Conv2d(head.high_classifier.in_channels, n, 1)
    else:
        last = model.classifier[4]
        model.classifier[4] = nn.Conv2d(last.in_channels, n, 1)
    model.aux_classifier = None
    return model


def semantic_scores_fn(model: Any, device: Any) -> ScoresFn:
    """(B, h, w, 3) uint8 -> (B, C, h, w) float32 softmax probabilities of ``model`` (eval mode).

    Examples
    --------
    >>> model = build_semantic_model("lraspp_mobilenet_v3_large", num_classes=3).eval()
    >>> probs = semantic_scores_fn(model, "cpu")(np.zeros((1, 8, 8, 3), np.uint8))
    >>> probs.shape, probs.dtype, bool(np.allclose(probs.sum(axis=1), 1.0))
    ((1, 3, 8, 8), dtype('float32'), True)
    """
    import torch

    def scores(batch: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            logits = model(to_normalised_batch(batch, device))["out"]
            return logits.softmax(dim=1).float().cpu().numpy()

    return scores


class TorchvisionSegmenter(BaseSegmenter):
    """A torchvision semantic segmentation model.

    Parameters
    ----------
    model_name : one of :data:`SEMANTIC_MODELS`.
    weights : path of a state dict, ``"pretrained"`` (torchvision's, downloaded on request) or
        None (untrained).
    class_map : the model's classes; see the module docstring for the default.
    num_classes : with ``weights=None`` and no class map, the number of classes.
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    tiling : when and how large photos are tiled.
    batch_size : images or tiles per forward pass.
    return_scores : return (C, H, W) float32 probabilities instead of labels + confidence
        (C x H x W x 4 bytes: 3 GB for 21 classes on a 36 MP photo).

    Examples
    --------
    >>> seg = TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=None, num_classes=3)
    >>> out = seg.segment(np.zeros((48, 64, 3), np.uint8))
    >>> out.labels.shape, out.labels.dtype, out.confidence.dtype
    ((48, 64), dtype('int32'), dtype('float32'))
    """

    def __init__(self, model_name: str, *, weights: str | os.PathLike | None = None, class_map: ClassMap | None = None,
                 num_classes: int | None = None, device: str = "cpu", tiling: Tiling = Tiling(),
                 batch_size: int = 4, return_scores: bool = False) -> None:
        self._torch_device = torch_device(device)
        model, self.class_map = load_semantic_model(model_name, weights, class_map=class_map, num_classes=num_classes)
        self.model = model.eval().to(self._torch_device)
        self.model_name = model_name
        self.device = device
        self.tiling = tiling
        self.batch_size = positive_int(batch_size, name="batch_size")
        self.return_scores = bool(return_scores)
        self.name = f"torchvision:{model_name}" + (f":{weights}" if weights is not None else "")
        self._scores = semantic_scores_fn(self.model, self._torch_device)

    def tile_scores(self, tiles_rgb: np.ndarray) -> np.ndarray:
        """(B, h, w, 3) uint8 RGB tiles -> (B, C, h, w) float32 class probabilities."""
        return self._scores(tiles_rgb)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return segment_tiled(image_rgb, self._scores, num_classes=len(self.class_map), tiling=self.tiling,
                             batch_size=self.batch_size, return_scores=self.return_scores)

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        """Segment several images; same-size images that need no tiles share forward passes."""
        from crossdomain.segmenters.base import as_image

        images = [as_image(im, name=f"images_rgb[{i}]") for i, im in enumerate(images_rgb)]
        out: list[Segmentation | None] = [None] * len(images)
        groups: dict[tuple[int, int], list[int]] = {}
        for i, im in enumerate(images):
            if self.tiling.needs_tiles(im.shape):
                out[i] = self.segment(im)
            else:
                groups.setdefault(im.shape[:2], []).append(i)
        for shape, idx in groups.items():
            for b0 in range(0, len(idx), self.batch_size):
                chunk = idx[b0:b0 + self.batch_size]
                scores = self._scores(np.stack([images[i] for i in chunk]))
                for i, s in zip(chunk, scores):
                    if self.return_scores:
                        seg = Segmentation(scores=s)
                    else:
                        lab = np.argmax(s, axis=0).astype(np.int32)
                        seg = Segmentation(labels=lab, confidence=np.take_along_axis(s, lab[None], 0)[0])
                    out[i] = check_segmentation(seg, self.class_map, shape=shape, source=self.name)
        return out  # type: ignore[return-value]


def write_class_map_json(path: str | os.PathLike, class_map: ClassMap, *, model_name: str) -> Path:
    """Write ``class_map`` (plus the model name) as the JSON that goes with a weights file, atomically.

    Examples
    --------
    >>> import tempfile
    >>> p = write_class_map_json(Path(tempfile.mkdtemp()) / "deck.classes.json",
    ...                          ClassMap(("background", "deck")), model_name="fcn_resnet50")
    >>> data = json.loads(p.read_text())
    >>> data["names"], data["model"]
    (['background', 'deck'], 'fcn_resnet50')
    """
    from crossdomain.io.atomic import write_atomic

    data = dict(class_map.to_dict(), model=model_name)
    text = json.dumps(data, indent=2)
    return write_atomic(Path(path), lambda tmp: tmp.write_text(text, encoding="utf-8"))
