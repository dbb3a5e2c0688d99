"""A trainable pixel classifier with no deep network (the ``pixel-rf:MODEL_FILE`` SPEC).

Per-pixel features from :func:`skimage.feature.multiscale_basic_features` (Gaussian-smoothed
intensity, gradient magnitude and Hessian eigenvalues of each RGB channel over a range of
scales) feed a :class:`sklearn.ensemble.RandomForestClassifier`: the scikit-image "trainable
segmentation" recipe. It learns from a few labelled images or scribbles (label -1 = not
labelled, ignored), the case of a small amount of image training data. Large photos are
tiled like the networks' (:mod:`crossdomain.segmenters.tiling`; features are computed per tile).

Model files are joblib pickles holding the forest, its class map and feature settings. Loading
a pickle runs code from it: load only model files you made or trust.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive, positive_int
from crossdomain.io.atomic import write_atomic
from crossdomain.segmenters.base import BaseSegmenter, as_image, cpu_only
from crossdomain.segmenters.tiling import Tiling, segment_tiled

FORMAT = "crossdomain.pixel-rf"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PixelFeatures:
    """Settings of :func:`skimage.feature.multiscale_basic_features` (sigmas in pixels).

    Examples
    --------
    >>> PixelFeatures().compute(np.zeros((8, 8, 3), np.uint8)).shape
    (8, 8, 60)
    """

    sigma_min_px: float = 1.0
    sigma_max_px: float = 16.0
    num_sigma: int | None = None
    intensity: bool = True
    edges: bool = True
    texture: bool = True

    def __post_init__(self) -> None:
        positive(self.sigma_min_px, name="sigma_min_px")
        if positive(self.sigma_max_px, name="sigma_max_px") < self.sigma_min_px:
            raise ValidationError(f"sigma_max_px: expected >= sigma_min_px = {self.sigma_min_px}, got {self.sigma_max_px}")
        if self.num_sigma is not None:
            positive_int(self.num_sigma, name="num_sigma")
        if not (self.intensity or self.edges or self.texture):
            raise ValidationError("PixelFeatures: at least one of intensity, edges, texture must be on")

    def compute(self, image_rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W, F) float32 features."""
        from skimage.feature import multiscale_basic_features

        return multiscale_basic_features(
            image_rgb, intensity=self.intensity, edges=self.edges, texture=self.texture,
            sigma_min=self.sigma_min_px, sigma_max=self.sigma_max_px, num_sigma=self.num_sigma,
            channel_axis=-1).astype(np.float32, copy=False)


