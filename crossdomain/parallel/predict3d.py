"""The 3D network over a LAS/LAZ file larger than memory: tiles with a halo of one block.

The file is streamed into XY tiles spilled to disk (:func:`~crossdomain.parallel.tiles.tile_las`:
one chunk of the input in memory at a time). Each tile is labelled with the points of the other
tiles within one block side (x and y) of its AABB loaded beside its own, on the whole cloud's
block grid (its corner: the lowest x, y of all points) and z range (both from the tiles'
bounds), by :func:`~crossdomain.learn3d.predict.predict_core`: every block that holds a point
of the tile is then whole and split into subsets as in the whole cloud, so the tile's points
get the labels and scores that :func:`~crossdomain.learn3d.predict.predict_labels` gives them
over the whole cloud (scores within 1e-5: forward passes batch other blocks together). Blocks
on a tile's border are run by both tiles that hold their points, about ``2 * block / tile``
more forward passes per axis.

The per-tile results (``WORK/pred3d/<tile>.npy``, :data:`PRED_DTYPE`, in tile order) are
written into a copy of the input in its point order, one input chunk at a time
(:func:`~crossdomain.parallel.tiled.result_chunks`,
:func:`~crossdomain.io.las_stream.stream_las_fields`): peak memory is one tile with its halo
plus one chunk, whatever the size of the file.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.tiles import TileSet

#: Per-point output of the tiled inference, in tile order (``WORK/pred3d/<tile>.npy``).
PRED_DTYPE = np.dtype([("labels", np.int32), ("score", np.float32)])
#: ``crossdomain predict3d`` streams a LAS/LAZ file to LAS/LAZ in tiles above this many points.
AUTO_STREAM_POINTS = 10_000_000
#: Points per tile that :func:`auto_tile_size` aims at (with its halo, ~100 MB in memory).
TILE_POINTS = 2_000_000


def grid_of(tileset: TileSet) -> tuple[np.ndarray, tuple[float, float]]:
    """The whole cloud's block-grid corner (2,) and z range, from the tiles' AABBs (exact: the
    lowest x, y and the z extent of the points).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.parallel.tiles import tile_points
    >>> tiles = tile_points(np.array([[1.0, 2.0, 0.5], [5.0, 2.5, 3.0], [9.0, 7.0, 1.0]]),
    ...                     Path(tempfile.mkdtemp()) / "tiles", tile_size_m=4.0)
    >>> corner, z_range = grid_of(tiles)
    >>> corner.tolist(), z_range
    ([1.0, 2.0], (0.5, 3.0))
    """
    lower, upper = tileset.bounds()
    if not len(lower):
        return np.zeros(2), (0.0, 1.0)
    return lower[:, :2].min(axis=0), (float(lower[:, 2].min()), float(upper[:, 2].max()))


def tile_with_halo(tileset: TileSet, t: int, halo_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(xyz (n, 3) float64, core (n,) bool) of tile ``t`` and the points of the other tiles within
    ``halo_m`` (x and y) of its AABB, in input order; ``core`` marks the tile's own points, which
    come in tile order.

    Examples
    --------
    The first tile holds one point; a 4.5 m halo reaches the second point (x = 5) but not the
    third (x = 9):

    >>> import tempfile
    >>> from crossdomain.parallel.tiles import tile_points
    >>> ts = tile_points(np.array([[1.0, 2.0, 0.5], [5.0, 2.5, 3.0], [9.0, 7.0, 1.0]]),
    ...                  Path(tempfile.mkdtemp()) / "halo", tile_size_m=4.0)
    >>> xyz, core = tile_with_halo(ts, 0, 4.5)
    >>> xyz[:, 0].tolist(), core.tolist()
    ([1.0, 5.0], [True, False])
    """
    lower, upper = tileset.bounds()
    tile = tileset.tiles[t]
    lo = np.asarray(tile.lower[:2]) - halo_m
    hi = np.asarray(tile.upper[:2]) + halo_m
    xyz_parts, row_parts, core_parts = [], [], []
    for u in np.flatnonzero((lower[:, 0] <= hi[0]) & (upper[:, 0] >= lo[0]) & (lower[:, 1] <= hi[1])
                            & (upper[:, 1] >= lo[1])):
        other = tileset.tiles[u]
        xyz, rows = tileset.xyz(other), tileset.index(other)
        if u != t:
            keep = (xyz[:, 0] >= lo[0]) & (xyz[:, 0] <= hi[0]) & (xyz[:, 1] >= lo[1]) & (xyz[:, 1] <= hi[1])
            xyz, rows = xyz[keep], rows[keep]
        xyz_parts.append(xyz)
        row_parts.append(rows)
        core_parts.append(np.full(len(rows), u == t))
        del xyz, rows
    rows = np.concatenate(row_parts)
    order = np.argsort(rows, kind="stable")
    return np.concatenate(xyz_parts)[order], np.concatenate(core_parts)[order]


