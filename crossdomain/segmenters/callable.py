"""Any Python callable or object as a segmenter (the ``python:module:callable`` SPEC).

What the callable may return for one (H, W, 3) uint8 RGB image:

- (H, W) integer labels in -1..C-1;
- (C, H, W) float class scores;
- a tuple (labels (H, W) int, confidence (H, W) float in [0, 1]);
- a :class:`~crossdomain.core.Segmentation`.

Every result is checked against the class map, so a callable that returns a label its class
map does not have fails loudly, naming the segmenter.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import describe
from crossdomain.segmenters.base import BaseSegmenter, Segmenter, check_segmentation


def as_segmentation(result: Any, *, source: str = "callable") -> Segmentation:
    """Turn what a callable returned into a Segmentation (see the module docstring).

    Examples
    --------
    >>> as_segmentation(np.array([[0, 1]])).labels.tolist()
    [[0, 1]]
    >>> as_segmentation(np.ones((2, 1, 2), np.float32)).scores.shape
    (2, 1, 2)
    """
    if isinstance(result, Segmentation):
        return result
    if isinstance(result, tuple) and len(result) == 2:
        labels, confidence = (np.asarray(r) for r in result)
        if labels.ndim == 2 and np.issubdtype(labels.dtype, np.integer):
            return Segmentation(labels=labels, confidence=confidence)
    elif isinstance(result, np.ndarray):
        if result.ndim == 2 and np.issubdtype(result.dtype, np.integer):
            return Segmentation(labels=result)
        if result.ndim == 3 and np.issubdtype(result.dtype, np.floating):
            return Segmentation(scores=result)
    got = describe(result) if isinstance(result, np.ndarray) else type(result).__name__
    raise ValidationError(
        f"{source}: expected (H, W) integer labels, (C, H, W) float scores, (labels, confidence) "
        f"or a Segmentation, got {got}")


class CallableSegmenter(BaseSegmenter):
    """Wrap ``fn(image_rgb) -> labels | scores | (labels, confidence) | Segmentation``.

    Parameters
    ----------
    fn : called with one (H, W, 3) uint8 RGB image.
    class_map : the C classes the callable's labels or score channels stand for.
    name : shown in error messages.

    Examples
    --------
    >>> seg = CallableSegmenter(lambda im: (im[..., 0] > 127).astype(np.int32),
    ...                         class_map=ClassMap(("background", "bright")))
    >>> seg.segment(np.array([[[0, 0, 0], [255, 0, 0]]], np.uint8)).labels.tolist()
    [[0, 1]]
    """

    def __init__(self, fn: Callable[[np.ndarray], Any], *, class_map: ClassMap, name: str | None = None) -> None:
        if not callable(fn):
            raise ValidationError(f"fn: expected a callable, got {type(fn).__name__}")
        if not isinstance(class_map, ClassMap):
            raise ValidationError(f"class_map: expected a ClassMap, got {type(class_map).__name__}")
        self.fn = fn
        self.class_map = class_map
        self.name = name or getattr(fn, "__qualname__", type(fn).__name__)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return as_segmentation(self.fn(image_rgb), source=self.name)


class CheckedSegmenter(BaseSegmenter):
    """A user's Segmenter object whose every output is checked against its class map.

    Its own ``segment_batch`` and ``segment_file`` are used when it has them.

    Examples
    --------
    >>> class Mine:
    ...     class_map = ClassMap(("background", "deck"))
    ...     def segment(self, image_rgb):
    ...         return np.full(image_rgb.shape[:2], 2)
    >>> CheckedSegmenter(Mine(), name="python:m:Mine").segment(np.zeros((1, 2, 3), np.uint8))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: python:m:Mine: returned labels 2..2, outside its class map's -1..1 (2 classes: background, deck)
    """

    def __init__(self, inner: Segmenter, *, name: str | None = None) -> None:
        if not isinstance(getattr(inner, "class_map", None), ClassMap) or not callable(getattr(inner, "segment", None)):
            raise ValidationError(f"{name or 'segmenter'}: expected an object with a ClassMap 'class_map' and a 'segment' method, got {type(inner).__name__}")
        self.inner = inner
        self.class_map = inner.class_map
        self.device = getattr(inner, "device", "cpu")
        self.name = name or type(inner).__name__

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return as_segmentation(self.inner.segment(image_rgb), source=self.name)

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        if not callable(getattr(self.inner, "segment_batch", None)):
            return super().segment_batch(images_rgb)
        out = list(self.inner.segment_batch(images_rgb))
        if len(out) != len(images_rgb):
            raise ValidationError(f"{self.name}: segment_batch returned {len(out)} results for {len(images_rgb)} images")
        return [check_segmentation(as_segmentation(s, source=self.name), self.class_map, shape=np.shape(im)[:2], source=self.name)
                for s, im in zip(out, images_rgb)]

    def segment_file(self, path: str | os.PathLike) -> Segmentation:
        if not callable(getattr(self.inner, "segment_file", None)):
            return super().segment_file(path)
        seg = as_segmentation(self.inner.segment_file(path), source=self.name)
        return check_segmentation(seg, self.class_map, shape=seg.shape, source=self.name)


def import_object(target: str) -> Any:
    """Import ``module:attr`` (``attr`` may be dotted; ``module`` may be a ``.py`` file path).

    Examples
    --------
    >>> import_object("os.path:join") is os.path.join
    True
    """
    module_name, sep, attr = target.rpartition(":")
    if not sep or not module_name or not attr:
        raise ValidationError(f"python: expected 'module:callable' (or 'path/file.py:callable'), got {target!r}")
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such Python file")
        mod_id = f"crossdomain_user_{abs(hash(str(path.resolve())))}"
        spec = importlib.util.spec_from_file_location(mod_id, path)
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        sys.modules[mod_id] = module
        spec.loader.exec_module(module)  # type: ignore[union-attr]
    else:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValidationError(f"python: cannot import module {module_name!r} ({exc})") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValidationError(f"python: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _required_positional(fn: Callable) -> int:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return 1
    return sum(p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params)


def segmenter_from_object(obj: Any, *, class_map: ClassMap | None = None, name: str = "python") -> BaseSegmenter:
    """Make a segmenter of what ``python:module:callable`` names.

    - an object with ``class_map`` and ``segment``: used as is (outputs checked);
    - a callable with no required argument (a class or factory): called once, and what it
      returns must be such an object;
    - a callable of one image: wrapped by :class:`CallableSegmenter`, with ``class_map`` or, when
      that is not given, the callable's own ``class_map`` attribute.

    Examples
    --------
    >>> def dark(image_rgb):
    ...     return (image_rgb.sum(axis=2) < 30).astype(np.int32)
    >>> seg = segmenter_from_object(dark, class_map=ClassMap(("background", "dark")), name="python:m:dark")
    >>> type(seg).__name__, seg.segment(np.array([[[0, 0, 0], [90, 90, 90]]], np.uint8)).labels.tolist()
    ('CallableSegmenter', [[1, 0]])
    >>> segmenter_from_object(dark)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: python: a per-image callable needs a class map: give class_map=..., or set a ClassMap attribute 'class_map' on the callable
    """
    if inspect.isclass(obj):
        if _required_positional(obj) > 0:
            raise ValidationError(f"{name}: class {obj.__name__} must be constructible with no arguments")
        obj = obj()
    if not (callable(getattr(obj, "segment", None)) and hasattr(obj, "class_map")):
        if not callable(obj):
            raise ValidationError(f"{name}: expected a callable or a segmenter object, got {type(obj).__name__}")
        if _required_positional(obj) > 0:
            cm = class_map if class_map is not None else getattr(obj, "class_map", None)
            if not isinstance(cm, ClassMap):
                raise ValidationError(f"{name}: a per-image callable needs a class map: give class_map=..., or set a ClassMap attribute 'class_map' on the callable")
            return CallableSegmenter(obj, class_map=cm, name=name)
        obj = obj()
        if not (callable(getattr(obj, "segment", None)) and hasattr(obj, "class_map")):
            raise ValidationError(f"{name}: a callable with no arguments must return a segmenter (an object with class_map and segment), got {type(obj).__name__}")
    seg = CheckedSegmenter(obj, name=name)
    if class_map is not None and class_map.names != seg.class_map.names:
        raise ValidationError(f"class_map: {list(class_map.names)} differs from the segmenter's own {list(seg.class_map.names)}; use remap_to to change classes")
    return seg
