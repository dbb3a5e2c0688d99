"""2D segmenters: a protocol, a registry of SPEC strings, and the implementations.

``get_segmenter("masks:DIR" | "torchvision:NAME:WEIGHTS" | "hf:DIR" | "sam:DIR" | "pixel-rf:FILE" | "python:mod:fn")``
returns an object with ``class_map``, ``segment(image_rgb)``, ``segment_batch(images)`` and
``segment_file(path)``. Names are loaded lazily: importing this package loads neither torch nor
scikit-learn.

>>> from crossdomain.segmenters import list_segmenters
>>> "torchvision" in list_segmenters()
True
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports
_EXPORTS = {
    "Segmenter": "crossdomain.segmenters.base",
    "BaseSegmenter": "crossdomain.segmenters.base",
    "check_segmentation": "crossdomain.segmenters.base",
    "get_segmenter": "crossdomain.segmenters.registry",
    "list_segmenters": "crossdomain.segmenters.registry",
    "register_segmenter": "crossdomain.segmenters.registry",
    "unregister_segmenter": "crossdomain.segmenters.registry",
    "Tiling": "crossdomain.segmenters.tiling",
    "segment_tiled": "crossdomain.segmenters.tiling",
    "ClassRemap": "crossdomain.segmenters.classes",
    "RemappedSegmenter": "crossdomain.segmenters.classes",
    "load_class_map": "crossdomain.segmenters.classes",
    "CallableSegmenter": "crossdomain.segmenters.callable",
    "MaskFolderSegmenter": "crossdomain.segmenters.masks",
    "PixelFeatures": "crossdomain.segmenters.pixel_rf",
    "PixelRFSegmenter": "crossdomain.segmenters.pixel_rf",
    "train_pixel_classifier": "crossdomain.segmenters.pixel_rf",
    "TorchvisionSegmenter": "crossdomain.segmenters.torchvision_models",
    "SEMANTIC_MODELS": "crossdomain.segmenters.torchvision_models",
    "MaskRCNNSegmenter": "crossdomain.segmenters.maskrcnn",
    "INSTANCE_MODELS": "crossdomain.segmenters.maskrcnn",
    "HFSemanticSegmenter": "crossdomain.segmenters.hf",
    "HFMaskSegmenter": "crossdomain.segmenters.hf",
    "SAMSegmenter": "crossdomain.segmenters.sam",
    "SAMConfig": "crossdomain.segmenters.sam",
    "Prompts": "crossdomain.segmenters.sam",
    "TrainConfig": "crossdomain.segmenters.training",
    "TrainResult": "crossdomain.segmenters.training",
    "finetune": "crossdomain.segmenters.training",
    "finetune_samples": "crossdomain.segmenters.training",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
