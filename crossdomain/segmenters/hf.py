"""Hugging Face ``transformers`` segmenters from a local folder (the ``hf:DIR`` SPEC).

``DIR`` is what ``model.save_pretrained(DIR)`` and ``processor.save_pretrained(DIR)`` wrote:
``config.json``, the weights (``model.safetensors`` or ``pytorch_model.bin``) and
``preprocessor_config.json``. Everything loads with ``local_files_only=True``: a missing or
incomplete folder is an error, never a download. The model type in ``config.json`` decides:

- **semantic** models (SegFormer, UperNet, DPT, BEiT, MobileViT, ...; transformers'
  ``AutoModelForSemanticSegmentation`` types) give per-pixel class probabilities: each image or
  tile goes through the model's own image processor (its resize and normalisation, with centre
  crops and padding turned off so that every pixel is scored), the logits are resized back to
  the tile bilinearly and soft-maxed. Large photos are tiled by
  :mod:`crossdomain.segmenters.tiling`, as the torchvision semantic models are;
- **mask-classification** models (Mask2Former, MaskFormer, OneFormer) give instances: the
  processor resizes the photo as the model expects, and each query whose most likely class is
  not "no object" and whose class probability is >= ``score_threshold`` is an instance whose
  mask is where its mask probability, resized to the full photo, is >= ``mask_threshold``.
  Per-pixel labels follow the rule of :mod:`crossdomain.segmenters.maskrcnn` (the highest
  scoring instance wins; uncovered pixels are background with confidence
  ``1 - max(score x mask probability)``). OneFormer runs its ``"panoptic"`` task.

Classes come from the config's ``id2label``. The toolkit's label 0 is background: when the
model's class 0 is not called background (ADE20K's is "wall", COCO's "person"), a background
class is put in front and model class ``i`` becomes label ``i + 1``; a semantic model then gives
background probability 0 everywhere, and only a remap (``remap_to=``, CLI ``--remap``) sends
model classes to it. Repeated names get their id appended (``"N/A_12"``).
"""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, MissingDependencyError, UnsupportedFormatError, ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive_int
from crossdomain.segmenters.base import BaseSegmenter, as_image, check_segmentation
from crossdomain.segmenters.tiling import ScoresFn, Tiling, segment_tiled

#: The install extra that brings transformers.
HF_EXTRA = "crossdomain[hf]"
#: Mask-classification model types (outputs ``class_queries_logits`` + ``masks_queries_logits``).
MASK_CLASSIFICATION_TYPES = ("mask2former", "maskformer", "oneformer")
#: Promptable model types, for ``sam:DIR`` (:mod:`crossdomain.segmenters.sam`).
PROMPTABLE_TYPES = ("sam", "sam2")
#: Names of a model's class 0 that mean background (compared in lower case).
BACKGROUND_NAMES = ("background", "__background__", "_background_", "bg")
_WEIGHT_FILES = ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin", "pytorch_model.bin.index.json")


def require_transformers(what: str) -> Any:
    """Import and return ``transformers``, or say in one line which extra installs it.

    Raises
    ------
    MissingDependencyError
        transformers (or torch) is not installed.

    Examples
    --------
    >>> require_transformers("hf:models/segformer").__name__
    'transformers'
    """
    try:
        import torch  # noqa: F401
        import transformers
    except ImportError as exc:
        missing = getattr(exc, "name", None) or "transformers"
        raise MissingDependencyError(f"{what} needs Hugging Face transformers ({missing} is not installed): "
                                     f"pip install '{HF_EXTRA}'") from None
    return transformers


@contextmanager
def _quiet_transformers() -> Iterator[None]:
    """No progress bars or info lines from transformers while loading (restored after)."""
    from transformers.utils import logging

    bars = logging.is_progress_bar_enabled()
    level = logging.get_verbosity()
    logging.disable_progress_bar()
    logging.set_verbosity_error()
    try:
        yield
    finally:
        logging.set_verbosity(level)
        if bars:
            logging.enable_progress_bar()


