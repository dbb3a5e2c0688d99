"""Mask values as users have them: 0/255 binary PNG, JPEG (thresholded), explicit value mapping."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.images import write_mask
from crossdomain.segmenters.masks import (JPEG_TOLERANCE, MaskFolderSegmenter, MaskValues, parse_mask_values,
                                          read_mask_labels)

TWO = ClassMap(("background", "crack"))
THREE = ClassMap(("background", "deck", "railing"))


def _grey(path, values, quality=None):
    im = Image.fromarray(np.asarray(values, np.uint8))
    im.save(path, **({"quality": quality} if quality else {}))
    return path


def _disc(size=64, value=255):
    y, x = np.mgrid[:size, :size]
    return np.where((y - 32) ** 2 + (x - 32) ** 2 < 20 ** 2, value, 0).astype(np.uint8)


def test_binary_png_0_255_is_one_foreground_class(tmp_path):
    disc = _disc()
    p = _grey(tmp_path / "m.png", disc)
    np.testing.assert_array_equal(read_mask_labels(p, TWO), disc // 255)                 # auto
    np.testing.assert_array_equal(read_mask_labels(p, TWO, MaskValues("binary")), disc // 255)
    assert (read_mask_labels(p, TWO, MaskValues("ids"))[disc == 255] == -1).all()        # 255 = unlabelled
    # with three classes a 0/255 mask stays ids (255 unlabelled): no guessing
    assert (read_mask_labels(p, THREE)[disc == 255] == -1).all()
    with pytest.raises(ValidationError, match="two-class map"):
        parse_mask_values("binary", THREE)


def test_jpeg_masks_are_thresholded_or_mapped_to_the_nearest_listed_value(tmp_path):
    disc = _disc()
    jpg = _grey(tmp_path / "m.jpg", disc, quality=70)
    raw = np.asarray(Image.open(jpg)).astype(int)
    assert ((raw != 0) & (raw != 255)).any()             # compression smeared the edge
    labels = read_mask_labels(jpg, TWO)
    np.testing.assert_array_equal(labels, (raw >= 128).astype(int))
    assert (labels != disc // 255).mean() < 0.01
    # three classes in one JPEG: 0, 128, 255 mapped explicitly; pixels far from all three unlabelled
    three = np.zeros((64, 64), np.uint8)
    three[:, 20:40] = 128
    three[:, 40:] = 255
    jpg3 = _grey(tmp_path / "three.jpg", three, quality=75)
    values = parse_mask_values("0=background,128=railing,255=deck", THREE)
    lab = read_mask_labels(jpg3, THREE, values)
    expected = np.select([three == 0, three == 128], [0, 2], 1)
    assert (lab == expected).mean() > 0.97 and set(np.unique(lab)) <= {-1, 0, 1, 2}
    with pytest.raises(ValidationError, match="needs a value mapping"):
        read_mask_labels(jpg3, THREE)
    with pytest.raises(ValidationError, match="cannot hold class ids"):
        read_mask_labels(jpg3, THREE, MaskValues("ids"))


def test_value_mapping_on_lossless_masks_is_exact_and_complete(tmp_path):
    p = _grey(tmp_path / "m.png", [[0, 10], [20, 99]])
    values = parse_mask_values("0=background, 10=deck, 20=railing, 99=ignore", THREE)
    assert read_mask_labels(p, THREE, values).tolist() == [[0, 1], [2, -1]]
    with pytest.raises(ValidationError, match=r"pixel values \[99\] are not in the value mapping"):
        read_mask_labels(p, THREE, parse_mask_values("0=background,10=deck,20=2", THREE))
    for bad, message in (("0=background,0=deck", "listed twice"), ("7", "expected auto, ids, binary"),
                         ("0=tree", "unknown class 'tree'"), ("70000=deck", "outside 0..65535")):
        with pytest.raises(ValidationError, match=message):
            parse_mask_values(bad, THREE)


def test_mask_folder_finds_jpeg_masks_and_rejects_colour_ones(tmp_path):
    (tmp_path / "classes.txt").write_text("background\ncrack\n")
    _grey(tmp_path / "IMG_1.jpg", _disc(), quality=90)
    seg = MaskFolderSegmenter(tmp_path)
    out = seg.segment_file("photos/IMG_1.JPG").labels
    assert (out != _disc() // 255).mean() < 0.01
    colour = np.zeros((8, 8, 3), np.uint8)
    colour[..., 0] = 200
    Image.fromarray(colour).save(tmp_path / "IMG_2.jpg")
    with pytest.raises(FileFormatError, match="colour JPEG"):
        seg.segment_file("IMG_2.png")
    write_mask(tmp_path / "IMG_3.png", np.array([[0, 1], [1, -1]]))
    assert seg.segment_file("IMG_3.jpg").labels.tolist() == [[0, 1], [1, -1]]   # ids stay ids


def _statue(h=300, w=400, seed=0):
    """A photogrammetry-style object mask (white statue on black), irregular outline."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:h, :w]
    angle = np.arctan2(y - h / 2, x - w / 2)
    radius = 100 + sum(rng.uniform(4, 14) * np.sin(k * angle + rng.uniform(0, 6)) for k in range(2, 7))
    return (np.hypot((y - h / 2) * 1.3, x - w / 2) < radius).astype(np.uint8) * 255


def tinted_jpeg(path, mask, *, specks=1000, spread=51, seed=0, quality=92):
    """``mask`` saved as an RGB JPEG with ``specks`` edge pixels tinted (channels ``spread`` apart)."""
    rgb = np.repeat(mask[..., None], 3, axis=2).astype(np.int32)
    edge = np.argwhere(mask != np.roll(mask, 1, axis=1))
    rng = np.random.default_rng(seed)
    for y, x in edge[rng.choice(len(edge), min(specks, len(edge)), replace=False)]:
        base = 128 + rng.integers(-20, 20)
        rgb[y, x] = (base + spread // 2, base - (spread - spread // 2), base)
    Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8)).save(path, quality=quality, subsampling=0)   # 4:4:4
    return path


def test_a_grey_jpeg_mask_with_tinted_specks_on_its_edges_is_read_on_its_luminance(tmp_path):
    truth = _statue()
    jpg = tinted_jpeg(tmp_path / "statue.jpg", truth)
    rgb = np.asarray(Image.open(jpg)).astype(int)
    assert (rgb.max(-1) - rgb.min(-1)).max() > JPEG_TOLERANCE             # refused as "a colour JPEG" before
    notes: dict = {}
    for values in (MaskValues(), MaskValues("binary")):
        labels = read_mask_labels(jpg, TWO, values, notes=notes)
        luminance = np.rint(rgb @ np.array([0.299, 0.587, 0.114]))
        np.testing.assert_array_equal(labels, (luminance >= 128).astype(int))
        assert (labels != truth // 255).mean() < 0.003
    tinted = int(((rgb.max(-1) - rgb.min(-1)) > JPEG_TOLERANCE).sum())
    assert notes["ambiguous_px"] == tinted and 100 < tinted < 3000 and notes["spread"] > JPEG_TOLERANCE
    # a real colour mask is still refused
    colour = np.zeros((60, 80, 3), np.uint8)
    colour[:, 40:] = (200, 40, 40)
    Image.fromarray(colour).save(tmp_path / "colour.jpg", quality=92)
    with pytest.raises(FileFormatError, match="a colour JPEG .* of its pixels"):
        read_mask_labels(tmp_path / "colour.jpg", TWO)
