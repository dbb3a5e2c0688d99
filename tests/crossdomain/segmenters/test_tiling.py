"""Tiling: coverage of the tile grid and stitching against a naive full-size oracle."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.segmenters.callable import CallableSegmenter
from crossdomain.segmenters.tiling import Tiling, segment_tiled, tile_starts
from crossdomain.core.classmap import ClassMap


def per_pixel_scores(batch: np.ndarray) -> np.ndarray:
    """(B, h, w, 3) -> (B, 3, h, w) softmax of a fixed linear map of the RGB values."""
    x = batch.astype(np.float32) / 255.0
    logits = np.einsum("bhwc,kc->bkhw", x, np.array([[3.0, -1.0, 0.5], [-2.0, 4.0, 1.0], [0.3, 0.2, -3.0]], np.float32))
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return (e / e.sum(axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.parametrize("length,tile,overlap", [(1000, 512, 128), (513, 512, 0), (700, 256, 128), (64, 64, 32), (5, 64, 32)])
def test_tile_starts_cover_with_at_least_the_overlap(length, tile, overlap):
    starts = tile_starts(length, tile, overlap)
    covered = np.zeros(length, int)
    for s in starts:
        covered[s:s + tile] += 1
    assert covered.min() >= 1
    assert starts[0] == 0 and starts[-1] + min(tile, length) == length
    assert np.all(np.diff(starts) <= tile - overlap)            # neighbours overlap by >= overlap
    assert np.all(np.diff(starts) > 0)


@pytest.mark.parametrize("return_scores", [False, True])
@pytest.mark.parametrize("shape", [(150, 230), (97, 61), (40, 300)])
def test_tiled_equals_whole_for_a_per_pixel_segmenter(shape, return_scores):
    image = np.random.default_rng(1).integers(0, 256, (*shape, 3)).astype(np.uint8)
    whole = segment_tiled(image, per_pixel_scores, num_classes=3, tiling=Tiling(max_side_px=10_000), return_scores=return_scores)
    tiled = segment_tiled(image, per_pixel_scores, num_classes=3, tiling=Tiling(max_side_px=32, tile_px=48, overlap_px=16),
                          batch_size=3, return_scores=return_scores)
    if return_scores:
        np.testing.assert_array_equal(tiled.scores, whole.scores)
    else:
        np.testing.assert_array_equal(tiled.labels, whole.labels)
        np.testing.assert_array_equal(tiled.confidence, whole.confidence)
        assert tiled.labels.dtype == np.int32 and tiled.confidence.dtype == np.float32


def test_overlaps_are_averaged_like_the_naive_oracle():
    """A tile-dependent segmenter (scores = the tile's mean colour) stitched band by band must
    equal a full-size accumulation of every tile."""
    rng = np.random.default_rng(2)
    image = rng.integers(0, 256, (70, 90, 3)).astype(np.uint8)
    tiling = Tiling(max_side_px=20, tile_px=32, overlap_px=12)

    def tile_mean(batch):
        m = batch.astype(np.float64).mean(axis=(1, 2)) / 255.0           # (B, 3)
        return np.broadcast_to(m[:, :, None, None], (len(batch), 3, *batch.shape[1:3])).astype(np.float32)

    acc = np.zeros((3, 70, 90))
    count = np.zeros((70, 90))
    for y in tile_starts(70, 32, 12):
        for x in tile_starts(90, 32, 12):
            acc[:, y:y + 32, x:x + 32] += tile_mean(image[None, y:y + 32, x:x + 32])[0]
            count[y:y + 32, x:x + 32] += 1
    expected = (acc / count).astype(np.float32)
    got = segment_tiled(image, tile_mean, num_classes=3, tiling=tiling, return_scores=True)
    np.testing.assert_allclose(got.scores, expected, rtol=0, atol=1e-7)
    labels = segment_tiled(image, tile_mean, num_classes=3, tiling=tiling)
    np.testing.assert_array_equal(labels.labels, np.argmax(acc / count, axis=0))


def test_tiles_have_the_tile_size_and_batch_limit():
    seen = []

    def record(batch):
        seen.append(batch.shape)
        return per_pixel_scores(batch)

    segment_tiled(np.zeros((100, 130, 3), np.uint8), record, num_classes=3,
                  tiling=Tiling(max_side_px=64, tile_px=64, overlap_px=16), batch_size=2)
    assert {s[1:] for s in seen} == {(64, 64, 3)}
    assert max(s[0] for s in seen) == 2
    # rows at 0, 36 (flush); columns at 0, 48, 66 (flush): 2 x 3 tiles
    assert sum(s[0] for s in seen) == 6


def test_bad_scores_shape_is_reported():
    with pytest.raises(ValidationError, match=r"scores_fn: expected scores of shape \(1, 2, 4, 5\)"):
        segment_tiled(np.zeros((4, 5, 3), np.uint8), lambda b: np.zeros((1, 3, 4, 5)), num_classes=2)


@pytest.mark.parametrize("kwargs,match", [({"overlap_px": 300}, "overlap_px"), ({"tile_px": 0}, "tile_px"),
                                          ({"max_side_px": -1}, "max_side_px")])
def test_tiling_validation(kwargs, match):
    with pytest.raises(ValidationError, match=match):
        Tiling(**kwargs)


def test_segmenter_output_keeps_image_size_when_tiled():
    seg = CallableSegmenter(lambda im: per_pixel_scores(im[None])[0], class_map=ClassMap(("a", "b", "c")))
    out = seg.segment(np.zeros((33, 17, 3), np.uint8))
    assert out.scores.shape == (3, 33, 17)
