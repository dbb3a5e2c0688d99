"""Labelled images for training: a folder of photos with masks of the same stem, or COCO polygons.

COCO-style annotation files (``images``, ``annotations``, ``categories``) are rasterised to
label images: each annotation's polygons (or uncompressed RLE) are filled with the class whose
name is the category's name; larger annotations are drawn first, so a smaller object lying on a
larger one keeps its label; unannotated pixels are background (0), and ``iscrowd`` regions are
unlabelled (-1). Compressed RLE strings are not decoded (convert them with pycocotools first).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.io.images import MASK_EXTENSIONS, list_images, read_image, read_mask


@dataclass(frozen=True, eq=False)
class LabelledImage:
    """One training sample: a photo and its labels (a mask file, or an (H, W) int array).

    Examples
    --------
    >>> s = LabelledImage(image=np.zeros((2, 2, 3), np.uint8), labels=np.zeros((2, 2), np.int32))
    >>> [a.shape for a in s.load()]
    [(2, 2, 3), (2, 2)]
    """

    image: Path | np.ndarray
    labels: Path | np.ndarray

    @property
    def name(self) -> str:
        return str(self.image) if isinstance(self.image, Path) else "<array>"

    def load(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 RGB and (H, W) int32 labels (-1 unlabelled), checked to agree in size."""
        image = read_image(self.image) if isinstance(self.image, Path) else np.asarray(self.image)
        labels = read_mask(self.labels) if isinstance(self.labels, Path) else np.asarray(self.labels, dtype=np.int32)
        if image.shape[:2] != labels.shape:
            raise ValidationError(f"{self.name}: image is {image.shape[1]}x{image.shape[0]} px, its labels {labels.shape[1]}x{labels.shape[0]} px")
        return image, labels


def pair_images_and_masks(images_dir: str | os.PathLike, masks_dir: str | os.PathLike) -> list[LabelledImage]:
    """Every photo in ``images_dir`` with the mask of the same stem in ``masks_dir``.

    Raises
    ------
    FileNotFoundError
        A folder that does not exist.
    ValidationError
        No photos, or photos without a mask (the message names them).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.images import write_image, write_mask
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / "photos").mkdir(); (d / "masks").mkdir()
    >>> _ = write_image(d / "photos" / "a.png", np.zeros((2, 3, 3), np.uint8))
    >>> _ = write_mask(d / "masks" / "a.png", np.array([[0, 1, 1], [0, 0, -1]]))
    >>> [s] = pair_images_and_masks(d / "photos", d / "masks")
    >>> s.labels.name, s.load()[1].tolist()
    ('a.png', [[0, 1, 1], [0, 0, -1]])
    >>> _ = write_image(d / "photos" / "b.png", np.zeros((2, 3, 3), np.uint8))
    >>> pair_images_and_masks(d / "photos", d / "masks")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: ...masks: no mask for 1 of 2 images: b.png
    """
    images = list_images(images_dir)
    if not images:
        raise ValidationError(f"{images_dir}: no images ({', '.join(e for e in ('.png', '.jpg', '.tif'))}, ...) in the folder")
    masks_folder = Path(masks_dir)
    if not masks_folder.is_dir():
        raise FileNotFoundError(f"{masks_folder}: no such mask folder")
    by_stem: dict[str, Path] = {}
    for p in sorted(masks_folder.iterdir()):
        if p.is_file() and p.suffix.lower() in MASK_EXTENSIONS:
            by_stem.setdefault(p.stem, p)
    missing = [p.name for p in images if p.stem not in by_stem]
    if missing:
        raise ValidationError(f"{masks_folder}: no mask for {len(missing)} of {len(images)} images: {', '.join(missing[:5])}"
                              + (", ..." if len(missing) > 5 else ""))
    return [LabelledImage(p, by_stem[p.stem]) for p in images]