def read_model_type(folder: str | os.PathLike, *, spec: str = "hf") -> tuple[Path, str]:
    """Check that ``folder`` holds a saved transformers model; return it and its ``model_type``.

    Raises
    ------
    FileNotFoundError
        No such folder.
    FileFormatError
        No ``config.json`` (or one without ``model_type``), no weights file, or no
        ``preprocessor_config.json`` / ``processor_config.json``.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> read_model_type(d)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: hf:...: not a saved transformers model (no config.json); save one with model.save_pretrained(DIR) and processor.save_pretrained(DIR)
    """
    p = Path(folder)
    if not p.exists():
        raise FileNotFoundError(f"{spec}:{p}: no such model folder (models load from local folders only, nothing is downloaded)")
    if not p.is_dir():
        raise FileFormatError(f"{spec}:{p}: expected a folder written by save_pretrained, got a file")
    config_file = p / "config.json"
    if not config_file.is_file():
        raise FileFormatError(f"{spec}:{p}: not a saved transformers model (no config.json); "
                              "save one with model.save_pretrained(DIR) and processor.save_pretrained(DIR)")
    try:
        model_type = json.loads(config_file.read_text(encoding="utf-8")).get("model_type")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as exc:
        raise FileFormatError(f"{spec}:{config_file}: not a transformers config ({exc})") from None
    if not isinstance(model_type, str) or not model_type:
        raise FileFormatError(f"{spec}:{config_file}: no 'model_type'; not a transformers model config")
    if not any((p / name).is_file() for name in _WEIGHT_FILES):
        raise FileFormatError(f"{spec}:{p}: config.json but no weights ({' or '.join(_WEIGHT_FILES[::2])}); "
                              "save them with model.save_pretrained(DIR)")
    if not any((p / name).is_file() for name in ("preprocessor_config.json", "processor_config.json")):
        raise FileFormatError(f"{spec}:{p}: no preprocessor_config.json; save the model's processor too: "
                              "AutoImageProcessor.from_pretrained(...).save_pretrained(DIR)")
    return p, model_type


def class_map_from_id2label(id2label: Mapping[Any, str], *, source: str = "id2label") -> tuple[ClassMap, int]:
    """The toolkit's class map of a model's ``id2label`` and the offset of model ids in it.

    The offset is 0 when the model's class 0 is background (see :data:`BACKGROUND_NAMES`), else
    1: a background class is put in front.

    Raises
    ------
    FileFormatError
        Ids that are not 0..K-1.

    Examples
    --------
    >>> cm, offset = class_map_from_id2label({0: "wall", 1: "building", 2: "N/A", 3: "N/A"})
    >>> cm.names, offset
    (('background', 'wall', 'building', 'N/A', 'N/A_3'), 1)
    >>> class_map_from_id2label({"0": "__background__", "1": "car"})[0].names
    ('background', 'car')
    """
    try:
        items = sorted((int(k), str(v).strip()) for k, v in dict(id2label).items())
    except (TypeError, ValueError):
        raise FileFormatError(f"{source}: expected integer class ids, got {list(dict(id2label))[:5]}") from None
    if [k for k, _ in items] != list(range(len(items))) or not items:
        raise FileFormatError(f"{source}: expected class ids 0..K-1, got {[k for k, _ in items][:10]}")
    names: list[str] = []
    for k, name in items:
        name = name or f"class_{k}"
        names.append(f"{name}_{k}" if name in names else name)
    if names[0].lower() in BACKGROUND_NAMES:
        return ClassMap(("background", *names[1:])), 0
    if "background" in names:
        names[names.index("background")] = f"background_{names.index('background')}"
    return ClassMap(("background", *names)), 1


def _own_class_map(model_config: Any, class_map: ClassMap | None, *, spec: str) -> tuple[ClassMap, int]:
    own, offset = class_map_from_id2label(model_config.id2label, source=f"{spec}: id2label")
    if class_map is None:
        return own, offset
    if len(class_map) != len(own):
        shown = ", ".join(own.names[:8]) + (", ..." if len(own) > 8 else "")
        raise ValidationError(
            f"class_map: {spec} has {len(own)} classes ({shown}), got {len(class_map)}; to merge the model's "
            "classes into yours use remap_to= and remap= (CLI: --classes with --remap FILE)")
    return class_map, offset


