"""Labelling a whole cloud with a trained network: overlapping blocks, votes averaged per point.

Blocks of ``block_size_m`` lie on a grid of half that stride (:mod:`crossdomain.learn3d.blocks`),
so a point is seen by four blocks (each block's points split into random subsets of the
network's ``num_points``). Each point's softmax probabilities are averaged over the blocks that
saw it: its label is the class of the highest mean probability and its score that mean
probability. Every point gets a label and a score.

The work streams over block rows: probabilities are kept for the two cell rows under the
current block row only, so memory beyond the coordinates and the (N,) outputs is bounded by a
strip of two cell rows, whatever the size of the cloud. A cloud larger than memory is labelled
tile by tile (:mod:`crossdomain.parallel.predict3d`, ``crossdomain predict3d --tile-size``):
:func:`predict_core` labels the points of one tile, loaded with a halo of one block, on the
whole cloud's block grid and z range, and gives them the labels the whole cloud would (each
block's split into subsets is seeded by its place on the grid).

:class:`PointLabeller` wraps it as the per-scan semantic labeller that the incremental map
calls: ``labels = labeller(points)``, after the paper's per-scan preparation
(:func:`prepare_scan`: a +-15 m crop about the sensor, 0.1 m downsampling).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_points, positive, positive_int
from crossdomain.learn3d.blocks import CellIndex, inference_rows, scene_z_range
from crossdomain.learn3d.config import BlockConfig


@dataclass(eq=False)
class Prediction:
    """Per-point result: ``labels`` (N,) int32 in 0..C-1 and ``score`` (N,) float32 in (0, 1],
    the mean softmax probability of the label over the blocks that saw the point.

    Examples
    --------
    >>> p = Prediction(np.array([0, 2], np.int32), np.array([0.9, 0.5], np.float32))
    >>> p.labels.tolist(), p.score.dtype, float(p.score[1])
    ([0, 2], dtype('float32'), 0.5)
    """

    labels: np.ndarray
    score: np.ndarray


def predict_labels(points: Any, net: Any, *, blocks: BlockConfig, batch_size: int = 8, device: str | None = None,
                   seed: int = 0, progress: bool = False, features: np.ndarray | None = None) -> Prediction:
    """Label every point with a trained network (see the module docstring).

    Parameters
    ----------
    points : (N, 3) float64 coordinates, metres, z up (any frame: survey, scan, map).
    net : a :class:`~crossdomain.learn3d.net.DGPointNet` (put in eval mode here).
    blocks : the block settings the network was trained with.
    batch_size : blocks per forward pass.
    device : where to run; the network's device when None.
    seed : seeds the split of large blocks into subsets.
    progress : tqdm bar over block rows.
    features : (N, F) float32 normalised input features, for a network trained with them
        (:func:`~crossdomain.learn3d.features.feature_matrix`).

    Returns
    -------
    Prediction

    Examples
    --------
    >>> import torch
    >>> from crossdomain.learn3d.config import NetConfig
    >>> from crossdomain.learn3d.net import DGPointNet
    >>> _ = torch.manual_seed(0)
    >>> net = DGPointNet(NetConfig(num_classes=3, k=4).scaled(0.125))
    >>> xyz = np.random.default_rng(0).uniform(0, 20, (500, 3))
    >>> p = predict_labels(xyz, net, blocks=BlockConfig(block_size_m=10.0, num_points=64))
    >>> p.labels.shape, p.labels.dtype, bool(((p.score > 0) & (p.score <= 1)).all())
    ((500,), dtype('int32'), True)
    """
    xyz = as_points(points, name="points")
    origin = xyz[:, :2].min(axis=0) if len(xyz) else np.zeros(2)
    return predict_core(xyz, net, blocks=blocks, grid_origin_xy=origin, z_range=scene_z_range(xyz), core=None,
                        batch_size=batch_size, device=device, seed=seed, progress=progress, features=features)


def predict_core(points: Any, net: Any, *, blocks: BlockConfig, grid_origin_xy: Any, z_range: tuple[float, float],
                 core: np.ndarray | None, batch_size: int = 8, device: str | None = None, seed: int = 0,
                 progress: bool = False, features: np.ndarray | None = None) -> Prediction:
    """Label the ``core`` points of a part of a larger cloud as :func:`predict_labels` labels them
    in the whole cloud.

    Parameters
    ----------
    points : (N, 3) float64, the part: its core points and every point of the cloud within
        ``blocks.halo_m`` (x and y: whole blocks and their height context) of a core point, in
        the cloud's order (any order whose restriction to each cell is the cloud's).
    net, blocks, batch_size, device, seed, progress : as :func:`predict_labels`.
    grid_origin_xy : (2,) float64, the whole cloud's lowest x, y (the block grid's corner).
    z_range : the whole cloud's (lowest, highest) z (:func:`~crossdomain.learn3d.blocks.scene_z_range`),
        used where ``blocks.height_context_m`` is None.
    core : (N,) bool, the points to label (all when None); only blocks holding one are run.
    features : (N, F) float32 input features of ``points`` (as :func:`predict_labels`).

    Returns
    -------
    Prediction
        For every point of ``points``; labels 0 and score 0 where ``core`` is False. Equal to the
        whole cloud's for the core points up to float rounding of the forward passes (batches
        are made of other blocks: scores within 1e-5).

    Examples
    --------
    >>> import torch
    >>> from crossdomain.learn3d.config import NetConfig
    >>> from crossdomain.learn3d.net import DGPointNet
    >>> _ = torch.manual_seed(0)
    >>> net = DGPointNet(NetConfig(num_classes=3, k=4).scaled(0.125))
    >>> blocks = BlockConfig(block_size_m=4.0, num_points=64)
    >>> xyz = np.random.default_rng(0).uniform(0, 20, (2000, 3))
    >>> whole = predict_labels(xyz, net, blocks=blocks)
    >>> near = xyz[:, 0] < 10 + blocks.halo_m             # x < 10 and its halo
    >>> part = predict_core(xyz[near], net, blocks=blocks, grid_origin_xy=xyz[:, :2].min(axis=0),
    ...                     z_range=(xyz[:, 2].min(), xyz[:, 2].max()), core=xyz[near, 0] < 10)
    >>> core = xyz[:, 0] < 10
    >>> bool((part.labels[core[near]] == whole.labels[core]).all())
    True
    """
    import torch
    from tqdm.auto import tqdm

    xyz = as_points(points, name="points")
    positive_int(batch_size, name="batch_size")
    C = int(net.config.num_classes)
    N = len(xyz)
    if core is not None:
        core = np.asarray(core, bool)
        if core.shape != (N,):
            raise ValidationError(f"core: expected ({N},) bool, got shape {core.shape}")
    features = _check_features(features, net, N)
    labels = np.zeros(N, np.int32)
    score = np.zeros(N, np.float32)
    if N == 0:
        return Prediction(labels, score)
    dev = next(net.parameters()).device if device is None else torch.device(device)
    net = net.to(dev).eval()
    counts_aware = bool(getattr(net, "counts_aware", False))  # forward(x, counts=...) of padded blocks
    index = CellIndex.build(xyz, blocks.block_size_m / 2, origin_xy=grid_origin_xy)
    pos_of = np.empty(N, np.int64)  # point -> position in cell order
    pos_of[index.order] = np.arange(N)
    rows = index.shape[0]
    # probabilities of cell rows lo..lo+1 (positions [start, stop) in cell order)
    start, stop = 0, index.row_start(1)
    acc = np.zeros((stop - start, C), np.float32)

    def finish(a: int, b: int) -> None:  # positions [a, b) have all their votes
        if b <= a:
            return
        part = acc[a - start:b - start]
        pts = index.order[a:b]
        labels[pts] = part.argmax(axis=1)
        votes = part.sum(axis=1)  # each vote's probabilities sum to 1; 0 for points outside the core
        score[pts] = np.divide(part.max(axis=1), votes, out=np.zeros_like(votes), where=votes > 0)

    with torch.inference_mode():
        for i, subsets in tqdm(inference_rows(xyz, index, blocks, z_range, seed, core, features), total=rows + 1,
                               desc="predicting", unit="row", disable=not progress, leave=False):
            # the window holds cell rows i and i + 1
            for batch in _batches(subsets, batch_size, distinct=counts_aware):
                for s, p in zip(batch, _probabilities(net, batch, dev, counts_aware)):
                    acc[pos_of[s.points] - start] += p[:len(s.points)]  # a subset holds each point once
            # cell row i is final; slide the window to rows i + 1, i + 2
            done = index.row_start(i + 1)
            finish(start, done)
            new_stop = index.row_start(i + 3)
            acc = np.concatenate([acc[done - start:], np.zeros((new_stop - stop, C), np.float32)])
            start, stop = done, new_stop
    finish(start, stop)
    if core is not None:
        labels[~core] = 0
        score[~core] = 0
    return Prediction(labels, score)


def _probabilities(net: Any, batch: list, dev: Any, counts_aware: bool) -> np.ndarray:
    """(B, rows, C) float32 softmax probabilities of a batch of
    :class:`~crossdomain.learn3d.blocks.BlockSubset`: a network that takes ``counts`` runs on
    their distinct points (rows m, the repeats of a padded one counted), any other on the padded
    blocks (rows P, the distinct points first)."""
    import torch

    if not counts_aware:
        x = torch.from_numpy(np.stack([s.padded() for s in batch])).to(dev)
        return torch.softmax(net(x).float(), dim=-1).cpu().numpy()
    x = torch.from_numpy(np.stack([s.features for s in batch])).to(dev)
    counts = None
    if any(len(s.counts) < s.counts.sum() for s in batch):  # padded: its repeats counted, not run
        counts = torch.from_numpy(np.stack([s.counts for s in batch])).to(dev)
    return torch.softmax(net(x, counts=counts).float(), dim=-1).cpu().numpy()


def _check_features(features: Any, net: Any, n: int) -> np.ndarray | None:
    """``features`` as (n, F) float32 with F the network's input channels beyond geometry."""
    from crossdomain.learn3d.config import IN_CHANNELS

    want = int(getattr(net.config, "in_channels", IN_CHANNELS)) - IN_CHANNELS
    if features is None:
        if want:
            raise ValidationError(f"features: the network reads {want} feature channel(s) beyond geometry; none given")
        return None
    f = np.asarray(features, np.float32)
    if f.shape != (n, want):
        raise ValidationError(f"features: expected ({n}, {want}) for this network, got shape {f.shape}")
    return np.ascontiguousarray(f)


