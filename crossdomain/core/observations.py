"""Which images observed each point of a cloud: SfM tracks, the ``.vis`` file of an MVS fusion."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError


@dataclass(frozen=True, eq=False)
class Observations:
    """Per-point lists of observing images, stored as CSR over the points.

    Attributes
    ----------
    image_names : (I,) names of the images, as the views name them (the COLMAP image name).
    indptr : (N + 1,) int64; the images of point ``i`` are ``image_index[indptr[i]:indptr[i + 1]]``.
    image_index : (M,) int32 indices into ``image_names``.
    kind : ``"tracks"`` (SfM: every observation a feature match) or ``"vis"`` (MVS fusion:
        the images whose depth maps were fused into the point).

    Examples
    --------
    >>> obs = Observations.from_lists(["a.jpg", "b.jpg"], [[0], [0, 1], []], kind="tracks")
    >>> obs.points_of("a.jpg").tolist(), obs.points_of("b.jpg").tolist(), obs.points_of("c.jpg").tolist()
    ([0, 1], [1], [])
    >>> obs.track_length().tolist()
    [1, 2, 0]
    """

    image_names: tuple[str, ...]
    indptr: np.ndarray
    image_index: np.ndarray
    kind: str = "tracks"
    _by_image: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        indptr = np.ascontiguousarray(self.indptr, dtype=np.int64)
        index = np.ascontiguousarray(self.image_index, dtype=np.int32)
        object.__setattr__(self, "image_names", tuple(str(n) for n in self.image_names))
        object.__setattr__(self, "indptr", indptr)
        object.__setattr__(self, "image_index", index)
        if self.kind not in ("tracks", "vis"):
            raise ValidationError(f"kind: expected 'tracks' or 'vis', got {self.kind!r}")
        if indptr.ndim != 1 or indptr.size < 1 or indptr[0] != 0 or indptr[-1] != index.size or (np.diff(indptr) < 0).any():
            raise ValidationError(f"indptr: expected a non-decreasing (N + 1,) array from 0 to {index.size}")
        if index.size and (index.min() < 0 or index.max() >= len(self.image_names)):
            raise ValidationError(f"image_index: values must lie in 0..{len(self.image_names) - 1}, "
                                  f"got {index.min()}..{index.max()}")

    @classmethod
    def from_lists(cls, image_names, per_point, *, kind: str = "tracks") -> "Observations":
        """From one list of image indices per point."""
        lengths = np.array([len(p) for p in per_point], np.int64)
        indptr = np.concatenate([[0], np.cumsum(lengths)])
        flat = np.concatenate([np.asarray(p, np.int64) for p in per_point]) if len(per_point) else np.zeros(0)
        return cls(tuple(image_names), indptr, flat.astype(np.int32), kind)

    @property
    def num_points(self) -> int:
        return int(self.indptr.size - 1)

    def track_length(self) -> np.ndarray:
        """(N,) int32 number of observing images per point."""
        return np.diff(self.indptr).astype(np.int32)

    def points_of(self, image_name: str) -> np.ndarray:
        """(K,) int64 sorted rows of the points that image ``image_name`` observed (empty when
        the image is not among ``image_names``)."""
        if not self._by_image:
            rows = np.repeat(np.arange(self.num_points, dtype=np.int64), np.diff(self.indptr))
            order = np.argsort(self.image_index, kind="stable")
            bounds = np.searchsorted(self.image_index[order], np.arange(len(self.image_names) + 1))
            for i, name in enumerate(self.image_names):
                self._by_image[name] = np.sort(rows[order[bounds[i]:bounds[i + 1]]])
        return self._by_image.get(str(image_name), np.zeros(0, np.int64))