def _load(loader: Any, folder: Path, *, spec: str, what: str) -> Any:
    with _quiet_transformers():
        try:
            return loader.from_pretrained(str(folder), local_files_only=True)
        except Exception as exc:  # OSError, ValueError, SafetensorError, ... by what is wrong in the folder
            first = next((s.strip() for s in str(exc).splitlines() if s.strip()), type(exc).__name__)
            raise FileFormatError(f"{spec}: cannot load the {what} ({first[:300]})") from None


def _no_crop_or_pad(processor: Any) -> Any:
    """Scores must cover every pixel: a processor's centre crop or padding would shift them."""
    for flag in ("do_center_crop", "do_pad"):
        if getattr(processor, flag, False):
            setattr(processor, flag, False)
    return processor


def load_hf_model(folder: str | os.PathLike, *, spec: str | None = None, kinds: Sequence[str] = ("semantic", "mask")) -> tuple[Any, Any, str, str]:
    """Load model and processor of a saved folder: ``(model, processor, kind, model_type)``.

    ``kind`` is ``"semantic"``, ``"mask"`` (mask classification) or ``"promptable"``; a folder
    of a kind not in ``kinds`` is an :class:`UnsupportedFormatError` that says which SPEC
    fits it.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.testing.hf_models import tiny_segformer
    >>> folder = tiny_segformer(Path(tempfile.mkdtemp()) / "segformer", {0: "wall", 1: "sky"})
    >>> model, processor, kind, model_type = load_hf_model(folder)
    >>> kind, model_type, model.training
    ('semantic', 'segformer', False)
    >>> load_hf_model(folder, spec="sam:DIR", kinds=("promptable",))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: sam:DIR: ...segformer holds a 'segformer' model, which is used as hf:DIR
    """
    spec = spec or f"hf:{folder}"
    transformers = require_transformers(spec)
    from transformers.models.auto.modeling_auto import MODEL_FOR_SEMANTIC_SEGMENTATION_MAPPING_NAMES

    path, model_type = read_model_type(folder, spec=spec.partition(":")[0])
    if model_type in MODEL_FOR_SEMANTIC_SEGMENTATION_MAPPING_NAMES:
        kind = "semantic"
    elif model_type in MASK_CLASSIFICATION_TYPES:
        kind = "mask"
    elif model_type in PROMPTABLE_TYPES:
        kind = "promptable"
    else:
        semantic = sorted(MODEL_FOR_SEMANTIC_SEGMENTATION_MAPPING_NAMES)
        raise UnsupportedFormatError(
            f"{spec}: model type {model_type!r} is not a segmentation model this toolkit runs; expected a semantic model "
            f"({', '.join(semantic)}), a mask-classification model ({', '.join(MASK_CLASSIFICATION_TYPES)}) for hf:DIR "
            f"or {' / '.join(PROMPTABLE_TYPES)} for sam:DIR")
    if kind not in kinds:
        fits = "sam:DIR" if kind == "promptable" else "hf:DIR"
        raise UnsupportedFormatError(f"{spec}: {path} holds a {model_type!r} model, which is used as {fits}")
    if kind == "semantic":
        model = _load(transformers.AutoModelForSemanticSegmentation, path, spec=spec, what=f"{model_type} model")
        processor = _no_crop_or_pad(_load(transformers.AutoImageProcessor, path, spec=spec, what="image processor"))
    elif kind == "mask":
        model = _load(transformers.AutoModelForUniversalSegmentation, path, spec=spec, what=f"{model_type} model")
        loader = transformers.AutoProcessor if model_type == "oneformer" else transformers.AutoImageProcessor
        processor = _load(loader, path, spec=spec, what="processor")
    else:
        model = _load(transformers.AutoModelForMaskGeneration, path, spec=spec, what=f"{model_type} model")
        processor = _load(transformers.AutoProcessor, path, spec=spec, what="processor")
    return model.eval(), processor, kind, model_type