class PixelRFSegmenter(BaseSegmenter):
    """A fitted per-pixel random forest. Build one with :func:`train_pixel_classifier` or :meth:`load`.

    ``segment`` returns labels with the forest's class probability as confidence (or the
    (C, H, W) probabilities with ``return_scores``); classes absent from the training labels
    get probability 0.

    Examples
    --------
    Any fitted scikit-learn classifier of the features will do; here a tree on a 4x6 photo:

    >>> from sklearn.tree import DecisionTreeClassifier
    >>> image = np.zeros((4, 6, 3), np.uint8); image[:, 3:] = 255
    >>> features = PixelFeatures(sigma_max_px=2.0)
    >>> X = features.compute(image).reshape(24, -1)
    >>> tree = DecisionTreeClassifier(random_state=0).fit(X, np.arange(24) % 6 >= 3)
    >>> seg = PixelRFSegmenter(tree, class_map=ClassMap(("background", "white")), features=features)
    >>> seg.segment(image).labels[0].tolist()
    [0, 0, 0, 1, 1, 1]
    >>> import tempfile
    >>> path = seg.save(Path(tempfile.mkdtemp()) / "white.joblib")
    >>> PixelRFSegmenter.load(path).predict_scores(image[None]).shape
    (1, 2, 4, 6)
    """

    def __init__(self, classifier: Any, *, class_map: ClassMap, features: PixelFeatures = PixelFeatures(),
                 tiling: Tiling = Tiling(max_side_px=1024, tile_px=512, overlap_px=32),
                 return_scores: bool = False, device: str = "cpu") -> None:
        if not callable(getattr(classifier, "predict_proba", None)) or not hasattr(classifier, "classes_"):
            raise ValidationError(f"classifier: expected a fitted scikit-learn classifier, got {type(classifier).__name__}")
        classes = np.asarray(classifier.classes_)
        if classes.size == 0 or classes.min() < 0 or classes.max() >= len(class_map):
            raise ValidationError(f"classifier: its classes {classes.tolist()} do not fit the class map's 0..{len(class_map) - 1}")
        self.classifier = classifier
        self.class_map = class_map
        self.features = features
        self.tiling = tiling
        self.return_scores = bool(return_scores)
        self.device = cpu_only(device, kind="pixel-rf")
        self.name = "pixel-rf"
        self._columns = classes.astype(np.int64)

    def predict_scores(self, tiles_rgb: np.ndarray) -> np.ndarray:
        """(B, h, w, 3) uint8 -> (B, C, h, w) float32 class probabilities."""
        B, h, w = tiles_rgb.shape[:3]
        out = np.zeros((B, len(self.class_map), h, w), dtype=np.float32)
        for b in range(B):
            feats = self.features.compute(tiles_rgb[b])
            proba = self.classifier.predict_proba(feats.reshape(h * w, -1))
            out[b, self._columns] = proba.T.reshape(len(self._columns), h, w)
        return out

    #: What :class:`~crossdomain.segmenters.classes.RemappedSegmenter` merges before the argmax.
    tile_scores = predict_scores

    def _segment(self, image_rgb: np.ndarray) -> Segmentation:
        return segment_tiled(image_rgb, self.predict_scores, num_classes=len(self.class_map), tiling=self.tiling,
                             batch_size=1, return_scores=self.return_scores)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model to ``path`` (joblib, compressed) atomically."""
        import joblib
        import sklearn

        payload = {
            "format": FORMAT, "version": FORMAT_VERSION, "class_map": self.class_map.to_dict(),
            "features": asdict(self.features), "classifier": self.classifier, "sklearn_version": sklearn.__version__,
        }
        return write_atomic(Path(path), lambda tmp: joblib.dump(payload, tmp, compress=3))

    @classmethod
    def load(cls, path: str | os.PathLike, *, tiling: Tiling = Tiling(max_side_px=1024, tile_px=512, overlap_px=32),
             return_scores: bool = False, device: str = "cpu") -> "PixelRFSegmenter":
        """Read a model written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            No such file.
        FileFormatError
            Not a pixel-rf model file (another pickle, a torch file, garbage, a newer version).
        """
        import joblib

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such pixel-rf model file")
        try:
            payload = joblib.load(p)
        except Exception as exc:  # joblib/pickle raise many types on foreign bytes
            raise FileFormatError(f"{p}: not a pixel-rf model file (joblib cannot read it: {type(exc).__name__})") from None
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            raise FileFormatError(f"{p}: not a pixel-rf model file (a {type(payload).__name__} without format {FORMAT!r})")
        if int(payload.get("version", 0)) > FORMAT_VERSION:
            raise FileFormatError(f"{p}: pixel-rf model format version {payload['version']} is newer than this toolkit's {FORMAT_VERSION}")
        try:
            return cls(payload["classifier"], class_map=ClassMap.from_dict(payload["class_map"]),
                       features=PixelFeatures(**payload["features"]), tiling=tiling,
                       return_scores=return_scores, device=device)
        except (KeyError, TypeError, ValidationError) as exc:
            raise FileFormatError(f"{p}: damaged pixel-rf model file ({exc})") from None


def training_pixels(label_images: Sequence[np.ndarray], *, max_pixels_per_class: int, seed: int) -> list[np.ndarray]:
    """Flat indices of the labelled pixels kept per image: at most ``max_pixels_per_class`` of
    each class over all images, drawn uniformly without replacement.

    Examples
    --------
    Class 0 has 5 labelled pixels over the two images, class 1 has 3: two of each are kept.

    >>> labels = [np.array([[0, 0, 0, 1], [-1, -1, 1, 1]]), np.array([[0, 0, 2]])]
    >>> [p.tolist() for p in training_pixels(labels, max_pixels_per_class=2, seed=0)]
    [[3, 7], [0, 1, 2]]
    """
    rng = np.random.default_rng(seed)
    flat = [np.asarray(lab).ravel() for lab in label_images]
    offsets = np.cumsum([0] + [f.size for f in flat])
    allv = np.concatenate(flat)
    chosen = []
    for c in np.unique(allv[allv >= 0]):
        idx = np.flatnonzero(allv == c)
        if idx.size > max_pixels_per_class:
            idx = rng.choice(idx, size=max_pixels_per_class, replace=False)
        chosen.append(idx)
    pick = np.sort(np.concatenate(chosen)) if chosen else np.zeros(0, np.int64)
    return [pick[(pick >= offsets[i]) & (pick < offsets[i + 1])] - offsets[i] for i in range(len(flat))]


def train_pixel_classifier(images_rgb: Sequence[np.ndarray], label_images: Sequence[np.ndarray], *, class_map: ClassMap,
                           features: PixelFeatures = PixelFeatures(), n_estimators: int = 50, max_depth: int | None = 10,
                           max_pixels_per_class: int = 20000, seed: int = 0, n_jobs: int | None = None) -> PixelRFSegmenter:
    """Fit a pixel random forest on labelled images or scribbles.

    Parameters
    ----------
    images_rgb : K images, each (H_k, W_k, 3) uint8 RGB.
    label_images : K label images, each (H_k, W_k) int, -1 where not labelled (scribbles label
        only a few strokes), else a class of ``class_map``.
    class_map : the classes the labels stand for.
    features : feature settings, stored in the model.
    n_estimators, max_depth : of the forest (defaults: scikit-image's trainable-segmentation
        example).
    max_pixels_per_class : labelled pixels used per class, drawn at random (keeps fitting fast
        and classes balanced when one dominates the labels).
    seed : seeds the pixel draw and the forest.
    n_jobs : scikit-learn workers for fitting and predicting (None: one).

    Returns
    -------
    PixelRFSegmenter

    Raises
    ------
    ValidationError
        Different numbers of images and label images, mismatched sizes, labels outside
        -1..C-1, or no labelled pixel.

    Examples
    --------
    >>> image = np.zeros((16, 16, 3), np.uint8); image[:, 8:] = 255
    >>> labels = np.full((16, 16), -1); labels[:, :2] = 0; labels[:, -2:] = 1
    >>> rf = train_pixel_classifier([image], [labels], class_map=ClassMap(("background", "white")), n_estimators=5)
    >>> rf.segment(image).labels[0].tolist()
    [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1]
    """
    from sklearn.ensemble import RandomForestClassifier

    if len(images_rgb) != len(label_images):
        raise ValidationError(f"label_images: expected one per image ({len(images_rgb)}), got {len(label_images)}")
    if not images_rgb:
        raise ValidationError("images_rgb: expected at least one image, got none")
    images = [as_image(im, name=f"images_rgb[{i}]") for i, im in enumerate(images_rgb)]
    labels = []
    for i, (im, lab) in enumerate(zip(images, label_images)):
        lab = np.asarray(lab)
        if lab.shape != im.shape[:2] or not np.issubdtype(lab.dtype, np.integer):
            raise ValidationError(f"label_images[{i}]: expected ({im.shape[0]}, {im.shape[1]}) integers like its image, got shape {lab.shape} {lab.dtype}")
        if lab.min() < -1 or lab.max() >= len(class_map):
            raise ValidationError(f"label_images[{i}]: labels {lab.min()}..{lab.max()} outside -1..{len(class_map) - 1} of the class map")
        labels.append(lab)
    picks = training_pixels(labels, max_pixels_per_class=positive_int(max_pixels_per_class, name="max_pixels_per_class"), seed=seed)
    if sum(p.size for p in picks) == 0:
        raise ValidationError("label_images: no labelled pixel (every label is -1)")
    X, y = [], []
    for im, lab, pick in zip(images, labels, picks):
        if pick.size:
            feats = features.compute(im)
            X.append(feats.reshape(-1, feats.shape[-1])[pick])
            y.append(lab.ravel()[pick])
    clf = RandomForestClassifier(n_estimators=positive_int(n_estimators, name="n_estimators"), max_depth=max_depth,
                                 random_state=seed, n_jobs=n_jobs)
    clf.fit(np.concatenate(X), np.concatenate(y).astype(np.int64))
    return PixelRFSegmenter(clf, class_map=class_map, features=features)
