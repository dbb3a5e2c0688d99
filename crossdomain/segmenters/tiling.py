"""Large photos in overlapping tiles, stitched by averaging class scores.

The rule, once: an image whose longest side is at most ``max_side_px`` is segmented whole.
A larger one is cut into square tiles of ``tile_px`` (clipped to the image where it is smaller)
that step by ``tile_px - overlap_px``, the last tile of a row or column flush with the image
edge; every tile is scored at full resolution and each pixel's class scores are the plain mean
over the tiles that cover it. Nothing is resized, so a 36 MP survey photo keeps its detail; the
overlap hides most of the seams that the loss of context at a tile border would leave.

Tiles are processed one row of tiles at a time and rows are finished as soon as no later tile
can touch them, so the working memory is C x tile_px x W float64, not C x H x W.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive_int

#: (B, h, w, 3) uint8 RGB tiles -> (B, C, h, w) float class scores (probabilities).
ScoresFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Tiling:
    """When and how to tile (see the module docstring for the rule).

    Parameters
    ----------
    max_side_px : images whose longest side is at most this are segmented whole.
    tile_px : side of a square tile, pixels.
    overlap_px : least overlap of neighbouring tiles, pixels (the last tile, flush with the
        edge, may overlap more); at most ``tile_px // 2``.

    Examples
    --------
    >>> Tiling(max_side_px=1024, tile_px=512, overlap_px=128).needs_tiles((1080, 1920))
    True
    """

    max_side_px: int = 1024
    tile_px: int = 512
    overlap_px: int = 128

    def __post_init__(self) -> None:
        positive_int(self.max_side_px, name="max_side_px")
        positive_int(self.tile_px, name="tile_px")
        positive_int(self.overlap_px, name="overlap_px", allow_zero=True)
        if self.overlap_px > self.tile_px // 2:
            raise ValidationError(f"overlap_px: expected at most tile_px // 2 = {self.tile_px // 2}, got {self.overlap_px}")

    def needs_tiles(self, shape: tuple[int, ...]) -> bool:
        """Whether an image of (H, W, ...) ``shape`` is tiled."""
        return max(shape[0], shape[1]) > self.max_side_px


def tile_starts(length: int, tile_px: int, overlap_px: int) -> np.ndarray:
    """Start offsets of tiles covering ``[0, length)``, the last one flush with the end.

    Examples
    --------
    >>> tile_starts(1000, 512, 128).tolist()
    [0, 384, 488]
    >>> tile_starts(300, 512, 128).tolist()
    [0]
    """
    if length <= tile_px:
        return np.zeros(1, dtype=np.int64)
    starts = list(range(0, length - tile_px, tile_px - overlap_px)) + [length - tile_px]
    return np.asarray(sorted(set(starts)), dtype=np.int64)


def segment_tiled(image_rgb: np.ndarray, scores_fn: ScoresFn, *, num_classes: int, tiling: Tiling = Tiling(),
                  batch_size: int = 4, return_scores: bool = False) -> Segmentation:
    """Score an image whole or in tiles (by ``tiling``'s rule) and stitch the scores.

    Parameters
    ----------
    image_rgb : (H, W, 3) uint8 RGB.
    scores_fn : (B, h, w, 3) uint8 tiles -> (B, C, h, w) float scores; called with up to
        ``batch_size`` tiles of one size at a time.
    num_classes : C.
    tiling : when and how to tile.
    batch_size : tiles per call of ``scores_fn``.
    return_scores : return (C, H, W) float32 mean scores; otherwise (H, W) int32 labels (the
        argmax) with their mean score as confidence, which needs no (C, H, W) array.

    Returns
    -------
    Segmentation of (H, W).

    Examples
    --------
    >>> image = np.zeros((5, 9, 3), np.uint8); image[:, 4:, 0] = 255
    >>> red = lambda b: np.stack([1.0 - b[..., 0] / 255.0, b[..., 0] / 255.0], axis=1)
    >>> seg = segment_tiled(image, red, num_classes=2, tiling=Tiling(max_side_px=4, tile_px=4, overlap_px=2))
    >>> seg.labels[0].tolist()
    [0, 0, 0, 0, 1, 1, 1, 1, 1]
    """
    positive_int(batch_size, name="batch_size")
    H, W = image_rgb.shape[:2]
    C = int(num_classes)

    def run(tiles: np.ndarray) -> np.ndarray:
        out = np.asarray(scores_fn(tiles))
        if out.shape != (len(tiles), C, tiles.shape[1], tiles.shape[2]):
            raise ValidationError(f"scores_fn: expected scores of shape {(len(tiles), C, tiles.shape[1], tiles.shape[2])}, got {out.shape}")
        return out

    if not tiling.needs_tiles(image_rgb.shape):
        scores = run(image_rgb[None])[0].astype(np.float32, copy=False)
        if return_scores:
            return Segmentation(scores=scores)
        labels = np.argmax(scores, axis=0).astype(np.int32)
        return Segmentation(labels=labels, confidence=np.take_along_axis(scores, labels[None], 0)[0])

    ys = tile_starts(H, tiling.tile_px, tiling.overlap_px)
    xs = tile_starts(W, tiling.tile_px, tiling.overlap_px)
    th, tw = min(tiling.tile_px, H), min(tiling.tile_px, W)
    acc = np.zeros((C, th, W), dtype=np.float64)       # rows y .. y + th of the current tile row
    count = np.zeros((th, W), dtype=np.float64)
    out_scores = np.empty((C, H, W), dtype=np.float32) if return_scores else None
    out_labels = None if return_scores else np.empty((H, W), dtype=np.int32)
    out_conf = None if return_scores else np.empty((H, W), dtype=np.float32)
    for i, y in enumerate(ys):
        for b0 in range(0, len(xs), batch_size):
            bx = xs[b0:b0 + batch_size]
            scores = run(np.stack([image_rgb[y:y + th, x:x + tw] for x in bx]))
            for k, x in enumerate(bx):
                acc[:, :, x:x + tw] += scores[k]
                count[:, x:x + tw] += 1.0
        y_end = int(ys[i + 1]) if i + 1 < len(ys) else H
        n = y_end - int(y)                            # rows no later tile touches
        band = acc[:, :n] / count[:n]
        if return_scores:
            out_scores[:, y:y_end] = band
        else:
            lab = np.argmax(band, axis=0)
            out_labels[y:y_end] = lab
            out_conf[y:y_end] = np.take_along_axis(band, lab[None], 0)[0]
        acc[:, :th - n] = acc[:, n:].copy()
        acc[:, th - n:] = 0.0
        count[:th - n] = count[n:].copy()
        count[th - n:] = 0.0
    if return_scores:
        return Segmentation(scores=out_scores)
    return Segmentation(labels=out_labels, confidence=out_conf)