def hf_scores_fn(model: Any, processor: Any, device: Any, *, offset: int) -> ScoresFn:
    """(B, h, w, 3) uint8 -> (B, C, h, w) float32 class probabilities of a semantic model, a zero
    background channel in front when ``offset`` is 1.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.testing.hf_models import tiny_segformer
    >>> seg = HFSemanticSegmenter(tiny_segformer(Path(tempfile.mkdtemp()) / "ade", {0: "wall", 1: "sky"}))
    >>> scores = hf_scores_fn(seg.model, seg.processor, "cpu", offset=seg.offset)
    >>> probs = scores(np.zeros((2, 6, 8, 3), np.uint8))
    >>> probs.shape, probs.dtype, float(probs[:, 0].max()), bool(np.allclose(probs.sum(axis=1), 1.0))
    ((2, 3, 6, 8), dtype('float32'), 0.0, True)
    """
    import torch
    import torch.nn.functional as F

    def scores(batch: np.ndarray) -> np.ndarray:
        h, w = batch.shape[1:3]
        inputs = processor(images=list(batch), return_tensors="pt")
        with torch.inference_mode():
            logits = model(pixel_values=inputs["pixel_values"].to(device)).logits.float()
            if logits.shape[-2:] != (h, w):
                logits = F.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
            out = logits.new_zeros((logits.shape[0], offset + logits.shape[1], h, w))
            probs = out[:, offset:]
            probs.copy_(logits)
            # softmax in place over the channels: 2.6x faster than Tensor.softmax(dim=1) for
            # 150 classes at 512 px on 2 cores (0.5 s vs 1.3 s for 4 tiles), same values to 1e-7
            probs.sub_(probs.amax(dim=1, keepdim=True)).exp_()
            probs.div_(probs.sum(dim=1, keepdim=True))
            return out.cpu().numpy()

    return scores


class HFSemanticSegmenter(BaseSegmenter):
    """A transformers semantic segmentation model from a local folder (see the module docstring).

    Parameters
    ----------
    folder : written by ``save_pretrained`` (model and image processor).
    class_map : renames the model's classes (same count, background included); to merge
        them into other classes use ``get_segmenter(..., remap_to=..., remap=...)``.
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    tiling : when and how large photos are tiled.
    batch_size : images or tiles per forward pass.
    return_scores : (C, H, W) float32 probabilities instead of labels + confidence.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.testing.hf_models import tiny_segformer
    >>> folder = tiny_segformer(Path(tempfile.mkdtemp()) / "segformer", {0: "wall", 1: "sky"})
    >>> seg = HFSemanticSegmenter(folder)
    >>> seg.class_map.names, seg.offset
    (('background', 'wall', 'sky'), 1)
    >>> out = seg.segment(np.zeros((6, 8, 3), np.uint8))
    >>> out.labels.shape, sorted(set(np.unique(out.labels)) - {1, 2})
    ((6, 8), [])
    """

    def __init__(self, folder: str | os.PathLike, *, class_map: ClassMap | None = None, device: str = "cpu",
                 tiling: Tiling = Tiling(), batch_size: int = 4, return_scores: bool = False) -> None:
        from crossdomain.segmenters._torch import torch_device

        self.name = f"hf:{folder}"
        model, self.processor, _, self.model_type = load_hf_model(folder, spec=self.name, kinds=("semantic",))
        self.class_map, self.offset = _own_class_map(model.config, class_map, spec=self.name)
        self._torch_device = torch_device(device)
        self.model = model.to(self._torch_device)
        self.device = device
        self.tiling = tiling
        self.batch_size = positive_int(batch_size, name="batch_size")
        self.return_scores = bool(return_scores)
        self._scores = hf_scores_fn(self.model, self.processor, self._torch_device, offset=self.offset)

    def tile_scores(self, tiles_rgb: np.ndarray) -> np.ndarray:
        """(B, h, w, 3) uint8 RGB tiles -> (B, C, h, w) float32 class probabilities (background 0)."""
        return self._scores(tiles_rgb)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return segment_tiled(image_rgb, self._scores, num_classes=len(self.class_map), tiling=self.tiling,
                             batch_size=self.batch_size, return_scores=self.return_scores)


