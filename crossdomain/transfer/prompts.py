"""Prompts for promptable segmenters (SAM) from a partly labelled cloud.

A user who labelled a few points of the cloud (or a cloud with instance ids) already knows
where each class is; projected into a photo, those seeds tell SAM where to cut and what each
cut is. For one view:

- the seeds are the labelled points (``seed_labels >= 0``) that the view *sees*: the same
  z-buffer visibility test as the label transfer itself (the coverage rule unless
  ``radius_px`` is set, same depth tolerances, the slope allowance with normals), so a seed
  behind a wall never prompts the wall; their pixels are the labelled point prompts;
- with ``instance_ids``, every instance with at least ``min_box_points`` visible points gives a
  box prompt: the pixel extent of those points, with the majority seed label of the whole
  instance as its class (an instance without labelled points gives no box).

:class:`SeededSegmenter` wraps a promptable segmenter so that
:func:`crossdomain.transfer.labels.transfer_labels` hands it each view's prompts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.segmentation import Segmentation
from crossdomain.core.validation import positive_int
from crossdomain.segmenters.sam import Prompts
from crossdomain.transfer.labels import TransferConfig
from crossdomain.transfer.visibility import view_votes


def _labels(values: Any, n: int, *, name: str) -> np.ndarray:
    a = np.asarray(values)
    if a.shape != (n,) or not (np.issubdtype(a.dtype, np.integer) or (np.issubdtype(a.dtype, np.floating) and np.isfinite(a).all()
                                                                        and (a == np.round(a)).all())):
        raise ValidationError(f"{name}: expected ({n},) integers aligned with the points, got shape {a.shape} {a.dtype}")
    return a.astype(np.int64)


def view_prompts(camera: Any, cam_from_world: Any, points_in_world: np.ndarray, seed_labels: np.ndarray, *,
                 instance_ids: np.ndarray | None = None, normals: np.ndarray | None = None,
                 config: TransferConfig = TransferConfig(), min_box_points: int = 5) -> Prompts:
    """The labelled prompts one view gets from the seeds it sees (see the module docstring).

    Parameters
    ----------
    camera, cam_from_world : the view.
    points_in_world : (N, 3) float64, the whole cloud (every point occludes).
    seed_labels : (N,) int class labels, -1 = not labelled.
    instance_ids : (N,) int instance ids, -1 = none; gives box prompts.
    normals : (N, 3) unit normals of the cloud (the visibility test's slope allowance).
    config : the transfer's visibility settings (radius, depth tolerances; z-buffer visibility
        always, the cloud's tracks are not used for prompts).
    min_box_points : visible points an instance needs for a box.

    Returns
    -------
    Prompts in the view's pixels.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=20, height=10, fx=10.0, fy=10.0, cx=9.0, cy=4.0)
    >>> xyz = np.array([[0.0, 0.0, 2.0], [0.4, 0.2, 2.0], [0.0, 0.0, 4.0]])   # the last is hidden
    >>> p = view_prompts(cam, Rigid3.identity(), xyz, np.array([1, 2, 2]), config=TransferConfig(radius_px=1))
    >>> p.points_px.tolist(), p.point_labels.tolist()
    ([[9.0, 4.0], [11.0, 5.0]], [1, 2])
    """
    from crossdomain.geometry import project_points

    n = len(points_in_world)
    seeds = _labels(seed_labels, n, name="seed_labels")
    positive_int(min_box_points, name="min_box_points")
    blank = np.zeros((camera.height, camera.width), np.int32)
    seen = view_votes(camera, cam_from_world, points_in_world, blank, radius_px=config.radius_px,
                      max_radius_px=config.max_radius_px, abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol,
                      normals=normals).point_index
    proj = project_points(camera, cam_from_world, points_in_world[seen])
    xy = np.stack([proj.cols, proj.rows], axis=1).astype(np.float64)
    labelled = seeds[seen] >= 0
    boxes, box_labels = [], []
    if instance_ids is not None:
        ids = _labels(instance_ids, n, name="instance_ids")
        seen_ids = ids[seen]
        for inst in np.unique(seen_ids[seen_ids >= 0]):
            members = seen_ids == inst
            votes = seeds[(ids == inst) & (seeds >= 0)]
            if members.sum() < min_box_points or votes.size == 0:
                continue
            pts = xy[members]
            boxes.append([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])
            box_labels.append(int(np.argmax(np.bincount(votes))))
    return Prompts(points_px=xy[labelled], point_labels=seeds[seen][labelled], boxes_px=np.reshape(boxes, (-1, 4)),
                   box_labels=np.asarray(box_labels, np.int32))


class SeededSegmenter:
    """A promptable segmenter (:class:`~crossdomain.segmenters.sam.SAMSegmenter`) that makes each
    view's prompts from labelled seeds of the cloud; pass it to ``transfer_labels``.

    Parameters
    ----------
    segmenter : has ``class_map`` and ``segment(image_rgb, prompts)``.
    points_in_world : (N, 3) float64, the cloud being labelled.
    seed_labels : (N,) int labels of the seed points (classes of ``segmenter.class_map``),
        -1 = not labelled.
    instance_ids : (N,) int instance ids (-1 = none): box prompts.
    normals : (N, 3) unit normals of the cloud (visibility's slope allowance).
    config : the transfer's visibility settings (use the same as the transfer's).

    Examples
    --------
    A stand-in for SAM that gives each prompted column the prompt's class; two seeds label the
    unlabelled point 3 that shares a column with seed 1 (point 2 is hidden behind seed 0):

    >>> from crossdomain.core import ClassMap, PinholeCamera, PointCloud, Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> from crossdomain.transfer.labels import transfer_labels
    >>> class ColumnPainter:
    ...     class_map = ClassMap(("background", "deck", "rail"))
    ...     def segment(self, image_rgb, prompts):
    ...         labels = np.full(image_rgb.shape[:2], -1, np.int32)
    ...         for (x, _), c in zip(prompts.points_px.astype(int), prompts.point_labels):
    ...             labels[:, x] = c
    ...         return Segmentation(labels=labels)
    >>> view = RigView("a.png", PinholeCamera(width=20, height=10, fx=10.0, fy=10.0, cx=9.0, cy=4.0), Rigid3.identity())
    >>> xyz = np.array([[0.0, 0.0, 2.0], [0.4, 0.2, 2.0], [0.0, 0.0, 4.0], [0.4, -0.2, 2.0]])
    >>> config = TransferConfig(radius_px=1)
    >>> seeded = SeededSegmenter(ColumnPainter(), xyz, np.array([1, 2, -1, -1]), config=config)
    >>> seeded.prompts_for(view).points_px.tolist()
    [[9.0, 4.0], [11.0, 5.0]]
    >>> result = transfer_labels(PointCloud(xyz), [view], seeded, images={"a.png": np.zeros((10, 20, 3), np.uint8)},
    ...                          config=config, progress=False)
    >>> result.cloud.fields["labels"].tolist()
    [1, 2, -1, 2]
    """

    def __init__(self, segmenter: Any, points_in_world: np.ndarray, seed_labels: np.ndarray, *,
                 instance_ids: np.ndarray | None = None, normals: np.ndarray | None = None,
                 config: TransferConfig = TransferConfig()) -> None:
        points = np.asarray(points_in_world, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValidationError(f"points_in_world: expected (N, 3), got {points.shape}")
        seeds = _labels(seed_labels, len(points), name="seed_labels")
        C = len(segmenter.class_map)
        if seeds.size and (seeds.min() < -1 or seeds.max() >= C):
            raise ValidationError(f"seed_labels: expected -1 (not labelled) or a class 0..{C - 1} of "
                                  f"{list(segmenter.class_map.names)}, got values {int(seeds.min())}..{int(seeds.max())}")
        if not (seeds >= 0).any():
            raise ValidationError("seed_labels: no labelled point (all -1): SAM needs seeds to prompt and classify its masks")
        self.segmenter = segmenter
        self.points = points
        self.seed_labels = seeds
        self.instance_ids = None if instance_ids is None else _labels(instance_ids, len(points), name="instance_ids")
        self.normals = normals
        self.config = config
        self.class_map = segmenter.class_map
        self.device = getattr(segmenter, "device", "cpu")
        self.name = getattr(segmenter, "name", type(segmenter).__name__)

    def prompts_for(self, view: Any) -> Prompts:
        """The prompts of ``view`` (an object with ``camera`` and ``cam_from_world``)."""
        return view_prompts(view.camera, view.cam_from_world, self.points, self.seed_labels,
                            instance_ids=self.instance_ids, normals=self.normals, config=self.config)

    def segment_view(self, view: Any, image_rgb: np.ndarray) -> Segmentation:
        """Segment the photo of ``view`` with the prompts of its seeds."""
        return self.segmenter.segment(image_rgb, self.prompts_for(view))

    def segment(self, image_rgb: np.ndarray) -> Segmentation:
        raise ValidationError(f"{self.name}: prompts come from a view's camera and pose; use segment_view(view, image)")
