"""Photos and label masks.

Colour order, once for the whole toolkit: every image array is **RGB** (H, W, 3) uint8. OpenCV
reads and writes BGR; the conversion happens here and nowhere else.

Label masks are single-channel PNGs (8 or 16 bit, optionally palette-indexed): the pixel value is
the class id. The *ignore* value (255 in 8-bit files, 65535 in 16-bit files — the PASCAL VOC
habit) stands for unlabelled and reads back as -1.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.io.atomic import write_atomic

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".ppm", ".pgm", ".webp")
MASK_EXTENSIONS = (".png", ".tif", ".tiff", ".pgm")
_IGNORE = {8: 255, 16: 65535}


def _existing(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder, expected an image file")
    return p


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a photo as (H, W, 3) uint8 **RGB**.

    Grey images are repeated over the three channels, an alpha channel is dropped and 16-bit
    images are scaled to 8 bit (value >> 8).

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        The file is not an image OpenCV can decode.

    Examples
    --------
    A grey PNG reads as three equal channels:

    >>> import tempfile
    >>> grey = write_image(Path(tempfile.mkdtemp()) / "grey.png", np.array([[0, 128], [255, 7]], np.uint8))
    >>> rgb = read_image(grey)
    >>> rgb.shape, rgb[0, 1].tolist()
    ((2, 2, 3), [128, 128, 128])
    """
    import cv2

    p = _existing(path)
    data = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise FileFormatError(f"{p}: not a readable image ({data.size:,} bytes)")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise FileFormatError(f"{p}: expected an 8- or 16-bit image, got {img.dtype}")
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_image(path: str | os.PathLike, image_rgb: Any, *, jpeg_quality: int = 95) -> Path:
    """Write an (H, W, 3) uint8 RGB (or (H, W) grey) image atomically; format from the extension.

    Examples
    --------
    The channels stay in RGB order through OpenCV's BGR files:

    >>> import tempfile
    >>> red = np.zeros((3, 4, 3), np.uint8)
    >>> red[..., 0] = 200
    >>> read_image(write_image(Path(tempfile.mkdtemp()) / "red.png", red))[2, 3].tolist()
    [200, 0, 0]
    """
    import cv2

    p = Path(path)
    if p.suffix.lower() not in IMAGE_EXTENSIONS:
        raise UnsupportedFormatError(f"{p}: image extension {p.suffix!r} not supported; expected one of {IMAGE_EXTENSIONS}")
    img = np.asarray(image_rgb)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValidationError(f"image_rgb: expected (H, W, 3) or (H, W) uint8, got shape {img.shape} {img.dtype}")
    bgr = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if p.suffix.lower() in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(p.suffix.lower(), bgr, params)
    if not ok:  # pragma: no cover - OpenCV refuses only exotic cases
        raise FileFormatError(f"{p}: OpenCV could not encode the image")
    return write_atomic(p, lambda tmp: tmp.write_bytes(buf.tobytes()))


def read_mask(path: str | os.PathLike, *, ignore_value: int | None = None) -> np.ndarray:
    """Read a label mask as (H, W) int32 class ids, -1 where unlabelled.

    Parameters
    ----------
    path : single-channel PNG/TIFF/PGM, 8 or 16 bit; palette PNGs give their palette indices.
    ignore_value : pixel value read as -1; default 255 for 8-bit and 65535 for 16-bit files.

    Raises
    ------
    FileFormatError
        A colour (RGB) image, which has no class ids, or a file that is not an image.

    Examples
    --------
    >>> import tempfile
    >>> from PIL import Image
    >>> path = Path(tempfile.mkdtemp()) / "mask.png"
    >>> Image.fromarray(np.array([[0, 1, 255]], np.uint8)).save(path)
    >>> read_mask(path).tolist(), read_mask(path, ignore_value=0).tolist()
    ([[0, 1, -1]], [[-1, 1, 255]])
    """
    from PIL import Image, UnidentifiedImageError

    p = _existing(path)
    try:
        with Image.open(p) as im:
            mode = im.mode
            arr = np.array(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise FileFormatError(f"{p}: not a readable mask image ({exc})") from None
    if mode in ("RGB", "RGBA", "LA", "CMYK", "YCbCr"):
        raise FileFormatError(
            f"{p}: a {mode} colour image, expected a single-channel mask whose pixel values are class ids "
            "(8/16-bit grey or palette PNG)")
    if mode == "1":
        arr = arr.astype(np.uint8)
    bits = 16 if arr.dtype.itemsize > 1 else 8
    ignore = _IGNORE[bits] if ignore_value is None else int(ignore_value)
    labels = arr.astype(np.int32)
    labels[labels == ignore] = -1
    return labels


def write_mask(path: str | os.PathLike, labels: Any, *, palette: Any = None) -> Path:
    """Write (H, W) int labels as a PNG mask atomically; -1 is written as the ignore value.

    8-bit when every label fits below 255 (optionally palette-indexed with ``palette`` (C, 3)
    uint8 RGB, e.g. ``ClassMap.colors``), 16-bit otherwise.

    Examples
    --------
    >>> import tempfile
    >>> from PIL import Image
    >>> folder = Path(tempfile.mkdtemp())
    >>> small = write_mask(folder / "small.png", np.array([[0, -1], [1, 2]]), palette=[[0, 0, 0], [255, 0, 0]])
    >>> wide = write_mask(folder / "wide.png", np.array([[300, -1]]))
    >>> Image.open(small).mode, Image.open(wide).mode, read_mask(wide).tolist()
    ('P', 'I;16', [[300, -1]])
    """
    from PIL import Image

    p = Path(path)
    if p.suffix.lower() != ".png":
        raise UnsupportedFormatError(f"{p}: masks are written as .png, got {p.suffix!r}")
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise ValidationError(f"labels: expected an (H, W) integer array, got shape {lab.shape} {lab.dtype}")
    if lab.size and lab.min() < -1:
        raise ValidationError(f"labels: expected values >= -1, got {lab.min()}")
    top = int(lab.max()) if lab.size else 0
    bits = 8 if top < 255 else 16
    if bits == 16 and top >= 65535:
        raise ValidationError(f"labels: largest class id {top} does not fit a 16-bit mask")
    if bits == 16 and palette is not None:
        raise ValidationError("palette: only 8-bit masks (class ids < 255) can carry a palette")
    out = np.where(lab < 0, _IGNORE[bits], lab).astype(np.uint8 if bits == 8 else np.uint16)
    im = Image.fromarray(out)
    if palette is not None:
        pal = np.asarray(palette, dtype=np.uint8)
        if pal.ndim != 2 or pal.shape[1] != 3 or pal.shape[0] > 256:
            raise ValidationError(f"palette: expected (C, 3) uint8 with C <= 256, got shape {pal.shape}")
        im = im.convert("P")
        full = np.zeros((256, 3), dtype=np.uint8)
        full[:len(pal)] = pal
        im.putpalette(full.ravel().tolist())
    return write_atomic(p, lambda tmp: im.save(tmp, format="PNG"))


def list_images(folder: str | os.PathLike) -> list[Path]:
    """Image files in ``folder`` (not recursive), sorted by name.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> for name in ("b.JPG", "a.png", "notes.txt"):
    ...     _ = (folder / name).write_bytes(b"")
    >>> [p.name for p in list_images(folder)]
    ['a.png', 'b.JPG']
    """
    d = Path(folder)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such folder")
    return sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
