"""Precomputed label masks from a folder (the ``masks:DIR`` SPEC).

One mask per photo, found by the photo's path relative to the images folder
(``cam0/000001.jpg`` is labelled by ``DIR/cam0/000001.png``), else by its file stem when that is
unambiguous: ``IMG_0042.JPG`` is labelled by ``DIR/IMG_0042.png`` (or ``.tif``, ``.tiff``,
``.pgm``, ``.jpg``, ``.jpeg``); two photos whose stem finds the same mask (``cam0/000001.jpg``, ``cam1/000001.jpg``
and a flat ``DIR/000001.png``) are an error. How pixel values become class ids: below. The
class map comes from the ``class_map`` argument,
else from ``DIR/classes.json`` or ``DIR/classes.txt`` (see
:func:`crossdomain.segmenters.classes.load_class_map`).

Mask values (``values``, ``--mask-values`` on the command line)
---------------------------------------------------------------
``"ids"``
    The pixel value is the class id; 255 (8 bit) or 65535 (16 bit) means unlabelled (-1), see
    :func:`crossdomain.io.images.read_mask`.
``"binary"``
    One foreground class: 0 is class 0 (background), any other value class 1 (a JPEG: values
    of at least 128, its compression smears the edges). The class map must have two classes.
``"V=CLASS,V=CLASS,..."``
    An explicit mapping of pixel values to class names (or ids); ``V=ignore`` marks unlabelled
    pixels. A PNG / TIFF / PGM value that is not listed is an error naming it; a JPEG pixel
    takes the listed value nearest to it within :data:`JPEG_TOLERANCE` grey levels (and half
    the distance to the next listed value), else it is unlabelled.
``"auto"`` (default)
    ``"binary"`` for a two-class map when the mask is a JPEG or holds only the values 0 and
    255, ``"ids"`` otherwise. (A two-class id mask holding only background and unlabelled
    pixels is ambiguous: pass ``"ids"``.) A JPEG with more classes needs a mapping: its
    compression does not keep class ids.

JPEG masks saved in colour: their grey level is the luminance (ITU-R BT.601, as PIL's ``"L"``).
Pixels whose channels differ by more than :data:`JPEG_TOLERANCE` (colour noise along the
edges of a grey mask, as photogrammetry tools write them) are decided on that luminance too and
counted as *ambiguous* (:attr:`MaskFolderSegmenter.ambiguous`, printed by ``transfer``); a mask
where more than :data:`MAX_TINTED_SHARE` of the pixels are coloured is a colour mask and refused.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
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


#: Mask files looked up: the lossless formats and JPEG (read through :func:`read_mask_labels`).
MASK_FILE_EXTENSIONS = MASK_EXTENSIONS + (".jpg", ".jpeg")
JPEG_EXTENSIONS = (".jpg", ".jpeg")


class _MaskIndex(NamedTuple):
    by_path: dict[str, list[Path]]  # relative path without suffix ("cam0/000001") -> masks
    by_stem: dict[str, list[Path]]  # file stem -> masks at any depth


def _index(folder: Path) -> _MaskIndex:
    """Masks under ``folder`` (any depth) by relative path without suffix and by stem."""
    by_path: dict[str, list[Path]] = {}
    by_stem: dict[str, list[Path]] = {}
    for p in sorted(folder.rglob("*")):
        if p.suffix.lower() in MASK_FILE_EXTENSIONS and p.is_file():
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
    values : how pixel values become classes: ``"auto"``, ``"ids"``, ``"binary"`` or a mapping
        string ``"0=background,255=deck"`` (module docstring), or a :class:`MaskValues`.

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
                 ignore_value: int | None = None, values: "str | MaskValues" = "auto") -> None:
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
        self.values = values if isinstance(values, MaskValues) else parse_mask_values(values, class_map)
        self.name = f"masks:{self.folder}"
        self._masks = _index(self.folder)
        #: mask file -> (ambiguous pixels, largest channel spread) of the JPEG masks read with colour noise.
        self.ambiguous: dict[str, tuple[int, int]] = {}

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
                f"{image_path}: no mask {stem}{{{','.join(MASK_FILE_EXTENSIONS)}}} in {self.folder}")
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
        notes: dict = {}
        labels = read_mask_labels(mask_file, self.class_map, self.values, ignore_value=self.ignore_value, notes=notes)
        if notes.get("ambiguous_px"):
            self.ambiguous[str(mask_file)] = (notes["ambiguous_px"], notes["spread"])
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

    def ambiguity_summary(self) -> str | None:
        """One line on the JPEG masks read so far whose colour noise made pixels ambiguous, or None.

        Examples
        --------
        >>> import tempfile
        >>> seg = MaskFolderSegmenter(tempfile.mkdtemp(), class_map=ClassMap(("background", "statue")))
        >>> seg.ambiguous = {"m/a.jpg": (1_012, 51), "m/b.jpg": (40, 36)}
        >>> seg.ambiguity_summary()
        'masks: 1,052 pixels of 2 JPEG masks were ambiguous (channels up to 51 grey levels apart, colour noise at edges); decided on their luminance'
        """
        if not self.ambiguous:
            return None
        pixels = sum(n for n, _ in self.ambiguous.values())
        spread = max(s for _, s in self.ambiguous.values())
        return (f"masks: {pixels:,} pixels of {len(self.ambiguous)} JPEG mask{'s' if len(self.ambiguous) > 1 else ''} "
                f"were ambiguous (channels up to {spread} grey levels apart, colour noise at edges); decided on their "
                "luminance")


# mask values -------------------------------------------------------------------------------
#: Largest distance in grey levels from a listed value that a JPEG pixel still takes.
JPEG_TOLERANCE = 32
#: Grey level from which a JPEG pixel of a binary mask is foreground.
JPEG_THRESHOLD = 128
#: Largest share of a JPEG mask's pixels whose channels may differ by more than JPEG_TOLERANCE.
MAX_TINTED_SHARE = 0.02


@dataclass(frozen=True)
class MaskValues:
    """How mask pixel values become class ids (module docstring).

    kind : ``"auto"``, ``"ids"``, ``"binary"`` or ``"mapping"``.
    mapping : for ``"mapping"``: (value, class id or -1) pairs, sorted by value.

    Examples
    --------
    A mapping that reads grey 128 as class 1 and leaves white unlabelled:

    >>> import tempfile
    >>> from PIL import Image
    >>> grey = Path(tempfile.mkdtemp()) / "grey.png"
    >>> Image.fromarray(np.array([[0, 128, 255]], np.uint8)).save(grey)
    >>> MaskValues().kind, read_mask_labels(grey, ClassMap(("background", "crack")),
    ...                                     MaskValues("mapping", ((0, 0), (128, 1), (255, -1)))).tolist()
    ('auto', [[0, 1, -1]])
    """

    kind: str = "auto"
    mapping: tuple[tuple[int, int], ...] = ()


def parse_mask_values(text: str, class_map: ClassMap) -> MaskValues:
    """``"auto"``, ``"ids"``, ``"binary"`` or ``"V=CLASS,..."`` -> MaskValues.

    Examples
    --------
    >>> cm = ClassMap(("background", "deck", "railing"))
    >>> parse_mask_values("0=background, 128=railing, 255=deck", cm).mapping
    ((0, 0), (128, 2), (255, 1))
    >>> parse_mask_values("binary", cm)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: mask values 'binary': one foreground class needs a two-class map (background, class), got 3 classes
    """
    text = str(text).strip()
    if text in ("auto", "ids"):
        return MaskValues(text)
    if text == "binary":
        if len(class_map) != 2:
            raise ValidationError(f"mask values 'binary': one foreground class needs a two-class map "
                                  f"(background, class), got {len(class_map)} classes")
        return MaskValues("binary")
    pairs: dict[int, int] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        value, sep, name = (t.strip() for t in item.partition("="))
        if not sep or not value.lstrip("-").isdigit() or not name:
            raise ValidationError(f"mask values {text!r}: expected auto, ids, binary or VALUE=CLASS,..., got {item!r}")
        v = int(value)
        if not 0 <= v <= 65535:
            raise ValidationError(f"mask values {text!r}: pixel value {v} outside 0..65535")
        if name in ("ignore", "-1"):
            cls = -1
        elif name in class_map.names:
            cls = class_map.names.index(name)
        elif name.isdigit() and int(name) < len(class_map):
            cls = int(name)
        else:
            raise ValidationError(f"mask values {text!r}: unknown class {name!r}; the classes are {list(class_map.names)}")
        if v in pairs:
            raise ValidationError(f"mask values {text!r}: pixel value {v} listed twice")
        pairs[v] = cls
    if not pairs:
        raise ValidationError(f"mask values {text!r}: expected auto, ids, binary or VALUE=CLASS,...")
    return MaskValues("mapping", tuple(sorted(pairs.items())))


def _read_grey(path: Path, notes: dict | None = None) -> np.ndarray:
    """A JPEG mask as (H, W) int32 grey levels: a colour JPEG's luminance, its pixels whose
    channels differ by more than JPEG_TOLERANCE counted in ``notes`` (module docstring)."""
    from PIL import Image, UnidentifiedImageError

    from crossdomain.core.errors import FileFormatError

    try:
        with Image.open(path) as im:
            arr = np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise FileFormatError(f"{path}: not a readable mask image ({exc})") from None
    if arr.ndim == 3:
        rgb = arr[..., :3].astype(np.int32)
        spread = rgb.max(-1) - rgb.min(-1) if rgb.size else np.zeros(rgb.shape[:2], np.int32)
        tinted = int((spread > JPEG_TOLERANCE).sum())
        if tinted > MAX_TINTED_SHARE * spread.size:
            raise FileFormatError(f"{path}: a colour JPEG ({tinted / spread.size:.1%} of its pixels have channels up to "
                                  f"{int(spread.max())} grey levels apart; colour noise on up to "
                                  f"{MAX_TINTED_SHARE:.0%} of the pixels is accepted); expected a grey mask")
        if notes is not None and tinted:
            notes.update(ambiguous_px=tinted, spread=int(spread.max()))
        arr = np.rint(rgb @ np.array([0.299, 0.587, 0.114]))   # BT.601 luminance, as PIL's "L"
    return arr.astype(np.int32)


def read_mask_labels(path: str | os.PathLike, class_map: ClassMap, values: MaskValues = MaskValues(), *,
                     ignore_value: int | None = None, notes: dict | None = None) -> np.ndarray:
    """A mask file's (H, W) int32 class ids under ``values`` (module docstring), -1 unlabelled.

    ``notes``, when given, gets ``ambiguous_px`` and ``spread`` for a JPEG with colour noise.

    Raises
    ------
    ValidationError
        Binary values with a class map of other than two classes, a JPEG with more classes and
        no mapping, a lossless mask value that the mapping does not list.
    FileFormatError
        Not an image; a colour mask (more than :data:`MAX_TINTED_SHARE` of its pixels coloured).

    Examples
    --------
    >>> import tempfile
    >>> from PIL import Image
    >>> p = Path(tempfile.mkdtemp()) / "m.png"
    >>> Image.fromarray(np.array([[0, 255], [255, 0]], np.uint8)).save(p)
    >>> read_mask_labels(p, ClassMap(("background", "crack"))).tolist()      # 0/255: binary
    [[0, 1], [1, 0]]
    >>> read_mask_labels(p, ClassMap(("background", "crack")), MaskValues("ids")).tolist()
    [[0, -1], [-1, 0]]
    """
    p = Path(path)
    lossy = p.suffix.lower() in JPEG_EXTENSIONS
    raw = _read_grey(p, notes) if lossy else read_mask(p, ignore_value=-2)  # every value as stored
    kind = values.kind
    if kind == "auto":
        if len(class_map) == 2 and (lossy or (raw.size and np.isin(raw, (0, 255)).all() and (raw == 255).any())):
            kind = "binary"
        elif lossy:
            raise ValidationError(f"{p}: a JPEG mask with {len(class_map)} classes needs a value mapping "
                                  "(--mask-values 0=background,128=...,255=...): JPEG compression does not keep class ids")
        else:
            kind = "ids"
    if kind == "ids":
        if lossy:
            raise ValidationError(f"{p}: a JPEG mask cannot hold class ids (its compression changes values); "
                                  "use binary or a value mapping")
        return read_mask(p, ignore_value=ignore_value)
    if kind == "binary":
        if len(class_map) != 2:
            raise ValidationError(f"{p}: binary mask values need a two-class map, got {len(class_map)} classes")
        return (raw >= JPEG_THRESHOLD if lossy else raw != 0).astype(np.int32)
    listed = np.array([v for v, _ in values.mapping], np.int64)
    classes = np.array([c for _, c in values.mapping], np.int32)
    if not lossy:
        pos = np.clip(np.searchsorted(listed, raw), 0, listed.size - 1)
        hit = listed[pos] == raw
        if not hit.all():
            extra = np.unique(raw[~hit])
            raise ValidationError(f"{p}: pixel values {extra[:8].tolist()} are not in the value mapping "
                                  f"(it lists {listed.tolist()})")
        return classes[pos]
    # JPEG: the nearest listed value, within the tolerance and half the gap to its neighbours
    reach = np.full(listed.size, float(JPEG_TOLERANCE))
    if listed.size > 1:
        half = np.diff(listed) / 2
        reach[:-1] = np.minimum(reach[:-1], half)
        reach[1:] = np.minimum(reach[1:], half)
    dist = np.abs(raw[..., None] - listed)
    nearest = dist.argmin(-1)
    ok = np.take_along_axis(dist, nearest[..., None], -1)[..., 0] <= reach[nearest]
    return np.where(ok, classes[nearest], -1).astype(np.int32)
