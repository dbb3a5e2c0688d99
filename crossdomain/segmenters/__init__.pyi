"""Static names of ``crossdomain.segmenters`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .base import BaseSegmenter, Segmenter, check_segmentation
from .registry import get_segmenter, list_segmenters, register_segmenter, unregister_segmenter
from .tiling import Tiling, segment_tiled
from .classes import ClassRemap, RemappedSegmenter, load_class_map
from .callable import CallableSegmenter
from .masks import MaskFolderSegmenter
from .pixel_rf import PixelFeatures, PixelRFSegmenter, train_pixel_classifier
from .torchvision_models import SEMANTIC_MODELS, TorchvisionSegmenter
from .maskrcnn import INSTANCE_MODELS, MaskRCNNSegmenter
from .hf import HFMaskSegmenter, HFSemanticSegmenter
from .sam import Prompts, SAMConfig, SAMSegmenter
from .training import TrainConfig, TrainResult, finetune, finetune_samples

__all__ = [
    "BaseSegmenter",
    "CallableSegmenter",
    "ClassRemap",
    "HFMaskSegmenter",
    "HFSemanticSegmenter",
    "INSTANCE_MODELS",
    "MaskFolderSegmenter",
    "MaskRCNNSegmenter",
    "PixelFeatures",
    "PixelRFSegmenter",
    "Prompts",
    "RemappedSegmenter",
    "SAMConfig",
    "SAMSegmenter",
    "SEMANTIC_MODELS",
    "Segmenter",
    "Tiling",
    "TorchvisionSegmenter",
    "TrainConfig",
    "TrainResult",
    "check_segmentation",
    "finetune",
    "finetune_samples",
    "get_segmenter",
    "list_segmenters",
    "load_class_map",
    "register_segmenter",
    "segment_tiled",
    "train_pixel_classifier",
    "unregister_segmenter",
]
