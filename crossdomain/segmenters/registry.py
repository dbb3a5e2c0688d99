"""Segmenters by SPEC string: ``KIND:ARGUMENT``.

=====================================  =====================================================
SPEC                                   segmenter
=====================================  =====================================================
``masks:DIR``                          a mask per photo in DIR, same file stem, value = class id
``torchvision:NAME:WEIGHTS_FILE``      torchvision model NAME with a local state dict
``torchvision:NAME:pretrained``        ... with torchvision's weights (downloads on this request)
``torchvision:NAME:random``            ... untrained (smoke tests)
``pixel-rf:MODEL_FILE``                a pixel random forest saved by ``PixelRFSegmenter.save``
``hf:DIR``                             a transformers model saved with ``save_pretrained``
                                       (SegFormer, UperNet, DPT, Mask2Former, OneFormer, ...)
``sam:DIR``                            SAM / SAM 2 saved with ``save_pretrained``, prompted by
                                       labelled seeds (needs ``class_map``)
``python:module:callable``             a Python callable or segmenter object (``module`` may be
                                       a ``path/file.py``)
=====================================  =====================================================

NAME is one of the semantic models (``deeplabv3_resnet50``, ``deeplabv3_resnet101``,
``deeplabv3_mobilenet_v3_large``, ``fcn_resnet50``, ``fcn_resnet101``,
``lraspp_mobilenet_v3_large``) or Mask R-CNN (``maskrcnn_resnet50_fpn``,
``maskrcnn_resnet50_fpn_v2``). More kinds can be added with :func:`register_segmenter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.segmenters.base import Segmenter, check_device
from crossdomain.segmenters.tiling import Tiling

#: builder(argument, *, device, class_map, tiling) -> Segmenter
Builder = Callable[..., Segmenter]


@dataclass(frozen=True)
class _Entry:
    builder: Builder
    help: str


_REGISTRY: dict[str, _Entry] = {}


def register_segmenter(kind: str, *, help: str) -> Callable[[Builder], Builder]:
    """Register ``builder(argument, *, device, class_map, tiling)`` for SPECs ``kind:argument``.

    ``class_map`` and ``tiling`` may be None (the builder's defaults apply).

    Examples
    --------
    >>> @register_segmenter("doc-constant", help="every pixel is background")
    ... def _build(arg, *, device, class_map, tiling):
    ...     from crossdomain.segmenters.callable import CallableSegmenter
    ...     return CallableSegmenter(lambda im: np.zeros(im.shape[:2], np.int32), class_map=ClassMap(("background",)))
    >>> import numpy as np
    >>> get_segmenter("doc-constant:x").segment(np.zeros((1, 2, 3), np.uint8)).labels.tolist()
    [[0, 0]]
    >>> unregister_segmenter("doc-constant")
    """
    if not kind or ":" in kind:
        raise ValidationError(f"kind: expected a non-empty name without ':', got {kind!r}")

    def wrap(builder: Builder) -> Builder:
        _REGISTRY[kind] = _Entry(builder, help)
        return builder

    return wrap


def unregister_segmenter(kind: str) -> None:
    """Remove a registered kind (a no-op when it is not registered).

    Examples
    --------
    >>> _ = register_segmenter("doc-gone", help="registered, then removed")(lambda arg, **kw: None)
    >>> "doc-gone" in list_segmenters()
    True
    >>> unregister_segmenter("doc-gone"); unregister_segmenter("doc-gone")
    >>> "doc-gone" in list_segmenters()
    False
    """
    _REGISTRY.pop(kind, None)


def list_segmenters() -> dict[str, str]:
    """Registered SPEC kinds and their one-line help, sorted by kind.

    Examples
    --------
    >>> sorted(list_segmenters())
    ['hf', 'masks', 'pixel-rf', 'python', 'sam', 'torchvision']
    """
    return {k: _REGISTRY[k].help for k in sorted(_REGISTRY)}


def get_segmenter(spec: str, *, device: str = "cpu", class_map: ClassMap | None = None,
                  remap_to: ClassMap | None = None, remap: Mapping[str, str] | None = None,
                  tiling: Tiling | None = None) -> Segmenter:
    """Build the segmenter a SPEC string names (see the module docstring for the SPECs).

    Parameters
    ----------
    spec : ``KIND:ARGUMENT``.
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"`` for the torch segmenters; ``masks`` and
        ``pixel-rf`` run on the CPU and refuse anything else; a ``python`` callable runs where
        its own code puts it (``device`` is not passed to it).
    class_map : the segmenter's own classes where the SPEC cannot tell them (a mask folder
        without a classes file, a per-image callable, a weights file without its
        ``.classes.json``); where it can, a given class map must have as many classes and
        renames them.
    remap_to : the user's classes; the segmenter's are mapped onto them by ``remap`` (source
        name -> target name), classes of the same name map onto each other, the rest becomes
        background (see :class:`~crossdomain.segmenters.classes.ClassRemap`).
    remap : see ``remap_to``.
    tiling : tiling rule for the segmenters that tile (torchvision and hf semantic, pixel-rf).

    Raises
    ------
    ValidationError
        A malformed SPEC or unknown kind (the message lists the registered kinds), or a bad
        argument of the kind.
    FileNotFoundError
        A file or folder the SPEC names does not exist.

    Examples
    --------
    >>> get_segmenter("segformer:b0")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: segmenter spec 'segformer:b0': unknown kind 'segformer'; expected KIND:ARGUMENT with KIND one of ...
    """
    if not isinstance(spec, str):
        raise ValidationError(f"segmenter spec: expected a string KIND:ARGUMENT, got {type(spec).__name__}")
    kind, sep, arg = spec.partition(":")
    kinds = ", ".join(sorted(_REGISTRY))
    if not sep or not arg:
        raise ValidationError(f"segmenter spec {spec!r}: expected KIND:ARGUMENT with KIND one of {kinds}")
    if kind not in _REGISTRY:
        raise ValidationError(f"segmenter spec {spec!r}: unknown kind {kind!r}; expected KIND:ARGUMENT with KIND one of {kinds}")
    if remap is not None and remap_to is None:
        raise ValidationError("remap: give remap_to, the class map the names map onto")
    segmenter = _REGISTRY[kind].builder(arg, device=check_device(device), class_map=class_map, tiling=tiling)
    if hasattr(segmenter, "name"):
        try:
            segmenter.name = spec
        except AttributeError:
            pass
    if remap_to is not None:
        from crossdomain.segmenters.classes import ClassRemap, RemappedSegmenter

        segmenter = RemappedSegmenter(segmenter, ClassRemap.by_name(segmenter.class_map, remap_to, remap))
    return segmenter


@register_segmenter("masks", help="masks:DIR - a mask PNG per photo in DIR (same file stem), pixel value = class id")
def _masks(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters.base import cpu_only
    from crossdomain.segmenters.masks import MaskFolderSegmenter

    cpu_only(device, kind="masks")
    return MaskFolderSegmenter(arg, class_map=class_map)


@register_segmenter("torchvision", help="torchvision:NAME:WEIGHTS_FILE|pretrained|random - DeepLabV3, FCN, LR-ASPP or Mask R-CNN")
def _torchvision(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters._torch import require_torch
    from crossdomain.segmenters.maskrcnn import INSTANCE_MODELS, MaskRCNNSegmenter
    from crossdomain.segmenters.torchvision_models import PRETRAINED, SEMANTIC_MODELS, TorchvisionSegmenter

    name, _, weights_arg = arg.partition(":")
    require_torch(f"segmenter spec torchvision:{arg}")
    if name not in SEMANTIC_MODELS + INSTANCE_MODELS:
        raise ValidationError(f"torchvision:{arg}: unknown model {name!r}; expected one of {list(SEMANTIC_MODELS + INSTANCE_MODELS)}")
    if not weights_arg:
        raise ValidationError(
            f"torchvision:{name}: say which weights: torchvision:{name}:PATH (a local state dict), "
            f"torchvision:{name}:{PRETRAINED} (torchvision's, downloaded once) or torchvision:{name}:random "
            "(untrained, for smoke tests)")
    weights = None if weights_arg == "random" else weights_arg
    num_classes = None
    if weights is None and class_map is None:  # as many classes as the pretrained weights have
        num_classes = 91 if name in INSTANCE_MODELS else 21
    if name in INSTANCE_MODELS:
        return MaskRCNNSegmenter(name, weights=weights, class_map=class_map, num_classes=num_classes, device=device)
    return TorchvisionSegmenter(name, weights=weights, class_map=class_map, num_classes=num_classes, device=device,
                                tiling=tiling or Tiling())


@register_segmenter("pixel-rf", help="pixel-rf:MODEL_FILE - a pixel random forest saved by PixelRFSegmenter.save")
def _pixel_rf(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters.pixel_rf import PixelRFSegmenter

    kwargs = {"tiling": tiling} if tiling is not None else {}
    seg = PixelRFSegmenter.load(arg, device=device, **kwargs)
    if class_map is not None:
        if len(class_map) != len(seg.class_map):
            raise ValidationError(f"class_map: {arg} has {len(seg.class_map)} classes {list(seg.class_map.names)}, got {len(class_map)}; use remap_to to change classes")
        seg.class_map = class_map
    return seg


@register_segmenter("python", help="python:module:callable - a function of one RGB image, or a segmenter object or factory")
def _python(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters.callable import import_object, segmenter_from_object

    return segmenter_from_object(import_object(arg), class_map=class_map, name=f"python:{arg}")


@register_segmenter("hf", help="hf:DIR - a transformers model saved with save_pretrained (SegFormer, UperNet, DPT, Mask2Former, OneFormer, ...)")
def _hf(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters.hf import hf_segmenter

    return hf_segmenter(arg, class_map=class_map, device=device, tiling=tiling)


@register_segmenter("sam", help="sam:DIR - SAM / SAM 2 saved with save_pretrained, prompted by labelled seeds (needs the classes)")
def _sam(arg: str, *, device: str, class_map: ClassMap | None, tiling: Tiling | None) -> Segmenter:
    from crossdomain.segmenters.sam import SAMSegmenter

    if class_map is None:
        raise ValidationError(f"class_map: sam:{arg}: SAM has no classes of its own; give the classes its seeds' labels "
                              "stand for (CLI: --classes)")
    return SAMSegmenter(arg, class_map=class_map, device=device)
