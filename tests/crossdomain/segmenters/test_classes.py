"""Class maps of segmenters: files, torchvision names, remapping of labels, scores and instances."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.segmentation import InstanceMask, Segmentation
from crossdomain.segmenters.classes import ClassRemap, RemappedSegmenter, load_class_map
from crossdomain.segmenters.callable import CallableSegmenter

COCO_LIKE = ClassMap(("background", "person", "bicycle", "car", "truck"))
MINE = ClassMap(("background", "vehicle", "person"))


def test_by_name_with_mapping_and_same_names():
    remap = ClassRemap.by_name(COCO_LIKE, MINE, {"car": "vehicle", "truck": "vehicle"})
    assert remap.lut.tolist() == [0, 2, 0, 1, 1]           # person by its own name, bicycle -> background


def test_scores_are_summed_per_target_class():
    remap = ClassRemap.by_name(COCO_LIKE, MINE, {"car": "vehicle", "truck": "vehicle"})
    scores = np.random.default_rng(0).dirichlet(np.ones(5), size=(3, 4)).transpose(2, 0, 1).astype(np.float32)
    out = remap.scores(scores)
    assert out.shape == (3, 3, 4) and out.dtype == np.float32
    np.testing.assert_allclose(out[0], scores[0] + scores[2], rtol=1e-6)
    np.testing.assert_allclose(out[1], scores[3] + scores[4], rtol=1e-6)
    np.testing.assert_allclose(out[2], scores[1], rtol=1e-6)
    np.testing.assert_allclose(out.sum(axis=0), 1.0, atol=1e-5)


def test_segmentation_remap_drops_background_instances():
    remap = ClassRemap.by_name(COCO_LIKE, MINE, {"car": "vehicle"})
    mask = np.ones((1, 2), bool)
    seg = Segmentation(labels=np.array([[-1, 3]]), confidence=np.array([[0.0, 0.7]], np.float32),
                       instances=[InstanceMask(mask, 3, 0.9), InstanceMask(mask, 2, 0.8)])
    out = remap.segmentation(seg)
    assert out.labels.tolist() == [[-1, 1]] and out.confidence.tolist()[0][1] == pytest.approx(0.7)
    assert [(m.label, m.score) for m in out.instances] == [(1, pytest.approx(0.9))]


def test_remapped_segmenter_checks_its_source():
    inner = CallableSegmenter(lambda im: np.zeros(im.shape[:2], np.int32), class_map=MINE)
    with pytest.raises(ValidationError, match="are not the segmenter's"):
        RemappedSegmenter(inner, ClassRemap.by_name(COCO_LIKE, MINE))


def test_load_class_map_forms(tmp_path):
    (tmp_path / "a.txt").write_text("# classes\nbackground\n\ndeck\n railing \n")
    assert load_class_map(tmp_path / "a.txt").names == ("background", "deck", "railing")
    (tmp_path / "b.json").write_text('["background", "deck"]')
    assert load_class_map(tmp_path / "b.json").names == ("background", "deck")
    cm = ClassMap(("background", "deck"), asprs_codes=(1, 17))
    (tmp_path / "c.json").write_text(__import__("json").dumps(dict(cm.to_dict(), model="fcn_resnet50")))
    assert load_class_map(tmp_path / "c.json").asprs_codes == (1, 17)


def test_load_class_map_errors(tmp_path):
    (tmp_path / "dup.txt").write_text("background\ndeck\ndeck\n")
    with pytest.raises(FileFormatError, match="dup.txt: not a class map .*unique"):
        load_class_map(tmp_path / "dup.txt")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(FileFormatError, match="bad.json: not a class map"):
        load_class_map(tmp_path / "bad.json")
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(FileFormatError, match="at least one class"):
        load_class_map(tmp_path / "empty.txt")
    (tmp_path / "c.yaml").write_text("x")
    with pytest.raises(UnsupportedFormatError, match="expected .txt or .json"):
        load_class_map(tmp_path / "c.yaml")
    with pytest.raises(FileNotFoundError):
        load_class_map(tmp_path / "none.txt")
