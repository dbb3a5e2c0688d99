"""Class maps of segmenters: reading them, naming torchvision's, and remapping to the user's.

A pretrained model knows the classes it was trained on (PASCAL VOC's 21 for torchvision's
semantic models, COCO's 91 for Mask R-CNN); a survey needs its own ("deck", "railing", ...).
:class:`ClassRemap` sends each source class to a target class and everything it does not name
to background (0); ``-1`` (no decision) stays ``-1``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from crossdomain.core.classmap import BACKGROUND, ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.segmentation import InstanceMask, Segmentation
from crossdomain.segmenters.base import BaseSegmenter, Segmenter


def class_map_from_categories(categories: Sequence[str]) -> ClassMap:
    """ClassMap of a torchvision ``weights.meta["categories"]`` list.

    ``"__background__"`` becomes ``"background"``, and the repeated ``"N/A"`` placeholders of
    COCO's 91 ids become ``"unused_<id>"`` so that names stay unique.

    Examples
    --------
    >>> class_map_from_categories(["__background__", "person", "N/A", "N/A"]).names
    ('background', 'person', 'unused_2', 'unused_3')
    """
    names = []
    for i, name in enumerate(categories):
        if name == "__background__":
            name = "background"
        elif name == "N/A":
            name = f"unused_{i}"
        names.append(str(name))
    return ClassMap(tuple(names))


def generic_class_map(num_classes: int) -> ClassMap:
    """``background, class_1, ..., class_{C-1}`` for models whose class names are unknown.

    Examples
    --------
    >>> generic_class_map(3).names
    ('background', 'class_1', 'class_2')
    """
    return ClassMap(("background",) + tuple(f"class_{i}" for i in range(1, int(num_classes))))


def load_class_map(path: str | os.PathLike) -> ClassMap:
    """Read a class map: ``.txt`` with one class name per line (background first; blank lines
    and ``#`` comments skipped), or ``.json`` holding ``ClassMap.to_dict()`` or a list of names.

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        Unreadable JSON, no names, duplicate names.
    UnsupportedFormatError
        Another extension.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "classes.txt"
    >>> _ = p.write_text("background\\n# a comment\\ndeck\\nrailing\\n")
    >>> load_class_map(p).names
    ('background', 'deck', 'railing')
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such class map file")
    suffix = p.suffix.lower()
    try:
        if suffix == ".txt":
            names = [s.strip() for s in p.read_text(encoding="utf-8").splitlines()]
            return ClassMap(tuple(s for s in names if s and not s.startswith("#")))
        if suffix == ".json":
            data = json.loads(p.read_text(encoding="utf-8"))
            if isinstance(data, list):
                return ClassMap(tuple(data))
            return ClassMap.from_dict(data)
    except (json.JSONDecodeError, UnicodeDecodeError, ValidationError, TypeError) as exc:
        raise FileFormatError(f"{p}: not a class map ({exc})") from None
    raise UnsupportedFormatError(f"{p}: class map extension {p.suffix!r} not supported; expected .txt or .json")


@dataclass(frozen=True, eq=False)
class ClassRemap:
    """A source class map sent onto a target class map.

    ``lut[i]`` is the target label of source label i. Build one with :meth:`by_name`.

    Examples
    --------
    >>> voc = ClassMap(("background", "person", "car", "bus"))
    >>> mine = ClassMap(("background", "worker", "vehicle"))
    >>> remap = ClassRemap.by_name(voc, mine, {"person": "worker", "car": "vehicle", "bus": "vehicle"})
    >>> remap.lut.tolist()
    [0, 1, 2, 2]
    >>> remap.labels(np.array([-1, 0, 1, 2, 3])).tolist()
    [-1, 0, 1, 2, 2]
    """

    source: ClassMap
    target: ClassMap
    lut: np.ndarray

    @classmethod
    def by_name(cls, source: ClassMap, target: ClassMap, mapping: Mapping[str, str] | None = None) -> "ClassRemap":
        """Map source classes by ``mapping`` (source name -> target name); a source class not in
        ``mapping`` goes to the target class of the same name if there is one, else background.

        Raises
        ------
        ValidationError
            A name in ``mapping`` that the source or target class map does not have.
        """
        mapping = dict(mapping or {})
        for src, dst in mapping.items():
            if src not in source.names:
                raise ValidationError(f"remap: source class {src!r} is not one of the segmenter's classes {list(source.names)}")
            if dst not in target.names:
                raise ValidationError(f"remap: target class {dst!r} is not one of {list(target.names)}")
        lut = np.full(len(source), BACKGROUND, dtype=np.int32)
        for i, name in enumerate(source.names):
            dst = mapping.get(name, name)
            if dst in target.names:
                lut[i] = target.names.index(dst)
        lut.setflags(write=False)
        return cls(source, target, lut)

    def labels(self, labels: np.ndarray) -> np.ndarray:
        """Source labels (any shape, -1..C_src-1) -> target labels (int32), -1 kept."""
        labels = np.asarray(labels)
        table = np.concatenate([[-1], self.lut]).astype(np.int32)
        return table[labels + 1]

    def scores(self, scores: np.ndarray) -> np.ndarray:
        """(C_src, H, W) scores -> (C_tgt, H, W) float32: a target class scores the sum of its
        source classes' scores (probabilities stay probabilities)."""
        scores = np.asarray(scores)
        onehot = np.zeros((len(self.target), len(self.source)), dtype=np.float32)
        onehot[self.lut, np.arange(len(self.source))] = 1.0
        C, H, W = scores.shape
        return (onehot @ scores.reshape(C, H * W).astype(np.float32, copy=False)).reshape(len(self.target), H, W)

    def scores_fn(self, scores_fn):
        """A tile scorer ((B, h, w, 3) uint8 -> (B, C_src, h, w) probabilities) whose classes are
        summed into the target classes: (B, C_tgt, h, w) float32, at most 1 (float rounding of
        a sum of probabilities is clipped).

        Examples
        --------
        >>> src = ClassMap(("background", "wall", "building", "tree"))
        >>> remap = ClassRemap.by_name(src, ClassMap(("background", "abutment", "tree")),
        ...                            {"wall": "abutment", "building": "abutment"})
        >>> fn = remap.scores_fn(lambda b: np.array([0.0, 0.3, 0.3, 0.4], np.float32).reshape(1, 4, 1, 1))
        >>> [round(float(v), 6) for v in fn(np.zeros((1, 1, 1, 3), np.uint8)).ravel()]
        [0.0, 0.6, 0.4]
        """
        onehot = np.zeros((len(self.target), len(self.source)), dtype=np.float32)
        onehot[self.lut, np.arange(len(self.source))] = 1.0

        def merged(tiles_rgb: np.ndarray) -> np.ndarray:
            scores = np.asarray(scores_fn(tiles_rgb), dtype=np.float32)
            out = np.moveaxis(np.tensordot(onehot, scores, axes=([1], [1])), 0, 1)
            return np.minimum(out, np.float32(1.0), out=np.ascontiguousarray(out))
        return merged

    def segmentation(self, seg: Segmentation) -> Segmentation:
        """Remap a Segmentation; instances that land on background are dropped."""
        instances = [InstanceMask(mask=m.mask, label=int(self.lut[m.label]), score=m.score)
                     for m in seg.instances if self.lut[m.label] != BACKGROUND]
        if seg.scores is not None:
            return Segmentation(scores=self.scores(seg.scores), confidence=seg.confidence, instances=instances)
        return Segmentation(labels=self.labels(seg.labels), confidence=seg.confidence, instances=instances)


class RemappedSegmenter(BaseSegmenter):
    """A segmenter whose output is sent through a :class:`ClassRemap`.

    A segmenter that scores classes (``tile_scores``: torchvision and hf semantic models,
    pixel-rf) has its scores summed into the target classes *before* the argmax, so merging
    ``wall`` (0.3) and ``building`` (0.3) into ``abutment`` beats ``tree`` (0.4): abutment,
    confidence 0.6. Other segmenters' labels (and instances) are remapped.

    Examples
    --------
    >>> from crossdomain.segmenters.callable import CallableSegmenter
    >>> src = CallableSegmenter(lambda im: im[..., 0].astype(np.int32) % 3,
    ...                         class_map=ClassMap(("background", "person", "car")))
    >>> seg = RemappedSegmenter(src, ClassRemap.by_name(src.class_map, ClassMap(("background", "car"))))
    >>> seg.segment(np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0]]], np.uint8)).labels.tolist()
    [[0, 0, 1]]
    """

    def __init__(self, inner: Segmenter, remap: ClassRemap) -> None:
        if tuple(inner.class_map.names) != tuple(remap.source.names):
            raise ValidationError(f"remap: its source classes {list(remap.source.names)} are not the segmenter's {list(inner.class_map.names)}")
        self.inner = inner
        self.remap = remap
        self.class_map = remap.target
        self.device = getattr(inner, "device", "cpu")
        self.name = getattr(inner, "name", type(inner).__name__)

    def _scores_first(self) -> bool:
        """Whether the inner segmenter's class scores are merged before its argmax."""
        return callable(getattr(self.inner, "tile_scores", None)) and not getattr(self.inner, "return_scores", False)

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        if self._scores_first():
            from crossdomain.segmenters.tiling import segment_tiled

            return segment_tiled(image_rgb, self.remap.scores_fn(self.inner.tile_scores), num_classes=len(self.class_map),
                                 tiling=self.inner.tiling, batch_size=getattr(self.inner, "batch_size", 1))
        return self.remap.segmentation(self.inner.segment(image_rgb))

    def segment_batch(self, images_rgb: Sequence[np.ndarray]) -> list[Segmentation]:
        if self._scores_first() or not hasattr(self.inner, "segment_batch"):
            return super().segment_batch(images_rgb)
        return [self.remap.segmentation(s) for s in self.inner.segment_batch(images_rgb)]

    def segment_file(self, path: str | os.PathLike) -> Segmentation:
        if self._scores_first() or not hasattr(self.inner, "segment_file"):
            return super().segment_file(path)
        return self.remap.segmentation(self.inner.segment_file(path))