class HFMaskSegmenter(BaseSegmenter):
    """A transformers mask-classification model (Mask2Former, MaskFormer, OneFormer) from a local
    folder: instance masks plus per-pixel labels (see the module docstring).

    Parameters
    ----------
    folder : written by ``save_pretrained`` (model and processor).
    class_map : renames the model's classes (same count, background included).
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    score_threshold : queries whose class probability is below this are dropped.
    mask_threshold : mask probability at which a pixel belongs to an instance.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.testing.hf_models import tiny_segformer
    >>> folder = tiny_segformer(Path(tempfile.mkdtemp()) / "segformer", {0: "wall", 1: "sky"})
    >>> HFMaskSegmenter(folder)  # a semantic model: hf_segmenter picks HFSemanticSegmenter for it
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: hf:...segformer: ...segformer holds a 'segformer' model, which is used as hf:DIR
    """

    def __init__(self, folder: str | os.PathLike, *, class_map: ClassMap | None = None, device: str = "cpu",
                 score_threshold: float = 0.5, mask_threshold: float = 0.5) -> None:
        from crossdomain.segmenters._torch import torch_device

        self.name = f"hf:{folder}"
        model, self.processor, _, self.model_type = load_hf_model(folder, spec=self.name, kinds=("mask",))
        self.class_map, self.offset = _own_class_map(model.config, class_map, spec=self.name)
        self._torch_device = torch_device(device)
        self.model = model.to(self._torch_device)
        self.device = device
        for value, label in ((score_threshold, "score_threshold"), (mask_threshold, "mask_threshold")):
            if not 0.0 <= float(value) <= 1.0:
                raise ValidationError(f"{label}: expected a value in [0, 1], got {value!r}")
        self.score_threshold = float(score_threshold)
        self.mask_threshold = float(mask_threshold)

    def _queries(self, image_rgb: np.ndarray) -> tuple[Any, Any, Any]:
        """Kept queries of one image: scores (N,), model class ids (N,), mask probabilities
        (N, 1, h, w) over the resized photo without the processor's padding."""
        import torch

        kwargs = {"task_inputs": ["panoptic"]} if self.model_type == "oneformer" else {}
        inputs = self.processor(images=[image_rgb], return_tensors="pt", **kwargs)
        inputs = {k: v.to(self._torch_device) if hasattr(v, "to") else v for k, v in inputs.items()}
        with torch.inference_mode():
            out = self.model(**inputs)
            probs = out.class_queries_logits[0].float().softmax(-1)          # (Q, K + 1), last = no object
            score, label = probs.max(-1)
            keep = (label < probs.shape[-1] - 1) & (score >= self.score_threshold)
            masks = out.masks_queries_logits[0][keep].float()                # (N, h', w') at 1/4 of the padded input
            pixel_values = inputs["pixel_values"]
            ph, pw = pixel_values.shape[-2:]
            masks = torch.nn.functional.interpolate(masks[:, None], size=(ph, pw), mode="bilinear", align_corners=False)
            pixel_mask = inputs.get("pixel_mask")
            if pixel_mask is not None:                                       # crop the padding away
                h = int(pixel_mask[0].any(dim=1).sum())
                w = int(pixel_mask[0].any(dim=0).sum())
                masks = masks[..., :h, :w]
            return score[keep], label[keep], masks.sigmoid()

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        from crossdomain.segmenters.maskrcnn import instances_to_segmentation

        scores, labels, probs = self._queries(image_rgb)
        return instances_to_segmentation(scores, labels + self.offset, probs, image_rgb.shape[:2],
                                         mask_threshold=self.mask_threshold)

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        images = [as_image(im, name=f"images_rgb[{i}]") for i, im in enumerate(images_rgb)]
        return [check_segmentation(self._segment(im), self.class_map, shape=im.shape[:2], source=self.name) for im in images]


def hf_segmenter(folder: str | os.PathLike, *, class_map: ClassMap | None = None, device: str = "cpu",
                 tiling: Tiling | None = None) -> BaseSegmenter:
    """The segmenter of a saved transformers folder: :class:`HFSemanticSegmenter` or
    :class:`HFMaskSegmenter` by the model type in its ``config.json``.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.testing.hf_models import tiny_segformer
    >>> seg = hf_segmenter(tiny_segformer(Path(tempfile.mkdtemp()) / "deck", {0: "background", 1: "deck"}))
    >>> type(seg).__name__, seg.class_map.names, seg.offset
    ('HFSemanticSegmenter', ('background', 'deck'), 0)
    """
    _, model_type = read_model_type(folder, spec="hf")
    if model_type in MASK_CLASSIFICATION_TYPES:
        return HFMaskSegmenter(folder, class_map=class_map, device=device)
    return HFSemanticSegmenter(folder, class_map=class_map, device=device, tiling=tiling or Tiling())