def _rle_decode(counts: Sequence[int], height: int, width: int) -> np.ndarray:
    flat = np.zeros(height * width, dtype=bool)
    pos, value = 0, False
    for c in counts:
        if value:
            flat[pos:pos + int(c)] = True
        pos += int(c)
        value = not value
    return flat.reshape(width, height).T            # COCO RLE runs down columns


def rasterize_coco_annotations(annotations: Sequence[dict], *, height: int, width: int,
                               category_to_label: dict[int, int], source: str = "coco") -> np.ndarray:
    """(H, W) int32 labels of one image's COCO annotations (see the module docstring).

    Polygon vertices are in COCO's pixel-edge coordinates ((0, 0) is the top-left corner of the
    top-left pixel); a pixel is filled when its centre lies inside.

    Examples
    --------
    >>> ann = {"category_id": 7, "segmentation": [[1, 1, 3, 1, 3, 3, 1, 3]], "area": 4}
    >>> rasterize_coco_annotations([ann], height=4, width=4, category_to_label={7: 1}).tolist()
    [[0, 0, 0, 0], [0, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]]
    """
    from skimage.draw import polygon as draw_polygon

    labels = np.zeros((height, width), dtype=np.int32)
    crowd = np.zeros((height, width), dtype=bool)
    for ann in sorted(annotations, key=lambda a: -float(a.get("area", 0.0))):
        cat = ann.get("category_id")
        if cat not in category_to_label:
            raise FileFormatError(f"{source}: annotation {ann.get('id')} has category_id {cat}, not in the file's categories")
        seg = ann.get("segmentation")
        mask = np.zeros((height, width), dtype=np.uint8)
        if isinstance(seg, list):
            for poly in seg:
                if len(poly) >= 6:
                    xy = np.asarray(poly, dtype=np.float64).reshape(-1, 2) - 0.5   # to pixel-centre coordinates
                    rr, cc = draw_polygon(xy[:, 1], xy[:, 0], shape=(height, width))
                    mask[rr, cc] = 1
        elif isinstance(seg, dict) and isinstance(seg.get("counts"), list):
            h, w = (int(v) for v in seg.get("size", (height, width)))
            if (h, w) != (height, width):
                raise FileFormatError(f"{source}: annotation {ann.get('id')}: RLE size {(h, w)} differs from the image's {(height, width)}")
            mask = _rle_decode(seg["counts"], h, w).astype(np.uint8)
        elif isinstance(seg, dict):
            raise UnsupportedFormatError(
                f"{source}: annotation {ann.get('id')} uses compressed RLE, which is not decoded here; "
                "convert it to polygons or to mask PNGs (e.g. with pycocotools)")
        else:
            raise FileFormatError(f"{source}: annotation {ann.get('id')} has no polygon or RLE 'segmentation'")
        if ann.get("iscrowd"):
            crowd |= mask.astype(bool)
        else:
            labels[mask.astype(bool)] = category_to_label[cat]
    labels[crowd] = -1
    return labels


