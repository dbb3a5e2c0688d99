"""The Segmenter protocol and the checks every segmenter's output goes through.

A segmenter turns one (H, W, 3) uint8 RGB photo into a :class:`~crossdomain.core.Segmentation`
whose classes are those of its :class:`~crossdomain.core.ClassMap`. Any object with a
``class_map`` and a ``segment`` method is one; :class:`BaseSegmenter` adds the batch and file
forms and the output check, and the built-in segmenters derive from it.
"""

from __future__ import annotations

import os
import re
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import InstanceMask, Segmentation
from crossdomain.core.validation import describe

_DEVICE = re.compile(r"^(cpu|cuda(:\d+)?)$")


@runtime_checkable
class Segmenter(Protocol):
    """What the rest of the toolkit asks of a segmenter (``get_segmenter`` returns one).

    ``segment`` takes one (H, W, 3) uint8 RGB image and returns a Segmentation of the same
    (H, W) whose labels lie in -1..C-1 (or whose scores have C = ``len(class_map)`` channels);
    ``segment_batch`` does so for several images, ``segment_file`` for the photo at a path.
    ``device`` is where it runs ("cpu", "cuda", "cuda:N"). A user's object needs only
    ``class_map`` and ``segment``: ``python:`` SPECs wrap it into a full Segmenter.

    Examples
    --------
    >>> class Plain:
    ...     class_map = ClassMap(("background", "deck"))
    ...     device = "cpu"
    ...     def segment(self, image_rgb): ...
    ...     def segment_batch(self, images_rgb): ...
    ...     def segment_file(self, path): ...
    >>> isinstance(Plain(), Segmenter), isinstance(object(), Segmenter)
    (True, False)
    """

    class_map: ClassMap
    device: str

    def segment(self, image_rgb: np.ndarray) -> Segmentation: ...

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]: ...

    def segment_file(self, path: str | os.PathLike) -> Segmentation: ...


class BaseSegmenter:
    """Shared behaviour: input and output checks, batch and file forms.

    Subclasses set ``class_map`` (and ``device``) and implement ``_segment(image_rgb)``; the
    public :meth:`segment` validates the image, calls it and checks the result against the
    class map, so a segmenter can never hand out labels its class map does not name.

    Examples
    --------
    >>> class Bright(BaseSegmenter):
    ...     class_map = ClassMap(("background", "deck"))
    ...     def _segment(self, image_rgb):
    ...         return Segmentation(labels=(image_rgb[..., 0] > 127).astype(np.int64))
    >>> image = np.zeros((2, 3, 3), np.uint8)
    >>> image[0, 1] = 255
    >>> seg = Bright().segment(image)
    >>> seg.labels.tolist(), seg.labels.dtype
    ([[0, 1, 0], [0, 0, 0]], dtype('int32'))
    >>> len(Bright().segment_batch([image, image[:1]])), Bright()
    (2, Bright('segmenter', 2 classes, device='cpu'))
    """

    class_map: ClassMap
    device: str = "cpu"
    #: Name used in error messages (the SPEC string when built by ``get_segmenter``).
    name: str = "segmenter"

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:  # pragma: no cover - abstract
        raise NotImplementedError

    def segment(self, image_rgb: np.ndarray) -> Segmentation:
        """Segment one (H, W, 3) uint8 RGB image; the result has the image's (H, W)."""
        image = as_image(image_rgb)
        return check_segmentation(self._segment(image), self.class_map, shape=image.shape[:2], source=self.name)

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        """Segment several images (of any sizes); one Segmentation per image, in order."""
        return [self.segment(image) for image in images_rgb]

    def segment_file(self, path: str | os.PathLike) -> Segmentation:
        """Segment the photo at ``path`` (read as RGB by :func:`crossdomain.io.images.read_image`)."""
        from crossdomain.io.images import read_image

        return self.segment(read_image(path))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {len(self.class_map)} classes, device={self.device!r})"


