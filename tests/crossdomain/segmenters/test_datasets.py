"""Training data: folder pairing, COCO polygons and RLE, crops, flips, the split."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.io.images import write_image, write_mask
from crossdomain.segmenters.datasets import (LabelledImage, pair_images_and_masks, random_crop_flip,
                                             rasterize_coco_annotations, read_coco_samples, split_train_val)

CLASSES = ClassMap(("background", "deck", "railing"))


def test_pairing_by_stem_and_missing_masks(tmp_path):
    (tmp_path / "im").mkdir(), (tmp_path / "m").mkdir()
    for k in range(3):
        write_image(tmp_path / "im" / f"p{k}.jpg", np.zeros((4, 5, 3), np.uint8))
    for k in range(2):
        write_mask(tmp_path / "m" / f"p{k}.png", np.full((4, 5), k))
    with pytest.raises(ValidationError, match=r"no mask for 1 of 3 images: p2.jpg"):
        pair_images_and_masks(tmp_path / "im", tmp_path / "m")
    write_mask(tmp_path / "m" / "p2.png", np.full((4, 5), 2))
    pairs = pair_images_and_masks(tmp_path / "im", tmp_path / "m")
    assert [p.load()[1][0, 0] for p in pairs] == [0, 1, 2]
    with pytest.raises(FileNotFoundError):
        pair_images_and_masks(tmp_path / "nothing", tmp_path / "m")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValidationError, match="no images"):
        pair_images_and_masks(tmp_path / "empty", tmp_path / "m")


def test_sizes_must_agree():
    with pytest.raises(ValidationError, match="image is 3x2 px, its labels 2x2 px"):
        LabelledImage(np.zeros((2, 3, 3), np.uint8), np.zeros((2, 2), np.int32)).load()


def test_coco_polygons_order_crowd_and_rle():
    big = {"id": 1, "category_id": 10, "area": 36, "segmentation": [[0, 0, 6, 0, 6, 6, 0, 6]]}
    small = {"id": 2, "category_id": 20, "area": 4, "segmentation": [[2, 2, 4, 2, 4, 4, 2, 4]]}
    # column-major RLE of a 6x6 mask with pixel column 5, rows 0..1 set: 30 zeros, 2 ones, 4 zeros
    crowd = {"id": 3, "category_id": 10, "area": 2, "iscrowd": 1, "segmentation": {"counts": [30, 2, 4], "size": [6, 6]}}
    labels = rasterize_coco_annotations([small, big, crowd], height=6, width=6, category_to_label={10: 1, 20: 2})
    expected = np.ones((6, 6), int)
    expected[2:4, 2:4] = 2
    expected[0:2, 5] = -1
    np.testing.assert_array_equal(labels, expected)
    with pytest.raises(UnsupportedFormatError, match="compressed RLE"):
        rasterize_coco_annotations([{"id": 4, "category_id": 10, "segmentation": {"counts": "abc", "size": [6, 6]}}],
                                   height=6, width=6, category_to_label={10: 1})
    with pytest.raises(FileFormatError, match="category_id 99"):
        rasterize_coco_annotations([{"id": 5, "category_id": 99, "segmentation": []}], height=6, width=6, category_to_label={10: 1})


def test_read_coco_file(tmp_path):
    write_image(tmp_path / "a.png", np.zeros((4, 4, 3), np.uint8))
    coco = {"images": [{"id": 7, "file_name": "a.png", "width": 4, "height": 4}],
            "annotations": [{"id": 1, "image_id": 7, "category_id": 3, "area": 4, "segmentation": [[1, 1, 3, 1, 3, 3, 1, 3]]}],
            "categories": [{"id": 3, "name": "railing"}]}
    (tmp_path / "c.json").write_text(json.dumps(coco))
    (sample,) = read_coco_samples(tmp_path / "c.json", tmp_path, class_map=CLASSES)
    image, labels = sample.load()
    assert labels.tolist() == [[0, 0, 0, 0], [0, 2, 2, 0], [0, 2, 2, 0], [0, 0, 0, 0]]
    coco["categories"][0]["name"] = "pier"
    (tmp_path / "c.json").write_text(json.dumps(coco))
    with pytest.raises(ValidationError, match=r"categories \['pier'\] are not in the class map"):
        read_coco_samples(tmp_path / "c.json", tmp_path, class_map=CLASSES)
    (tmp_path / "c.json").write_text("[]")
    with pytest.raises(FileFormatError, match="not a COCO annotation file"):
        read_coco_samples(tmp_path / "c.json", tmp_path, class_map=CLASSES)


def test_crop_flip_covers_both_orientations():
    image = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    labels = np.tile(np.arange(8), (6, 1)).astype(np.int32)
    rng = np.random.default_rng(0)
    flipped = plain = 0
    for _ in range(40):
        im, lab = random_crop_flip(image, labels, crop_px=4, rng=rng)
        assert im.shape == (4, 4, 3) and lab.shape == (4, 4)
        row = lab[0].tolist()
        assert row in ([row[0] + i for i in range(4)], [row[0] - i for i in range(4)])
        # the image crop moves with the label crop
        np.testing.assert_array_equal(im[..., 0] // 3 % 8, lab)
        flipped += row[1] < row[0]
        plain += row[1] > row[0]
    assert flipped > 5 and plain > 5


def test_split_errors():
    with pytest.raises(ValidationError, match="at least 2 labelled images"):
        split_train_val([1], val_fraction=0.2, seed=0)
    with pytest.raises(ValidationError, match=r"val_fraction: expected a value in \[0, 1\)"):
        split_train_val([1, 2], val_fraction=1.0, seed=0)
    assert split_train_val([1], val_fraction=0.0, seed=0) == ([1], [])