def predict_tiles(tileset: TileSet, net: Any, *, blocks: Any, work: str | os.PathLike, batch_size: int = 8,
                  device: str | None = None, seed: int = 0, progress: bool = False) -> Path:
    """Label every tile (module docstring) into ``work/pred3d/<tile>.npy``; returns that folder.

    Parameters
    ----------
    tileset : the tiles of the cloud (:func:`~crossdomain.parallel.tiles.tile_las`).
    net, blocks, batch_size, device, seed : as :func:`~crossdomain.learn3d.predict.predict_labels`.
    work : a folder for the per-tile results.
    progress : a tqdm bar over tiles.

    Examples
    --------
    >>> import tempfile, torch
    >>> from crossdomain.learn3d.config import BlockConfig, NetConfig
    >>> from crossdomain.learn3d.net import DGPointNet
    >>> from crossdomain.learn3d.predict import predict_labels
    >>> from crossdomain.parallel.tiles import tile_points
    >>> from crossdomain.parallel.tiled import result_chunks
    >>> _ = torch.manual_seed(0)
    >>> net = DGPointNet(NetConfig(num_classes=3, k=4).scaled(0.125))
    >>> blocks = BlockConfig(block_size_m=4.0, num_points=64)
    >>> xyz = np.random.default_rng(0).uniform(0, 20, (2000, 3))
    >>> d = Path(tempfile.mkdtemp())
    >>> ts = tile_points(xyz, d / "tiles", tile_size_m=7.0)
    >>> _ = predict_tiles(ts, net, blocks=blocks, work=d)
    >>> tiled = np.concatenate(list(result_chunks(ts, d, "pred3d")))
    >>> bool((tiled["labels"] == predict_labels(xyz, net, blocks=blocks).labels).all())
    True
    """
    from tqdm.auto import tqdm

    from crossdomain.io.atomic import write_atomic
    from crossdomain.learn3d.predict import predict_core

    folder = Path(work) / "pred3d"
    folder.mkdir(parents=True, exist_ok=True)
    origin, z_range = grid_of(tileset)
    halo = blocks.halo_m  # whole blocks and their height context
    for t in tqdm(range(len(tileset.tiles)), desc="tiles", unit="tile", disable=not progress):
        xyz, core = tile_with_halo(tileset, t, halo)
        pred = predict_core(xyz, net, blocks=blocks, grid_origin_xy=origin, z_range=z_range, core=core,
                            batch_size=batch_size, device=device, seed=seed)
        out = np.empty(int(core.sum()), PRED_DTYPE)
        out["labels"], out["score"] = pred.labels[core], pred.score[core]
        write_atomic(folder / f"{tileset.tiles[t].name}.npy", lambda tmp: np.save(tmp, out))
        del xyz, core, pred, out
    return folder


def auto_tile_size(path: str | os.PathLike, block_size_m: float) -> float:
    """A tile side for the LAS/LAZ file ``path`` (from its header): about :data:`TILE_POINTS`
    points per tile at the file's mean density, at least four blocks.

    Examples
    --------
    300 points over 30 m x 30 m: 2M points a tile would need a side of 2433 m, and at least four
    blocks of 1000 m need 4000 m:

    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import write_cloud
    >>> sparse = write_cloud(PointCloud(np.random.default_rng(0).uniform(0, 30, (300, 3))),
    ...                      Path(tempfile.mkdtemp()) / "sparse.las")
    >>> auto_tile_size(sparse, 2.0), auto_tile_size(sparse, 1000.0)
    (2433.0, 4000.0)
    """
    import laspy

    with laspy.open(str(path)) as f:
        n = int(f.header.point_count)
        extent = np.maximum(np.asarray(f.header.maxs[:2], np.float64) - np.asarray(f.header.mins[:2], np.float64), 1e-3)
    side = math.sqrt(float(extent[0] * extent[1]) * TILE_POINTS / max(n, 1))
    return float(max(4 * block_size_m, math.ceil(side)))


def las_point_count(path: str | os.PathLike) -> int:
    """The point count in a LAS/LAZ file's header.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import write_cloud
    >>> las_point_count(write_cloud(PointCloud(np.zeros((7, 3))), Path(tempfile.mkdtemp()) / "seven.laz"))
    7
    """
    import laspy

    with laspy.open(str(path)) as f:
        return int(f.header.point_count)


@dataclass(frozen=True)
class StreamedPrediction:
    """What :func:`predict_las` wrote: ``counts`` (C,) points per predicted class, ``score_sum``
    (their scores summed), ``confusion`` (C, C + 1) against the truth field (or None), tiles.

    Examples
    --------
    >>> done = StreamedPrediction(Path("out.laz"), num_points=4, counts=np.array([3, 1]), score_sum=3.0,
    ...                           confusion=None, tile_size_m=50.0, num_tiles=1)
    >>> done.score_sum / done.num_points, done.counts.tolist()
    (0.75, [3, 1])
    """

    path: Path
    num_points: int
    counts: np.ndarray
    score_sum: float
    confusion: np.ndarray | None
    tile_size_m: float
    num_tiles: int


