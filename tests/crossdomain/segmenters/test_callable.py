"""python:module:callable and the wrapper for any callable; outputs checked against the class map."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.segmenters import get_segmenter
from crossdomain.segmenters.callable import CallableSegmenter, as_segmentation

IMAGE = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
TWO = ClassMap(("background", "bright"))


@pytest.fixture
def module_file(tmp_path):
    path = tmp_path / "my_segmenters.py"
    path.write_text(textwrap.dedent("""
        import numpy as np
        from crossdomain.core.classmap import ClassMap

        def threshold(image):
            return (image[..., 0] > 8).astype(np.int32)
        threshold.class_map = ClassMap(("background", "bright"))

        def too_many(image):
            return np.full(image.shape[:2], 5, np.int32)

        def scores(image):
            p = image[..., 0].astype(np.float32) / 255
            return np.stack([1 - p, p])

        def wrong_size(image):
            return np.zeros((1, 1), np.int32)

        class Mine:
            class_map = ClassMap(("background", "all"))
            def segment(self, image):
                return np.ones(image.shape[:2], np.int32)

        def factory():
            return Mine()

        instance = Mine()
    """))
    return path


def test_function_with_class_map_attribute(module_file):
    seg = get_segmenter(f"python:{module_file}:threshold")
    out = seg.segment(IMAGE)
    assert out.labels.tolist() == [[0, 0, 0], [1, 1, 1]] and seg.class_map.names == TWO.names


def test_labels_outside_the_class_map_are_an_error(module_file):
    seg = get_segmenter(f"python:{module_file}:too_many", class_map=TWO)
    with pytest.raises(ValidationError, match=rf"python:{module_file}:too_many: returned labels 5..5, outside its class map's -1..1"):
        seg.segment(IMAGE)


def test_scores_wrong_sizes_and_class_counts(module_file):
    out = get_segmenter(f"python:{module_file}:scores", class_map=TWO).segment(IMAGE)
    assert out.scores.shape == (2, 2, 3) and out.scores.dtype == np.float32
    with pytest.raises(ValidationError, match=r"returned scores for 2 classes, its class map has 3"):
        get_segmenter(f"python:{module_file}:scores", class_map=ClassMap(("a", "b", "c"))).segment(IMAGE)
    with pytest.raises(ValidationError, match=r"returned a segmentation of \(H, W\) = \(1, 1\), expected the image's \(2, 3\)"):
        get_segmenter(f"python:{module_file}:wrong_size", class_map=TWO).segment(IMAGE)


@pytest.mark.parametrize("attr", ["Mine", "factory", "instance"])
def test_objects_classes_and_factories(module_file, attr):
    seg = get_segmenter(f"python:{module_file}:{attr}")
    assert seg.class_map.names == ("background", "all")
    assert seg.segment(IMAGE).labels.tolist() == [[1, 1, 1], [1, 1, 1]]
    assert [s.labels.shape for s in seg.segment_batch([IMAGE, IMAGE[:1]])] == [(2, 3), (1, 3)]


def test_python_spec_errors(module_file):
    with pytest.raises(ValidationError, match="needs a class map"):
        get_segmenter(f"python:{module_file}:too_many")
    with pytest.raises(ValidationError, match="has no attribute 'nothing'"):
        get_segmenter(f"python:{module_file}:nothing")
    with pytest.raises(ValidationError, match="cannot import module 'no_such_module_xyz'"):
        get_segmenter("python:no_such_module_xyz:f")
    with pytest.raises(ValidationError, match="expected 'module:callable'"):
        get_segmenter("python:justamodule")
    with pytest.raises(FileNotFoundError, match="no such Python file"):
        get_segmenter("python:/no/such/file.py:f")
    with pytest.raises(ValidationError, match="differs from the segmenter's own"):
        get_segmenter(f"python:{module_file}:instance", class_map=TWO)


def test_importable_module_path():
    seg = get_segmenter("python:numpy:zeros_like", class_map=TWO)
    with pytest.raises(ValidationError, match=r"expected \(H, W\) integer labels, \(C, H, W\) float scores"):
        seg.segment(IMAGE)                        # uint8 (H, W, 3): neither labels nor scores


def test_as_segmentation_forms():
    lab = np.array([[0, 1]])
    assert as_segmentation((lab, np.array([[0.5, 1.0]]))).confidence.tolist() == [[0.5, 1.0]]
    s = Segmentation(labels=lab)
    assert as_segmentation(s) is s
    with pytest.raises(ValidationError):
        as_segmentation(np.zeros((2, 2), np.float32))
    with pytest.raises(ValidationError, match="confidence: expected values in"):
        CallableSegmenter(lambda im: (np.zeros(im.shape[:2], np.int32), np.full(im.shape[:2], 2.0)), class_map=TWO).segment(IMAGE)


def test_bad_images_are_rejected():
    seg = CallableSegmenter(lambda im: np.zeros(im.shape[:2], np.int32), class_map=TWO)
    with pytest.raises(ValidationError, match=r"image_rgb: expected an \(H, W, 3\) uint8 RGB image, got shape \(2, 3, 3\) float64"):
        seg.segment(IMAGE.astype(float))
