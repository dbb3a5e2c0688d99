"""Precomputed label masks from a folder (the ``masks:DIR`` SPEC).

One mask per photo, found by the photo's path relative to the images folder
(``cam0/000001.jpg`` is labelled by ``DIR/cam0/000001.png``), else by its file stem when that is
unambiguous: ``IMG_0042.JPG`` is labelled by ``DIR/IMG_0042.png`` (or ``.tif``, ``.tiff``,
``.pgm``); two photos whose stem finds the same mask (``cam0/000001.jpg``, ``cam1/000001.jpg``
and a flat ``DIR/000001.png``) are an error. A mask is a single-channel image whose pixel value is the
class id; 255 (8 bit) or 65535 (16 bit) means unlabelled (-1), see
:func:`crossdomain.io.images.read_mask`. The class map comes from the ``class_map`` argument,
else from ``DIR/classes.json`` or ``DIR/classes.txt`` (see
:func:`crossdomain.segmenters.classes.load_class_map`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.io.images import MASK_EXTENSIONS, read_mask
from crossdomain.segmenters.base import BaseSegmenter, check_segmentation
from crossdomain.segmenters.classes import load_class_map

CLASS_MAP_FILES = ("classes.json", "classes.txt")


class _MaskIndex(NamedTuple):
    by_path: dict[str, list[Path]]  # relative path without suffix ("cam0/000001") -> masks
    by_stem: dict[str, list[Path]]  # file stem -> masks at any depth


def _index(folder: Path) -> _MaskIndex:
    """Masks under ``folder`` (any depth) by relative path without suffix and by stem."""
    by_path: dict[str, list[Path]] = {}
    by_stem: dict[str, list[Path]] = {}
    for p in sorted(folder.rglob("*")):
        if p.suffix.lower() in MASK_EXTENSIONS and p.is_file():
            by_path.setdefault(p.relative_to(folder).with_suffix("").as_posix(), []).append(p)
            by_stem.setdefault(p.stem, []).append(p)
    return _MaskIndex(by_path, by_stem)


def _match(index: _MaskIndex, image_path: str | os.PathLike) -> list[Path]:
    """The masks of ``image_path``: the longest trailing part of its path that names a mask
    (``images/cam0/1.jpg`` -> ``cam0/1``), else every mask of its stem, at any depth."""
    parts = Path(image_path).with_suffix("").parts
    for k in range(len(parts), 1, -1):
        found = index.by_path.get("/".join(parts[-k:]))
        if found:
            return found
    return index.by_stem.get(parts[-1], []) if parts else []


class MaskFolderSegmenter(BaseSegmenter):
    """Look up the mask of a photo by its file stem.

    Parameters
    ----------
    folder : folder of masks.
    class_map : the classes the mask values stand for; read from the folder when omitted.
    ignore_value : mask value read as -1 (default: 255 in 8-bit, 65535 in 16-bit masks).

    Notes
    -----
    Use :meth:`segment_file` (the photo's path: only its stem and, when it exists, its size
    are used); :meth:`segment` on a bare array cannot know which mask belongs to it.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.images import write_mask
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_mask(d / "IMG_1.png", np.array([[0, 1], [1, -1]]))
    >>> seg = MaskFolderSegmenter(d, class_map=ClassMap(("background", "deck")))
    >>> seg.segment_file("photos/IMG_1.JPG").labels.tolist()
    [[0, 1], [1, -1]]
    """

    def __init__(self, folder: str | os.PathLike, *, class_map: ClassMap | None = None,
                 ignore_value: int | None = None) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"{self.folder}: no such mask folder")
        if class_map is None:
            found = [self.folder / n for n in CLASS_MAP_FILES if (self.folder / n).is_file()]
            if not found:
                raise ValidationError(
                    f"masks:{self.folder}: no class map; put classes.json or classes.txt (one name per line, "
                    "background first) in the folder, or pass class_map")
            class_map = load_class_map(found[0])
        self.class_map = class_map
        self.ignore_value = ignore_value
        self.name = f"masks:{self.folder}"
        self._masks = _index(self.folder)

    def mask_path(self, image_path: str | os.PathLike) -> Path:
        """The mask file of ``image_path``: by its path relative to the images folder first
        (``cam0/000001.jpg`` -> ``DIR/cam0/000001.png``), else by its stem alone when exactly one
        mask has that stem.

        Raises
        ------
        FileNotFoundError
            No mask of that path or stem (the message names the image and the folder).
        ValidationError
            Several masks of that stem (``a.png`` and ``a.tif``, or ``cam0/a.png`` and
            ``cam1/a.png`` for an image outside those folders).
        """
        found = _match(self._masks, image_path)
        if not found:
            self._masks = _index(self.folder)  # masks may have been written since
            found = _match(self._masks, image_path)
        stem = Path(image_path).stem
        if not found:
            raise FileNotFoundError(
                f"{image_path}: no mask {stem}{{{','.join(MASK_EXTENSIONS)}}} in {self.folder}")
        if len(found) > 1:
            raise ValidationError(f"{image_path}: several masks of stem {stem!r} in {self.folder}: "
                                  f"{[p.relative_to(self.folder).as_posix() for p in found]}")
        return found[0]

    def mask_paths(self, image_paths: list[str | os.PathLike]) -> list[Path]:
        """The mask of each image (:meth:`mask_path`), refusing one mask for two images.

        Raises
        ------
        ValidationError
            Two images (``cam0/000001.png``, ``cam1/000001.png``) whose stem finds the same mask:
            the masks must then sit in the images' folder layout (``DIR/cam0/000001.png``).
        """
        owner: dict[Path, str] = {}
        out = []
        for image in image_paths:
            mask = self.mask_path(image)
            if mask in owner and owner[mask] != str(image):
                raise ValidationError(
                    f"masks:{self.folder}: {mask.relative_to(self.folder).as_posix()} would label both {owner[mask]} "
                    f"and {image} (same file stem); put the masks in the images' folder layout, e.g. "
                    f"{self.folder / Path(image).parent.name / mask.name}")
            owner[mask] = str(image)
            out.append(mask)
        return out

    def segment_file(self, path: str | os.PathLike) -> Segmentation:
        """The labels of the photo at ``path`` from its mask, checked against the class map and,
        when the photo exists, against its size (read from the header only)."""
        mask_file = self.mask_path(path)
        labels = read_mask(mask_file, ignore_value=self.ignore_value)
        image = Path(path)
        if image.is_file():
            from PIL import Image, UnidentifiedImageError
            try:
                with Image.open(image) as im:
                    width, height = im.size
            except (UnidentifiedImageError, OSError):
                width = height = None
            if width is not None and labels.shape != (height, width):
                raise ValidationError(
                    f"{mask_file}: mask is {labels.shape[1]}x{labels.shape[0]} px, its image {image} is {width}x{height} px")
        return check_segmentation(Segmentation(labels=labels), self.class_map, shape=labels.shape, source=str(mask_file))

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        raise ValidationError(
            f"{self.name}: masks are looked up by the photo's file name; call segment_file(path) instead of segment(image)")