def read_coco_samples(coco_json: str | os.PathLike, images_dir: str | os.PathLike, *, class_map: ClassMap) -> list[LabelledImage]:
    """Training samples of a COCO annotation file whose images are in ``images_dir``.

    Categories are matched to ``class_map`` by name; a category whose name the class map does
    not have is an error (so nothing is silently dropped).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.images import write_image
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_image(d / "a.png", np.zeros((4, 4, 3), np.uint8))
    >>> coco = {"images": [{"id": 1, "file_name": "a.png", "height": 4, "width": 4}],
    ...         "categories": [{"id": 7, "name": "deck"}],
    ...         "annotations": [{"id": 1, "image_id": 1, "category_id": 7, "area": 4,
    ...                          "segmentation": [[1, 1, 3, 1, 3, 3, 1, 3]]}]}
    >>> _ = (d / "coco.json").write_text(json.dumps(coco))
    >>> [s] = read_coco_samples(d / "coco.json", d, class_map=ClassMap(("background", "deck")))
    >>> s.image.name, s.labels.tolist()
    ('a.png', [[0, 0, 0, 0], [0, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]])
    """
    p = Path(coco_json)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such COCO annotation file")
    try:
        data: Any = json.loads(p.read_text(encoding="utf-8"))
        images, annotations, categories = data["images"], data.get("annotations", []), data["categories"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise FileFormatError(f"{p}: not a COCO annotation file ({type(exc).__name__}: {exc})") from None
    unknown = [c["name"] for c in categories if c["name"] not in class_map.names]
    if unknown:
        raise ValidationError(f"{p}: categories {unknown} are not in the class map {list(class_map.names)}")
    cat_to_label = {int(c["id"]): class_map.index(c["name"]) for c in categories}
    by_image: dict[int, list[dict]] = {}
    for ann in annotations:
        by_image.setdefault(int(ann["image_id"]), []).append(ann)
    folder = Path(images_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such image folder")
    samples = []
    for im in images:
        path = folder / im["file_name"]
        if not path.is_file():
            raise FileNotFoundError(f"{path}: image {im['file_name']!r} of {p} not found")
        labels = rasterize_coco_annotations(by_image.get(int(im["id"]), []), height=int(im["height"]), width=int(im["width"]),
                                            category_to_label=cat_to_label, source=str(p))
        samples.append(LabelledImage(path, labels))
    if not samples:
        raise ValidationError(f"{p}: no images listed")
    return samples


def random_crop_flip(image_rgb: np.ndarray, labels: np.ndarray, *, crop_px: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random ``crop_px`` square of an image and its labels, mirrored left-right half the time.

    An image smaller than the crop is padded (black pixels, labels -1, which the loss ignores).

    Examples
    --------
    >>> im, lab = random_crop_flip(np.zeros((3, 5, 3), np.uint8), np.zeros((3, 5), np.int32),
    ...                            crop_px=4, rng=np.random.default_rng(0))
    >>> im.shape, lab.shape, int((lab == -1).sum())
    ((4, 4, 3), (4, 4), 4)
    """
    H, W = labels.shape
    if H < crop_px or W < crop_px:
        ph, pw = max(0, crop_px - H), max(0, crop_px - W)
        image_rgb = np.pad(image_rgb, ((0, ph), (0, pw), (0, 0)))
        labels = np.pad(labels, ((0, ph), (0, pw)), constant_values=-1)
        H, W = labels.shape
    y = int(rng.integers(0, H - crop_px + 1))
    x = int(rng.integers(0, W - crop_px + 1))
    im = image_rgb[y:y + crop_px, x:x + crop_px]
    lab = labels[y:y + crop_px, x:x + crop_px]
    if rng.random() < 0.5:
        im, lab = im[:, ::-1], lab[:, ::-1]
    return np.ascontiguousarray(im), np.ascontiguousarray(lab)


def split_train_val(samples: Sequence[LabelledImage], *, val_fraction: float, seed: int) -> tuple[list[LabelledImage], list[LabelledImage]]:
    """Shuffle (seeded) and split; at least one sample on each side when ``val_fraction`` > 0.

    Examples
    --------
    >>> tr, va = split_train_val(list(range(10)), val_fraction=0.2, seed=0)
    >>> len(tr), len(va), sorted(tr + va) == list(range(10))
    (8, 2, True)
    """
    if not 0.0 <= float(val_fraction) < 1.0:
        raise ValidationError(f"val_fraction: expected a value in [0, 1), got {val_fraction!r}")
    n = len(samples)
    if val_fraction == 0:
        return list(samples), []
    if n < 2:
        raise ValidationError(f"val_fraction: a validation split needs at least 2 labelled images, got {n}; pass val_fraction=0")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(n - 1, max(1, int(round(n * val_fraction))))
    return [samples[i] for i in order[n_val:]], [samples[i] for i in order[:n_val]]
