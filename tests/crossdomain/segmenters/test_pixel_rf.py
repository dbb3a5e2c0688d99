"""The pixel random forest: learns a separable scene from scribbles, round-trips through its file."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.segmenters import get_segmenter
from crossdomain.segmenters.pixel_rf import PixelFeatures, PixelRFSegmenter, train_pixel_classifier, training_pixels
from crossdomain.segmenters.tiling import Tiling

CLASSES = ClassMap(("background", "concrete", "vegetation"))


def scene(seed: int, shape=(64, 80)) -> tuple[np.ndarray, np.ndarray]:
    """Grey noisy background, a reddish block and a green textured block at random places."""
    rng = np.random.default_rng(seed)
    H, W = shape
    image = np.clip(rng.normal(90, 12, (H, W, 3)), 0, 255)
    truth = np.zeros((H, W), np.int32)
    y, x = rng.integers(4, H // 2 - 4), rng.integers(4, W // 2 - 4)
    image[y:y + 20, x:x + 20] = np.clip(rng.normal((200, 120, 100), 12, (20, 20, 3)), 0, 255)
    truth[y:y + 20, x:x + 20] = 1
    y, x = rng.integers(H // 2, H - 24), rng.integers(W // 2, W - 24)
    image[y:y + 20, x:x + 20] = np.clip(rng.normal((40, 160, 40), 30, (20, 20, 3)), 0, 255)
    truth[y:y + 20, x:x + 20] = 2
    return image.astype(np.uint8), truth


def scribbles(truth: np.ndarray, seed: int, per_class: int = 60) -> np.ndarray:
    """Label only a few pixels of each class, well inside the regions; the rest is -1."""
    from scipy.ndimage import binary_erosion

    rng = np.random.default_rng(seed)
    labels = np.full(truth.shape, -1, np.int32)
    for c in np.unique(truth):
        inner = np.flatnonzero(binary_erosion(truth == c, iterations=3).ravel())
        pick = rng.choice(inner, size=min(per_class, inner.size), replace=False)
        labels.ravel()[pick] = c
    return labels


@pytest.fixture(scope="module")
def fitted() -> PixelRFSegmenter:
    images, labels = zip(*[scene(s) for s in (0, 1)])
    return train_pixel_classifier(list(images), [scribbles(t, s) for t, s in zip(labels, (0, 1))],
                                  class_map=CLASSES, n_estimators=30)


def test_learns_a_separable_scene_from_scribbles(fitted):
    image, truth = scene(7)                                  # an image it has not seen
    out = fitted.segment(image)
    assert out.labels.shape == truth.shape and out.labels.dtype == np.int32
    accuracy = float((out.labels == truth).mean())
    assert accuracy > 0.95, accuracy
    assert out.confidence.dtype == np.float32 and 0 <= out.confidence.min() and out.confidence.max() <= 1


def test_file_round_trip_gives_identical_output(fitted, tmp_path):
    path = fitted.save(tmp_path / "rf.joblib")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rf.joblib"]       # no partial file left
    loaded = get_segmenter(f"pixel-rf:{path}")
    image, _ = scene(8)
    a, b = fitted.segment(image), loaded.segment(image)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    assert loaded.class_map.names == CLASSES.names and loaded.features == fitted.features


def test_scores_and_tiles(fitted):
    image, truth = scene(9, shape=(90, 120))
    whole = PixelRFSegmenter(fitted.classifier, class_map=CLASSES, return_scores=True).segment(image)
    assert whole.scores.shape == (3, 90, 120)
    np.testing.assert_allclose(whole.scores.sum(axis=0), 1.0, atol=1e-5)
    tiled = PixelRFSegmenter(fitted.classifier, class_map=CLASSES, tiling=Tiling(max_side_px=64, tile_px=64, overlap_px=16)).segment(image)
    assert float((tiled.labels == truth).mean()) > 0.95


def test_classes_never_seen_get_zero_probability():
    image, truth = scene(3)
    labels = np.where(truth == 2, -1, truth)                     # no vegetation labelled
    rf = train_pixel_classifier([image], [labels], class_map=CLASSES, n_estimators=5)
    rf.return_scores = True
    out = rf.segment(image)
    assert out.scores.shape == (3, *truth.shape) and not out.scores[2].any()


@pytest.mark.parametrize("content", [b"plain text, not a model", pickle.dumps({"a": 1}), pickle.dumps([1, 2])])
def test_loading_a_file_of_the_wrong_kind(tmp_path, content):
    path = tmp_path / "model.joblib"
    path.write_bytes(content)
    with pytest.raises(FileFormatError, match=rf"{path}: not a pixel-rf model file"):
        PixelRFSegmenter.load(path)


def test_loading_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such pixel-rf model file"):
        get_segmenter(f"pixel-rf:{tmp_path / 'none.joblib'}")


def test_training_input_errors():
    image, truth = scene(0)
    with pytest.raises(ValidationError, match="no labelled pixel"):
        train_pixel_classifier([image], [np.full(truth.shape, -1)], class_map=CLASSES)
    with pytest.raises(ValidationError, match=r"label_images\[0\]: labels 0..3 outside -1..2"):
        train_pixel_classifier([image], [truth + (truth == 2)], class_map=CLASSES)
    with pytest.raises(ValidationError, match=r"label_images\[0\]: expected \(64, 80\) integers"):
        train_pixel_classifier([image], [truth[:10]], class_map=CLASSES)
    with pytest.raises(ValidationError, match="expected one per image"):
        train_pixel_classifier([image, image], [truth], class_map=CLASSES)
    with pytest.raises(ValidationError, match="device"):
        PixelRFSegmenter.__init__(object.__new__(PixelRFSegmenter), _FakeForest(), class_map=CLASSES, device="cuda")


class _FakeForest:
    classes_ = np.array([0, 1])

    def predict_proba(self, X):  # pragma: no cover - never called
        raise AssertionError


def test_training_pixels_balance_and_cap():
    a = np.array([[0, 0, 0, 1], [-1, 0, 0, 0]])
    b = np.array([[1, 1, -1, 0]])
    picks = training_pixels([a, b], max_pixels_per_class=2, seed=0)
    chosen = np.concatenate([a.ravel()[picks[0]], b.ravel()[picks[1]]])
    assert sorted(chosen.tolist()) == [0, 0, 1, 1]


def test_feature_settings_are_validated():
    with pytest.raises(ValidationError, match="sigma_max_px"):
        PixelFeatures(sigma_min_px=4, sigma_max_px=2)
    assert PixelFeatures(texture=False, edges=False, num_sigma=2).compute(np.zeros((4, 4, 3), np.uint8)).shape == (4, 4, 6)
