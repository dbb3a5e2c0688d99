"""Cutting clouds into the network's blocks (NumPy only): the cell index, training blocks
around random labelled points with augmentation, and the overlapping inference grid.

A block is the column of points whose x, y fall in a square of ``block_size_m``. Its points
enter the network as four channels (:data:`~crossdomain.learn3d.config.IN_CHANNELS`): x and y
relative to the square's centre, z above the block's lowest point (metres, so survey heights
and UTM coordinates do not matter) and z normalised to 0..1 over the block's scene (the paper's
"normalized z position to each data scene"): the points within
:attr:`~crossdomain.learn3d.config.BlockConfig.height_context_m` (15 m) of the block's centre
in x and y (:func:`context_z_range`), as in a scan cropped to +-15 m about its sensor.

The cell index sorts the points by square cells of half a block, so a block is at most 3 x 3
cells and the points of one cell row, or of two neighbouring cells of a row, are one contiguous
range of the sorted order. Inference lays blocks on the cell corners (stride half a block):
block (i, j) covers cells i..i+1, j..j+1, every point lies in four blocks (fewer at no edge,
since the grid starts one cell before the first), and a cell row is final once the two block
rows over it are done, which is what lets :func:`~crossdomain.learn3d.predict.predict_labels`
keep scores for two cell rows only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_points
from crossdomain.learn3d.config import IN_CHANNELS, BlockConfig, TrainConfig


@dataclass(eq=False)
class CellIndex:
    """Points sorted by square x, y cells.

    Cells are counted from ``origin_xy`` (by default the points' lowest x, y); an index of a part
    of a larger cloud built with that cloud's origin numbers its cells as the whole cloud's index
    does, shifted by ``first_cell`` (what lets a tile of the cloud be labelled as the whole cloud).

    Attributes
    ----------
    origin_xy : (2,) float64, corner of global cell (0, 0).
    cell_m : cell side, metres.
    first_cell : (2,) int64, global cell of local cell (0, 0).
    shape : (rows along x, columns along y), local.
    order : (N,) int64 point indices in cell order (row-major: x cell, then y cell).
    keys : (N,) int64 sorted local cell keys ``row * columns + column``.

    Examples
    --------
    >>> idx = CellIndex.build(np.array([[0.0, 0, 0], [6.0, 1, 0], [1.0, 0.5, 0]]), 5.0)
    >>> idx.keys.tolist(), idx.square(np.array([[0.0, 0, 0], [6.0, 1, 0], [1.0, 0.5, 0]]), np.zeros(2), 2.0).tolist()
    ([0, 0, 1], [0, 2])
    """

    origin_xy: np.ndarray
    cell_m: float
    first_cell: np.ndarray
    shape: tuple[int, int]
    order: np.ndarray
    keys: np.ndarray

    @classmethod
    def build(cls, xyz: np.ndarray, cell_m: float, *, origin_xy: np.ndarray | None = None) -> "CellIndex":
        """Index (N, 3) points by cells of ``cell_m`` metres from ``origin_xy`` (the points' lowest
        x, y when None; a given origin must not lie above any point's x or y).

        Examples
        --------
        >>> idx = CellIndex.build(np.array([[0.0, 0, 0], [6.0, 1, 0], [1.0, 0.5, 0]]), 5.0)
        >>> idx.shape, idx.order.tolist(), idx.span(0, 0, 0)
        ((2, 1), [0, 2, 1], (0, 2))
        >>> CellIndex.build(np.array([[6.0, 1, 0]]), 5.0, origin_xy=np.zeros(2)).first_cell.tolist()
        [1, 0]
        """
        xy = np.asarray(xyz)[:, :2]
        if origin_xy is None:
            origin = xy.min(axis=0) if len(xy) else np.zeros(2)
        else:
            origin = np.asarray(origin_xy, np.float64).reshape(2)
        cells = np.floor((xy - origin) / cell_m).astype(np.int64)
        first = cells.min(axis=0) if len(xy) else np.zeros(2, np.int64)
        if (first < 0).any():
            raise ValidationError(f"origin_xy: {origin.tolist()} lies above a point's x or y")
        cells -= first
        shape = (int(cells[:, 0].max()) + 1, int(cells[:, 1].max()) + 1) if len(xy) else (0, 0)
        keys = cells[:, 0] * max(shape[1], 1) + cells[:, 1]
        order = np.argsort(keys, kind="stable")
        return cls(origin, float(cell_m), first, shape, order, keys[order])

    def span(self, row: int, col0: int, col1: int) -> tuple[int, int]:
        """Positions [start, stop) in ``order`` of the local cells ``row``, ``col0..col1`` (clipped)."""
        nx, ny = self.shape
        if row < 0 or row >= nx:
            return 0, 0
        col0, col1 = max(col0, 0), min(col1, ny - 1)
        if col0 > col1:
            return 0, 0
        base = row * ny
        return (int(np.searchsorted(self.keys, base + col0, "left")),
                int(np.searchsorted(self.keys, base + col1, "right")))

    def row_start(self, row: int) -> int:
        """Position in ``order`` of the first point of local cell row ``row`` (clipped to 0..N)."""
        row = min(max(row, 0), self.shape[0])
        return int(np.searchsorted(self.keys, row * max(self.shape[1], 1), "left"))

    def square(self, xyz: np.ndarray, centre_xy: np.ndarray, half_m: float) -> np.ndarray:
        """Indices of the points with |x - cx| <= half_m and |y - cy| <= half_m."""
        lo = np.floor((centre_xy - half_m - self.origin_xy) / self.cell_m).astype(int) - self.first_cell
        hi = np.floor((centre_xy + half_m - self.origin_xy) / self.cell_m).astype(int) - self.first_cell
        parts = [self.order[slice(*self.span(r, lo[1], hi[1]))] for r in range(lo[0], hi[0] + 1)]
        idx = np.concatenate(parts) if parts else np.zeros(0, np.int64)
        d = np.abs(xyz[idx, :2] - centre_xy)
        return idx[(d[:, 0] <= half_m) & (d[:, 1] <= half_m)]


def scene_z_range(xyz: np.ndarray) -> tuple[float, float]:
    """(lowest, highest) z of a cloud: the range that the normalised-z channel maps to 0..1
    without a height context (:func:`context_z_range`).

    Examples
    --------
    >>> scene_z_range(np.array([[0.0, 0, 1], [5.0, 2, 4]])), scene_z_range(np.zeros((0, 3)))
    ((1.0, 4.0), (0.0, 1.0))
    """
    if len(xyz) == 0:
        return 0.0, 1.0
    return float(xyz[:, 2].min()), float(xyz[:, 2].max())


def context_z_range(xyz: np.ndarray, index: "CellIndex", centre_xy: np.ndarray, config: BlockConfig,
                    scene: tuple[float, float]) -> tuple[float, float]:
    """(lowest, highest) z of the points within ``config.height_context_m`` (x and y) of a
    block's centre, which the normalised-height channel maps to 0..1; ``scene`` (the whole
    cloud's range) when the setting is None.

    Examples
    --------
    >>> xyz = np.array([[0.0, 0, 1], [4.0, 0, 2], [30.0, 0, 9]])
    >>> cfg = BlockConfig(block_size_m=10.0, height_context_m=15.0)
    >>> context_z_range(xyz, CellIndex.build(xyz, 5.0), np.array([2.0, 0.0]), cfg, (1.0, 9.0))
    (1.0, 2.0)
    """
    if config.height_context_m is None:
        return scene
    idx = index.square(xyz, np.asarray(centre_xy, np.float64), config.height_context_m)
    if idx.size == 0:
        return scene
    z = xyz[idx, 2]
    return float(z.min()), float(z.max())


def block_features(points: np.ndarray, centre_xy: np.ndarray, floor_z: float,
                   z_range: tuple[float, float]) -> np.ndarray:
    """The network's (n, 4) float32 input channels of a block's (n, 3) points.

    Examples
    --------
    >>> block_features(np.array([[11.0, 20.0, 5.0]]), np.array([10.0, 20.0]), 4.0, (0.0, 10.0)).tolist()
    [[1.0, 0.0, 1.0, 0.5]]
    """
    out = np.empty((len(points), IN_CHANNELS), np.float32)
    out[:, :2] = points[:, :2] - centre_xy
    out[:, 2] = points[:, 2] - floor_z
    z0, z1 = z_range
    out[:, 3] = (points[:, 2] - z0) / (z1 - z0) if z1 > z0 else 0.0
    return out


def sample_points(n: int, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """``num_points`` indices into n points: without repetition when n >= num_points, else all
    n points (shuffled) and random repeats.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> sorted(set(sample_points(3, 5, rng).tolist())), len(set(sample_points(9, 4, rng).tolist()))
    ([0, 1, 2], 4)
    """
    if n >= num_points:
        return rng.choice(n, num_points, replace=False)
    return np.concatenate([rng.permutation(n), rng.integers(0, n, num_points - n)])


def augment(features: np.ndarray, rng: np.random.Generator, config: TrainConfig) -> np.ndarray:
    """Rotation about z, isotropic scale and clipped jitter of a (P, 4) block, in place.

    Examples
    --------
    >>> f = np.array([[3.0, 4.0, 1.0, 0.5]])
    >>> out = augment(f, np.random.default_rng(0), TrainConfig(scale_range=(1.0, 1.0), jitter_m=0.0))
    >>> round(float(np.hypot(*out[0, :2])), 6), out[0, 2:].tolist(), out is f
    (5.0, [1.0, 0.5], True)
    """
    xyz = features[:, :3]
    if config.rotate:
        a = rng.uniform(0.0, 2 * np.pi)
        c, s = np.cos(a), np.sin(a)
        x, y = xyz[:, 0].copy(), xyz[:, 1].copy()
        xyz[:, 0], xyz[:, 1] = c * x - s * y, s * x + c * y
    lo, hi = config.scale_range
    if hi > lo or lo != 1.0:
        xyz *= rng.uniform(lo, hi)
    if config.jitter_m > 0:
        xyz += np.clip(rng.normal(0.0, config.jitter_m, xyz.shape), -config.jitter_clip_m, config.jitter_clip_m)
    return features


@dataclass(eq=False)
class LabelledCloud:
    """A training or validation cloud: points, labels (-1 ignored), per-point loss weights and
    the normalised input features (N, F) float32 (None without features).

    Examples
    --------
    >>> from crossdomain.core.pointcloud import PointCloud
    >>> cloud = PointCloud(np.zeros((3, 3)), {"labels": np.array([0, -1, 1])})
    >>> c = LabelledCloud.from_cloud(cloud, name="a")
    >>> c.labels.tolist(), c.confidence.tolist(), c.features
    ([0, -1, 1], [1.0, 1.0, 1.0], None)
    """

    name: str
    xyz: np.ndarray
    labels: np.ndarray
    confidence: np.ndarray
    features: np.ndarray | None = None
    feature_specs: tuple = ()

    @classmethod
    def from_cloud(cls, cloud, *, name: str, num_classes: int | None = None, label_field: str = "labels",
                   binary_labels: bool = False, features: tuple = ()) -> "LabelledCloud":
        """From a :class:`~crossdomain.core.pointcloud.PointCloud` with ``labels`` (and optionally
        ``confidence`` in 0..1; 1 where absent).

        ``label_field`` names the labels' field; with ``binary_labels`` class 1 is where it is
        >= 0 and class 0 elsewhere. ``features`` are the
        :class:`~crossdomain.learn3d.features.FeatureSpec` of the input features.

        Raises
        ------
        ValidationError
            No ``labels`` field, no labelled point, labels below -1 or not below ``num_classes``,
            confidence outside 0..1.
        """
        if label_field not in cloud.fields:
            raise ValidationError(f"{name}: no {label_field!r} field (it has {sorted(cloud.fields)})")
        labels = np.asarray(cloud.fields[label_field]).astype(np.int64)
        if binary_labels:
            labels = (labels >= 0).astype(np.int64)
        if labels.size and labels.min() < -1:
            raise ValidationError(f"{name}: labels down to {labels.min()}; expected -1 (unlabelled) or a class 0..C-1")
        if num_classes is not None and labels.size and labels.max() >= num_classes:
            raise ValidationError(f"{name}: label {labels.max()} outside the {num_classes} classes 0..{num_classes - 1}")
        if not (labels >= 0).any():
            raise ValidationError(f"{name}: no labelled point (every label is -1)")
        conf = cloud.fields.get("confidence")
        if conf is None:
            conf = np.ones(len(cloud), np.float32)
        conf = np.asarray(conf, np.float32)
        if conf.ndim != 1 or not np.isfinite(conf).all() or (conf.size and (conf.min() < 0 or conf.max() > 1)):
            raise ValidationError(f"{name}: 'confidence' must be one finite value in 0..1 per point")
        from crossdomain.learn3d.features import feature_matrix

        feats = feature_matrix(cloud.fields, features, what=name, n=len(cloud))
        return cls(name, as_points(cloud.xyz, name=f"{name} xyz"), labels, conf, feats, tuple(features))


class TrainingBlocks:
    """Random training blocks around labelled points of several clouds.

    A block is centred on a labelled point: with ``config.class_balance`` (TrainConfig) of a
    class drawn uniformly among the classes labelled anywhere, then uniformly among that class's
    points of all clouds (a class of 3 % of the points centres a third of the blocks of a
    three-class task, not 3 %); else drawn uniformly from all clouds' labelled points. Each
    cloud counts by its labelled points; ``num_points`` of the block's points are sampled
    (:func:`sample_points`) and augmented (:func:`augment`).

    Examples
    --------
    >>> from crossdomain.core.pointcloud import PointCloud
    >>> cloud = PointCloud(np.array([[0.0, 0, 1], [1, 0, 2], [2, 1, 3]]), {"labels": np.array([0, -1, 1])})
    >>> tb = TrainingBlocks([LabelledCloud.from_cloud(cloud, name="a")], BlockConfig(num_points=4))
    >>> feats, labels, conf = tb.sample(2, np.random.default_rng(0), TrainConfig())
    >>> tb.num_labelled, feats.shape, labels.shape, tb.class_counts(2).tolist()
    (2, (2, 4, 4), (2, 4), [1, 1])
    """

    def __init__(self, clouds: list[LabelledCloud], config: BlockConfig) -> None:
        self.clouds = clouds
        self.config = config
        self.indexes = [CellIndex.build(c.xyz, config.block_size_m / 2) for c in clouds]
        self.z_ranges = [scene_z_range(c.xyz) for c in clouds]
        self.labelled = [np.flatnonzero(c.labels >= 0) for c in clouds]
        self.cumulative = np.cumsum([len(x) for x in self.labelled])
        # labelled points grouped by class: (class, position in the concatenated labelled points)
        all_labels = np.concatenate([c.labels[i] for c, i in zip(clouds, self.labelled)])
        self.by_class = np.argsort(all_labels, kind="stable")
        self.classes, self.class_start = np.unique(all_labels[self.by_class], return_index=True)
        self.class_stop = np.r_[self.class_start[1:], len(all_labels)]

    @property
    def num_labelled(self) -> int:
        return int(self.cumulative[-1])

    def class_counts(self, num_classes: int) -> np.ndarray:
        """(C,) labelled points per class over all clouds."""
        return sum(np.bincount(c.labels[c.labels >= 0], minlength=num_classes) for c in self.clouds)

    def sample(self, batch_size: int, rng: np.random.Generator,
               config: TrainConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A batch: features (B, P, 4 + F) float32, labels (B, P) int64 (-1 ignored), confidence (B, P) float32."""
        P = self.config.num_points
        extra = self.clouds[0].features
        feats = np.empty((batch_size, P, IN_CHANNELS + (0 if extra is None else extra.shape[1])), np.float32)
        labels = np.empty((batch_size, P), np.int64)
        conf = np.empty((batch_size, P), np.float32)
        for b in range(batch_size):
            if config.class_balance:
                k = int(rng.integers(0, len(self.classes)))
                pick = int(self.by_class[rng.integers(self.class_start[k], self.class_stop[k])])
            else:
                pick = int(rng.integers(0, self.num_labelled))
            c = int(np.searchsorted(self.cumulative, pick, "right"))
            cloud = self.clouds[c]
            first = pick - (self.cumulative[c - 1] if c else 0)
            centre = cloud.xyz[self.labelled[c][first], :2]
            idx = self.indexes[c].square(cloud.xyz, centre, self.config.block_size_m / 2)
            pts = cloud.xyz[idx]
            floor_z = float(pts[:, 2].min())
            take = idx[sample_points(len(idx), P, rng)]
            z_range = context_z_range(cloud.xyz, self.indexes[c], centre, self.config, self.z_ranges[c])
            feats[b, :, :IN_CHANNELS] = augment(block_features(cloud.xyz[take], centre, floor_z, z_range), rng, config)
            if cloud.features is not None:
                feats[b, :, IN_CHANNELS:] = cloud.features[take]
            labels[b] = cloud.labels[take]
            conf[b] = cloud.confidence[take]
        return feats, labels, conf


@dataclass(eq=False)
class BlockSubset:
    """One network input at inference: ``points`` (m,) indices into the cloud (each once),
    ``features`` (m, 4 + F) their channels (the geometric ones, then the input features) and
    ``counts`` (m,) int64 how often each stands in the block of P points the network sees
    (1 + its repeats; the counts sum to P).

    A network that takes ``counts`` (:meth:`~crossdomain.learn3d.net.DGPointNet.forward`) is run
    on the m distinct points, which gives the outputs of the padded block (:meth:`padded`) at
    m / P of its cost; the other architectures see the padded block.

    Examples
    --------
    >>> s = BlockSubset(np.array([7, 9]), np.array([[0.0, 1.0], [2.0, 3.0]], np.float32), np.array([1, 3]))
    >>> s.padded().tolist()
    [[0.0, 1.0], [2.0, 3.0], [2.0, 3.0], [2.0, 3.0]]
    """

    points: np.ndarray
    features: np.ndarray
    counts: np.ndarray

    def padded(self) -> np.ndarray:
        """(P, 4 + F) the block as P points: the m distinct points, then their repeats."""
        extra = np.repeat(np.arange(len(self.counts)), self.counts - 1)
        return np.concatenate([self.features, self.features[extra]])


def inference_rows(xyz: np.ndarray, index: CellIndex, config: BlockConfig, z_range: tuple[float, float],
                   seed: int = 0, core: np.ndarray | None = None,
                   features: np.ndarray | None = None) -> Iterator[tuple[int, list[BlockSubset]]]:
    """For each local block row i = -1 .. rows - 1: (i, the subsets of the blocks of that row).

    Block (i, j) covers local cells i..i+1 and j..j+1; its points are split into ceil(n / P)
    random subsets of nearly equal size, each padded to P by repeating its own points (the
    repeats kept as :attr:`BlockSubset.counts`, not as rows). The split is seeded by ``seed``
    and the block's global cell, so a block holding the same points in the same order is split the same way in any part of the cloud that holds it. With
    ``core`` ((N,) bool), blocks without a core point are left out. ``features`` ((N, F)
    float32, the normalised input features) are appended to each point's channels.

    Examples
    --------
    >>> xyz = np.array([[0.0, 0, 0], [1, 1, 0], [7, 1, 0]])
    >>> rows = inference_rows(xyz, CellIndex.build(xyz, 5.0), BlockConfig(num_points=4), scene_z_range(xyz))
    >>> [(i, [sorted(b.points.tolist()) for b in subsets]) for i, subsets in rows]
    [(-1, [[0, 1], [0, 1]]), (0, [[0, 1, 2], [0, 1, 2]]), (1, [[2], [2]])]
    """
    P = config.num_points
    nx, ny = index.shape
    gi0, gj0 = (int(v) + 1 for v in index.first_cell)   # >= 1: global block rows start at -1
    for i in range(-1, nx):
        subsets: list[BlockSubset] = []
        for j in range(-1, ny):
            parts = [index.order[slice(*index.span(r, j, j + 1))] for r in (i, i + 1)]
            idx = np.concatenate(parts)
            if idx.size == 0 or (core is not None and not core[idx].any()):
                continue
            pts = xyz[idx]
            centre = index.origin_xy + (index.first_cell + np.array([i, j]) + 1) * index.cell_m
            floor_z = float(pts[:, 2].min())
            block_range = context_z_range(xyz, index, centre, config, z_range)
            rng = np.random.default_rng([int(seed) % 2**63, gi0 + i, gj0 + j])
            perm = rng.permutation(idx.size)
            for chunk in np.array_split(perm, -(-idx.size // P)):
                counts = np.ones(chunk.size, np.int64)
                if chunk.size < P:  # padded to P by repeats of its own points
                    counts += np.bincount(rng.integers(0, chunk.size, P - chunk.size), minlength=chunk.size)
                f = block_features(pts[chunk], centre, floor_z, block_range)
                if features is not None:
                    f = np.concatenate([f, features[idx[chunk]]], axis=1)
                subsets.append(BlockSubset(idx[chunk], f, counts))
        yield i, subsets