def _field_chunks(path: Path, names: list[str], chunk_points: int):
    """Per input chunk, the (n,) values of the dimensions ``names`` (a dict; empty dicts when none)."""
    import laspy

    if not names:
        while True:
            yield {}
    with laspy.open(str(path)) as f:
        for pts in f.chunk_iterator(chunk_points):
            yield {name: np.asarray(pts[name]) for name in names}


def predict_las(source: str | os.PathLike, target: str | os.PathLike, net: Any, info: Any, *, tile_size_m: float,
                work: str | os.PathLike, batch_size: int = 8, device: str | None = None, seed: int = 0,
                truth_field: str | None = None, progress: bool = False) -> StreamedPrediction:
    """Label every point of the LAS/LAZ file ``source`` into a copy ``target`` (LAS/LAZ), streamed
    (module docstring).

    ``target`` holds every point record of ``source`` with the extra dimensions ``labels`` (int32,
    also the ASPRS classification through the model's class map, the input's kept in
    ``classification_in``) and ``score`` (float32); an input ``labels`` dimension is kept as
    ``labels_input``. With ``truth_field`` (a dimension of ``source``) the confusion matrix is
    counted on the way.

    Raises
    ------
    ValidationError
        ``truth_field`` not a dimension of ``source``, or a truth label outside the classes.

    Examples
    --------
    A tiny untrained network over 30 points in two 5 m tiles (one 8 m block), scored against
    ``classification``:

    >>> import tempfile, torch
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.io import read_cloud, write_cloud
    >>> from crossdomain.learn3d.config import BlockConfig, NetConfig
    >>> from crossdomain.learn3d.net import DGPointNet
    >>> from crossdomain.learn3d.weights import ModelInfo
    >>> _ = torch.manual_seed(0)
    >>> net = DGPointNet(NetConfig(num_classes=2, k=4).scaled(0.125))
    >>> info = ModelInfo(net.config, BlockConfig(block_size_m=8.0, num_points=32), ClassMap(("ground", "tree")))
    >>> work = Path(tempfile.mkdtemp())
    >>> xyz = np.random.default_rng(0).uniform(0, 1, (30, 3)) * [8.0, 4.0, 1.0]
    >>> source = write_cloud(PointCloud(xyz, {"classification": np.arange(30) % 2}), work / "in.las")
    >>> done = predict_las(source, work / "out.las", net, info, tile_size_m=5.0, work=work, truth_field="classification")
    >>> done.num_tiles, int(done.counts.sum()), done.confusion.sum(axis=1).tolist()
    (2, 30, [15, 15])
    >>> out = read_cloud(done.path)
    >>> sorted(out.fields), bool((np.bincount(out.fields["labels"], minlength=2) == done.counts).all())
    (['classification_in', 'labels', 'score'], True)
    """
    import laspy

    from crossdomain.io.las_stream import stream_las_fields
    from crossdomain.parallel.tiled import result_chunks
    from crossdomain.parallel.tiles import tile_las

    source, target = Path(source), Path(target)
    C = len(info.class_map)
    with laspy.open(str(source)) as f:
        dims = set(f.header.point_format.dimension_names)
        extra = set(f.header.point_format.extra_dimension_names)
    if truth_field is not None and truth_field not in dims:
        raise ValidationError(f"--truth-field: {source} has no dimension {truth_field!r} (it has {sorted(dims)})")
    tileset = tile_las(source, Path(work) / "tiles", tile_size_m=tile_size_m)
    predict_tiles(tileset, net, blocks=info.blocks, work=work, batch_size=batch_size, device=device, seed=seed,
                  progress=progress)
    keep_input = "labels" in extra
    fields = {"labels": "i4", "score": "f4"} | ({"labels_input": "i4"} if keep_input else {})
    wanted = (["labels"] if keep_input else []) + ([truth_field] if truth_field is not None else [])
    counts = np.zeros(C, np.int64)
    confusion = None if truth_field is None else np.zeros((C, C + 1), np.int64)
    score_sum = 0.0

    def chunks():
        nonlocal score_sum, confusion
        from crossdomain.metrics import confusion_matrix

        for pred, given in zip(result_chunks(tileset, work, "pred3d"), _field_chunks(source, wanted, tileset.chunk_points)):
            counts[:] += np.bincount(pred["labels"], minlength=C)
            score_sum += float(pred["score"].sum(dtype=np.float64))
            if truth_field is not None:
                confusion += confusion_matrix(pred["labels"], given[truth_field].astype(np.int64), num_classes=C)
            yield {"labels": pred["labels"], "score": pred["score"]} | (
                {"labels_input": given["labels"].astype(np.int32)} if keep_input else {})

    path = stream_las_fields(source, target, chunks(), fields=fields, class_map=info.class_map,
                             chunk_points=tileset.chunk_points)
    return StreamedPrediction(path, tileset.num_points, counts, score_sum, confusion, tileset.tile_size_m,
                              len(tileset.tiles))


__all__ = ["AUTO_STREAM_POINTS", "PRED_DTYPE", "StreamedPrediction", "auto_tile_size", "grid_of", "predict_las", "predict_tiles",
           "tile_with_halo"]
