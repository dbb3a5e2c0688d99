"""The output of a segmenter for one image."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError


@dataclass(frozen=True)
class InstanceMask:
    """One instance: a (H, W) bool mask, its class label and the detector's score in [0, 1].

    Examples
    --------
    >>> m = InstanceMask(mask=np.array([[True, False, False], [True, True, False]]), label=2, score=0.9)
    >>> int(m.mask.sum()), m.label, m.score
    (3, 2, 0.9)
    """

    mask: np.ndarray
    label: int
    score: float = 1.0


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Per-pixel result of a segmenter for one (H, W) image.

    Exactly one of ``scores`` (C, H, W) float32 class scores (probabilities when the segmenter
    says so) or ``labels`` (H, W) int32 (-1 = no decision) is required; ``confidence`` (H, W)
    float32 in [0, 1] may come with ``labels``. ``instances`` holds the masks of instance
    segmenters.

    Examples
    --------
    >>> s = Segmentation(scores=np.array([[[0.2]], [[0.8]]], dtype=np.float32))
    >>> s.label_image().tolist(), s.confidence_image().tolist()
    ([[1]], [[0.800000011920929]])
    """

    scores: np.ndarray | None = None
    labels: np.ndarray | None = None
    confidence: np.ndarray | None = None
    instances: list[InstanceMask] = field(default_factory=list)

    def __post_init__(self) -> None:
        if (self.scores is None) == (self.labels is None):
            raise ValidationError("Segmentation: give exactly one of scores (C, H, W) or labels (H, W)")
        if self.scores is not None and np.ndim(self.scores) != 3:
            raise ValidationError(f"scores: expected shape (C, H, W), got {np.shape(self.scores)}")
        if self.labels is not None and np.ndim(self.labels) != 2:
            raise ValidationError(f"labels: expected shape (H, W), got {np.shape(self.labels)}")
        if self.confidence is not None and np.shape(self.confidence) != self.shape:
            raise ValidationError(f"confidence: expected shape {self.shape}, got {np.shape(self.confidence)}")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return tuple(np.shape(self.scores)[1:] if self.scores is not None else np.shape(self.labels))  # type: ignore[return-value]

    def label_image(self) -> np.ndarray:
        """(H, W) int32 labels (argmax of the scores when only scores are held)."""
        if self.labels is not None:
            return np.asarray(self.labels, dtype=np.int32)
        return np.argmax(self.scores, axis=0).astype(np.int32)

    def confidence_image(self) -> np.ndarray:
        """(H, W) float32 confidence: the given one, the top score, or 1 where labelled."""
        if self.confidence is not None:
            return np.asarray(self.confidence, dtype=np.float32)
        if self.scores is not None:
            return np.max(self.scores, axis=0).astype(np.float32)
        return (np.asarray(self.labels) >= 0).astype(np.float32)