def as_image(image_rgb: Any, *, name: str = "image_rgb") -> np.ndarray:
    """Return ``image_rgb`` as a C-contiguous (H, W, 3) uint8 array, or raise ValidationError.

    Examples
    --------
    >>> as_image(np.zeros((2, 3, 3), np.uint8)).shape
    (2, 3, 3)
    >>> as_image(np.zeros((2, 3), np.uint8))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: image_rgb: expected an (H, W, 3) uint8 RGB image, got shape (2, 3) uint8
    """
    a = np.asarray(image_rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValidationError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {describe(a)}")
    return np.ascontiguousarray(a)


def check_device(device: Any) -> str:
    """Return ``device`` if it is 'cpu', 'cuda' or 'cuda:N'; whether CUDA is present is checked
    by the torch segmenters when they build.

    Examples
    --------
    >>> check_device("cuda:1")
    'cuda:1'
    >>> check_device("gpu")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: device: expected 'cpu', 'cuda' or 'cuda:N', got 'gpu'
    """
    if not isinstance(device, str) or not _DEVICE.match(device):
        raise ValidationError(f"device: expected 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    return device


def cpu_only(device: Any, *, kind: str) -> str:
    """Check that a NumPy-only segmenter was asked for the CPU.

    Examples
    --------
    >>> cpu_only("cpu", kind="color")
    'cpu'
    >>> cpu_only("cuda", kind="color")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: device: the color segmenter runs on the CPU only, got 'cuda'
    """
    device = check_device(device)
    if device != "cpu":
        raise ValidationError(f"device: the {kind} segmenter runs on the CPU only, got {device!r}")
    return device


def check_segmentation(seg: Any, class_map: ClassMap, *, shape: tuple[int, int], source: str = "segmenter") -> Segmentation:
    """Check a segmenter's output against its class map and image size; normalise dtypes.

    Parameters
    ----------
    seg : what the segmenter returned.
    class_map : the segmenter's C classes.
    shape : (H, W) of the image it was given.
    source : name of the segmenter, for the message.

    Returns
    -------
    Segmentation with ``scores`` float32 (C, H, W) or ``labels`` int32 (H, W) in -1..C-1, and
    ``confidence`` float32 (H, W) in [0, 1] when given.

    Raises
    ------
    ValidationError
        Not a Segmentation, another size than the image, labels outside -1..C-1, a score
        channel count other than C, NaN scores, confidence outside [0, 1], or an instance
        mask of the wrong shape or class.

    Examples
    --------
    >>> cm = ClassMap(("background", "deck"))
    >>> check_segmentation(Segmentation(labels=np.array([[0, 1]])), cm, shape=(1, 2)).labels.dtype
    dtype('int32')
    >>> check_segmentation(Segmentation(labels=np.array([[0, 2]])), cm, shape=(1, 2), source="python:m:f")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: python:m:f: returned labels 0..2, outside its class map's -1..1 (2 classes: background, deck)
    """
    if not isinstance(seg, Segmentation):
        raise ValidationError(f"{source}: expected a Segmentation, got {type(seg).__name__}")
    shape = (int(shape[0]), int(shape[1]))
    if seg.shape != shape:
        raise ValidationError(f"{source}: returned a segmentation of (H, W) = {seg.shape}, expected the image's {shape}")
    n = len(class_map)
    names = ", ".join(class_map.names[:12]) + (", ..." if n > 12 else "")
    scores = labels = confidence = None
    if seg.scores is not None:
        scores = np.asarray(seg.scores)
        if not np.issubdtype(scores.dtype, np.floating):
            raise ValidationError(f"{source}: scores: expected floats, got {scores.dtype}")
        if scores.shape[0] != n:
            raise ValidationError(f"{source}: returned scores for {scores.shape[0]} classes, its class map has {n} ({names})")
        scores = scores.astype(np.float32, copy=False)
        if not np.isfinite(scores).all():
            raise ValidationError(f"{source}: scores contain NaN or inf")
    else:
        labels = np.asarray(seg.labels)
        if not np.issubdtype(labels.dtype, np.integer):
            raise ValidationError(f"{source}: labels: expected integers, got {labels.dtype}")
        lo, hi = int(labels.min()), int(labels.max())
        if lo < -1 or hi >= n:
            raise ValidationError(f"{source}: returned labels {lo}..{hi}, outside its class map's -1..{n - 1} ({n} classes: {names})")
        labels = labels.astype(np.int32, copy=False)
    if seg.confidence is not None:
        confidence = np.asarray(seg.confidence, dtype=np.float32)
        if not (np.isfinite(confidence).all() and confidence.min() >= 0 and confidence.max() <= 1):
            raise ValidationError(f"{source}: confidence: expected values in [0, 1]")
    instances = []
    for i, inst in enumerate(seg.instances):
        mask = np.asarray(inst.mask)
        if mask.shape != shape:
            raise ValidationError(f"{source}: instance {i}: mask shape {mask.shape}, expected {shape}")
        if not 0 <= int(inst.label) < n:
            raise ValidationError(f"{source}: instance {i}: label {inst.label} outside its class map's 0..{n - 1}")
        instances.append(InstanceMask(mask=mask.astype(bool, copy=False), label=int(inst.label), score=float(inst.score)))
    return Segmentation(scores=scores, labels=labels, confidence=confidence, instances=instances)