def _batches(subsets: list, batch_size: int, *, distinct: bool = True):
    """Batches of at most ``batch_size`` subsets; with ``distinct``, of subsets of one size (the
    full blocks together, each smaller one alone: it runs on its distinct points)."""
    by_size: dict[int, list] = {}
    for s in subsets:
        by_size.setdefault(len(s.points) if distinct else 0, []).append(s)
    for group in by_size.values():
        for b0 in range(0, len(group), batch_size):
            yield group[b0:b0 + batch_size]


def prepare_scan(points: Any, *, sensor_xy: Any = (0.0, 0.0), crop_m: float | None = 15.0,
                 voxel_m: float | None = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The disaster-site paper's per-scan data preparation: the scan cropped to a square of
    +-``crop_m`` (x and y) about its sensor, then downsampled to one point per cube of
    ``voxel_m`` (the centroid of its points; the cubes are counted from the sensor, so the
    result moves with the scan).

    Parameters
    ----------
    points : (N, 3) float64 metres, z up.
    sensor_xy : (2,) the sensor's x, y in the points' frame (the origin of a scan's own frame).
    crop_m : half side of the crop, metres; None: no crop.
    voxel_m : side of the downsampling cubes, metres; None: no downsampling.

    Returns
    -------
    kept : (M, 3) float64, the points the network labels.
    of_point : (N,) int64, each point's row of ``kept``; -1 outside the crop.

    Examples
    --------
    >>> xyz = np.array([[0.01, 0.0, 0.0], [0.03, 0.02, 0.0], [0.5, 0.0, 0.0], [20.0, 0.0, 0.0]])
    >>> kept, of_point = prepare_scan(xyz)
    >>> kept.round(2).tolist(), of_point.tolist()
    ([[0.02, 0.01, 0.0], [0.5, 0.0, 0.0]], [0, 0, 1, -1])
    """
    xyz = as_points(points, name="points")
    sensor = np.asarray(sensor_xy, np.float64).reshape(-1)[:2]
    if sensor.shape != (2,) or not np.isfinite(sensor).all():
        raise ValidationError(f"sensor_xy: expected two finite numbers, got {sensor_xy!r}")
    inside = np.ones(len(xyz), bool)
    if crop_m is not None:
        positive(crop_m, name="crop_m")
        inside = (np.abs(xyz[:, :2] - sensor) <= crop_m).all(axis=1)
    of_point = np.full(len(xyz), -1, np.int64)
    rows = np.flatnonzero(inside)
    if voxel_m is None:
        of_point[rows] = np.arange(len(rows))
        return xyz[rows], of_point
    positive(voxel_m, name="voxel_m")
    anchor = np.array([sensor[0], sensor[1], 0.0])
    cubes = np.floor((xyz[rows] - anchor) / voxel_m).astype(np.int64)
    _, inverse = np.unique(cubes, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n = np.bincount(inverse).astype(np.float64)
    kept = np.stack([np.bincount(inverse, weights=xyz[rows, a]) / n for a in range(3)], axis=1)
    of_point[rows] = inverse
    return kept, of_point


def cube_means(values: Any, of_point: np.ndarray, num_cubes: int) -> np.ndarray:
    """(num_cubes, F) float32 means of per-point ``values`` (N, F) over the points of each cube
    of :func:`prepare_scan` (``of_point`` (N,), -1 outside the crop: left out).

    How :class:`PointLabeller` gives each cube the input features of its points.

    Examples
    --------
    >>> cube_means(np.array([[1.0], [3.0], [5.0], [7.0]]), np.array([0, 0, 1, -1]), 2).tolist()
    [[2.0], [5.0]]
    """
    v = np.asarray(values, np.float64)
    seen = of_point >= 0
    n = np.bincount(of_point[seen], minlength=num_cubes).astype(np.float64)
    sums = np.stack([np.bincount(of_point[seen], weights=v[seen, a], minlength=num_cubes)
                     for a in range(v.shape[1])], axis=1).reshape(num_cubes, v.shape[1])
    return (sums / np.maximum(n, 1.0)[:, None]).astype(np.float32)


class PointLabeller:
    """A trained 3D network as a per-scan semantic labeller: points in, labels out.

    ``labeller(points) -> labels``: ``points`` (N, 3) float64 metres, z up, in the scan's own
    frame (the sensor at the origin; elsewhere: :meth:`predict`'s ``sensor_xy``), or a
    :class:`~crossdomain.core.pointcloud.PointCloud` holding the fields of the model's input
    features (required when it was trained with ``--features``); ``labels`` (N,) int32 in 0..C-1
    of :attr:`class_map`, every point labelled. :meth:`predict` also gives the score. This is the
    callable the incremental map (``crossdomain.pipelines.incremental``) takes for its per-scan
    labels: ``map.add_scan(points_in_scan, labeller(points_in_scan), world_from_scan)``.

    Each scan is prepared as the disaster-site paper prepares it (:func:`prepare_scan`): cropped
    to +-``crop_m`` about the sensor and downsampled to ``voxel_m`` cubes, each cube at the
    centroid of its points with the mean of their input features (:func:`cube_means`); the
    network labels the cubes on a block grid laid from the crop's corner (a block centred on the
    sensor), each block's height channel over its height context within the crop
    (:attr:`~crossdomain.learn3d.config.BlockConfig.height_context_m`), and every point takes
    its cube's label and score. A point outside the crop takes the label of the nearest labelled
    cube and score 0 (the network did not see it). Points far from the sensor therefore change
    nothing: a scan gets the same labels alone or inside a larger cloud.

    Parameters
    ----------
    weights : a file written by ``crossdomain train3d`` / :func:`~crossdomain.learn3d.train.train_network`
        (one network or an ensemble, whose members' probabilities are averaged).
    device : ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    batch_size : blocks per forward pass.
    seed : seeds the split of large blocks into subsets (so a scan always gets the same labels).
    crop_m : half side of the crop about the sensor (the paper's 15 m); None: the whole scan.
    voxel_m : downsampling cube (the paper's 0.1 m); None: every point.

    Examples
    --------
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.learn3d.config import NetConfig
    >>> from crossdomain.learn3d.net import DGPointNet
    >>> from crossdomain.learn3d.weights import ModelInfo, save_weights
    >>> _ = torch.manual_seed(0)
    >>> cfg = NetConfig(num_classes=2, k=4).scaled(0.125)
    >>> net = DGPointNet(cfg)
    >>> with torch.no_grad():  # a network that says "car" everywhere
    ...     _ = net.classifier.weight.zero_(), net.classifier.bias.copy_(torch.tensor([0.0, 1.0]))
    >>> info = ModelInfo(cfg, BlockConfig(num_points=8), ClassMap(("ground", "car")))
    >>> labeller = PointLabeller(save_weights(Path(tempfile.mkdtemp()) / "model.pt", net, info))
    >>> pts = np.array([[0.0, 0, 0], [1, 2, 0.5], [3, 1, 1], [40, 0, 0]])  # the last outside the 15 m crop
    >>> labeller(pts).tolist(), [round(float(v), 3) for v in labeller.predict(pts).score], labeller.class_map.names
    ([1, 1, 1, 1], [0.731, 0.731, 0.731, 0.0], ('ground', 'car'))
    """

    def __init__(self, weights: str | os.PathLike, *, device: str = "cpu", batch_size: int = 8, seed: int = 0,
                 crop_m: float | None = 15.0, voxel_m: float | None = 0.1) -> None:
        from crossdomain.learn3d.weights import load_model

        self.net, self.info = load_model(weights, device=device)
        self.batch_size = positive_int(batch_size, name="batch_size")
        self.seed = int(seed)
        self.crop_m = None if crop_m is None else positive(crop_m, name="crop_m")
        self.voxel_m = None if voxel_m is None else positive(voxel_m, name="voxel_m")

    @property
    def class_map(self):
        return self.info.class_map

    def predict(self, points: Any, *, sensor_xy: Any = (0.0, 0.0), progress: bool = False) -> Prediction:
        """Labels and scores of (N, 3) points, or of a PointCloud (with the model's feature
        fields), of a scan whose sensor is at ``sensor_xy``."""
        from scipy.spatial import cKDTree

        from crossdomain.core.pointcloud import PointCloud
        from crossdomain.learn3d.features import feature_matrix

        feats = None
        if isinstance(points, PointCloud):
            feats = feature_matrix(points.fields, self.info.features, what="points", n=len(points))
            points = points.xyz
        elif self.info.features:
            names = [f.name for f in self.info.features]
            raise ValidationError(f"points: the model reads the fields {names}; pass a PointCloud holding them")
        xyz = as_points(points, name="points")
        kept, of_point = prepare_scan(xyz, sensor_xy=sensor_xy, crop_m=self.crop_m, voxel_m=self.voxel_m)
        labels = np.zeros(len(xyz), np.int32)
        score = np.zeros(len(xyz), np.float32)
        if len(kept) == 0:
            return Prediction(labels, score)
        if self.crop_m is None:
            origin = kept[:, :2].min(axis=0)
        else:
            origin = np.asarray(sensor_xy, np.float64).reshape(-1)[:2] - self.crop_m
        kept_feats = None if feats is None else cube_means(feats, of_point, len(kept))
        pred = predict_core(kept, self.net, blocks=self.info.blocks, grid_origin_xy=origin, z_range=scene_z_range(kept),
                            core=None, batch_size=self.batch_size, seed=self.seed, progress=progress,
                            features=kept_feats)
        seen = of_point >= 0
        labels[seen], score[seen] = pred.labels[of_point[seen]], pred.score[of_point[seen]]
        if not seen.all():  # outside the crop: the nearest labelled cube's label, score 0
            _, near = cKDTree(kept).query(xyz[~seen], workers=-1)
            labels[~seen] = pred.labels[near]
        return Prediction(labels, score)

    def __call__(self, points: Any) -> np.ndarray:
        return self.predict(points).labels
