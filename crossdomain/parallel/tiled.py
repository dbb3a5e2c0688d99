"""Label transfer over out-of-core tiles: the votes of the in-memory run, bit for bit.

Per view (one Dask task):

1. Cull: the tiles whose AABB lies outside the camera's frustum
   (:func:`~crossdomain.geometry.frustum.boxes_in_frustum`, widened by the splat radius) are not
   read at all.
2. Pass 1, one z-buffer for the view: every remaining tile is projected and scatter-min'ed
   into a single key raster (float32 depth bits << 32 | the point's row in the *input*). Min is
   associative and the key of a point does not depend on its tile, so the raster is the one
   :func:`~crossdomain.geometry.zbuffer` builds from the whole cloud, ties (equal depth: the
   smaller row wins) included: a point in one tile is hidden by a point in another. The
   coverage rule (:mod:`crossdomain.geometry.coverage`), whose gap statistics, enclosed scales
   and silhouette margins are functions of that raster alone, then gives the same
   :class:`~crossdomain.transfer.visibility.DepthModel`; with normals, the normals of the
   points that won a pixel are gathered from their tiles for the slope allowance.
3. Pass 2: every remaining tile is tested against the model
   (:func:`~crossdomain.transfer.visibility.votes_against`) and its votes are written to
   ``WORK/views/<view>/<tile>.npz``; ``report.json`` beside them marks the view done.

Per tile (one Dask task per tile and batch of views): the tile's vote table
(``WORK/tables/<tile>.npz``, float64 (n, C) votes and int32 view counts) gets the votes of the
batch's views **in the views' order**, and is written atomically with the number of views it
holds. A view adds at most one vote per point and class, so each point's sum is the same
sequence of float64 additions as in :func:`~crossdomain.transfer.labels.transfer_labels`.
After the last batch each tile is resolved (:meth:`~crossdomain.transfer.votes.VoteTable.resolve`
is per point) into ``WORK/result/<tile>.npy``.

Checkpoints: ``WORK`` is the checkpoint folder when one is given (else a temporary one).
``WORK/run.json`` holds the run's fingerprint (the input file, tile size, views, segmenter,
transfer config); ``WORK/state.json`` the number of views merged into every tile and their
reports. A run killed at any moment resumes: views with a ``report.json`` are not recomputed,
a tile whose table already holds a view does not add it again, merged views' folders are
deleted. Peak memory: one view's rasters (about 40 bytes a pixel for the coverage rule) plus
one tile's points and table, per worker.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Sequence

import numba
import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.tiles import TileSet
from crossdomain.transfer.labels import TransferConfig, ViewReport
from crossdomain.transfer.visibility import ViewVisibility

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
_HIGH = np.uint64(0xFFFFFFFF00000000)
_LOW = np.uint64(0xFFFFFFFF)


@numba.njit(cache=True, nogil=True)
def _scatter_rows(keys, rows, cols, depth, valid, gidx, width):  # pragma: no cover - compiled
    bits = depth.view(np.uint32)
    for i in range(rows.shape[0]):
        if valid[i]:
            p = rows[i] * width + cols[i]
            k = (np.uint64(bits[i]) << np.uint64(32)) | np.uint64(gidx[i])
            if k < keys[p]:
                keys[p] = k


@numba.njit(cache=True, nogil=True)
def _merge_local(keys, local, gidx):  # pragma: no cover - compiled
    for p in range(keys.shape[0] - 1):
        k = local[p]
        if k != _EMPTY:
            g = (k & _HIGH) | np.uint64(gidx[np.int64(k & _LOW)])
            if g < keys[p]:
                keys[p] = g


def merged_zbuffer(camera, cam_from_world, tileset: TileSet, tiles: Sequence, *, radius_px: int = 0):
    """The z-buffer of all points of ``tiles`` (input rows as indices), equal to
    :func:`~crossdomain.geometry.zbuffer` of the whole cloud when ``tiles`` hold every point in
    the view; radius 0 scatters each point once, a splat radius min-filters the merged raster.

    Examples
    --------
    Two points on one pixel, each in its own tile: the nearer one (input row 0) hides the other:

    >>> import tempfile
    >>> from crossdomain.core import Rigid3
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.parallel.tiles import tile_points
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> ts = tile_points(np.array([[0.5, 0.0, 2.0], [1.0, 0.0, 4.0]]), Path(tempfile.mkdtemp()), tile_size_m=0.4)
    >>> zb = merged_zbuffer(cam, Rigid3.identity(), ts, ts.tiles)
    >>> len(ts.tiles), zb.index[1].tolist(), float(zb.depth[1, 2])
    (2, [-1, -1, 0, -1], 2.0)
    """
    from crossdomain.core.zbuffer import ZBuffer
    from crossdomain.geometry import _zkernels as K
    from crossdomain.geometry.visibility import project_points
    from crossdomain.geometry.zbuffer import _splat

    w, h, pad = camera.width, camera.height, int(radius_px)
    size = (w + 2 * pad) * (h + 2 * pad)
    keys = np.full(size + 1, _EMPTY, np.uint64)
    local = np.empty((1, size + 1), np.uint64) if pad else None
    v = K.view_vector(camera, cam_from_world)
    for tile in tiles:
        xyz, gidx = tileset.xyz(tile), tileset.index(tile)
        if pad:
            K.scatter_keys(xyz, v, w, h, pad, local)
            _merge_local(keys, local[0], gidx)
        else:
            proj = project_points(camera, cam_from_world, xyz)
            _scatter_rows(keys, proj.rows, proj.cols, proj.depth, proj.valid, gidx, w)
    depth = np.empty((h, w), np.float32)
    index = np.empty((h, w), np.int64)
    if pad:
        _splat(keys[None], size, w, h, pad, "square", depth, index)
    else:
        K.merge_unpack(keys[None], w, h, 0, depth.view(np.uint32), index)
    return ZBuffer(depth=depth, index=index)


def _winner_normals(model, tileset: TileSet, tiles: Sequence):
    """``model`` with its ``index`` and ``index0`` renumbered 0..K-1 over the winning rows, and
    their (K, 3) normals and (K, 3) positions."""
    index, index0 = model.index, model.index0
    winners = np.unique(np.concatenate([index[index >= 0], index0[index0 >= 0]]))
    normals = np.zeros((len(winners), 3), np.float32)
    xyz = np.zeros((len(winners), 3), np.float64)
    for tile in tiles:
        gidx = tileset.index(tile)
        pos = np.searchsorted(gidx, winners)
        hit = (pos < len(gidx)) & (gidx[np.minimum(pos, len(gidx) - 1)] == winners) if len(gidx) else \
            np.zeros(len(winners), bool)
        if hit.any():
            normals[hit] = tileset.normals(tile)[pos[hit]]
            xyz[hit] = tileset.xyz(tile)[pos[hit]]

    def renumber(ix):
        return np.where(ix >= 0, np.searchsorted(winners, np.maximum(ix, 0)), -1)
    return replace(model, index=renumber(index), index0=renumber(index0)), normals, xyz


_segmenters: dict[int, Any] = {}


def _segment_pool():
    """Threads (made again after a fork) that segment the views being projected: one per view
    task running at a time (a thread-pool scheduler runs several in one process)."""
    from concurrent.futures import ThreadPoolExecutor

    pool = _segmenters.get(os.getpid())
    if pool is None:
        pool = _segmenters[os.getpid()] = ThreadPoolExecutor(64, thread_name_prefix="crossdomain-segment")
    return pool


def _view_task(tileset: TileSet, k: int, view: Any, segmenter: Any, images: Any, config: TransferConfig,
               work: str) -> dict:
    """Votes of view ``k`` per tile, into ``work/views/<k>`` (module docstring); returns its report."""
    from crossdomain.geometry.frustum import boxes_in_frustum
    from crossdomain.io.atomic import write_atomic
    from crossdomain.parallel.views import SegmenterSpec
    from crossdomain.transfer.labels import PrecomputedSegmentations, image_source, segment_view
    from crossdomain.transfer.visibility import coverage_canvas, depth_model, votes_against

    folder = Path(work) / "views" / f"{k:06d}"
    done = folder / "report.json"
    if done.is_file():
        return json.loads(done.read_text())
    seg = segmenter.build() if isinstance(segmenter, SegmenterSpec) else segmenter
    load = None if isinstance(seg, PrecomputedSegmentations) else image_source(images)
    # the photo is read and segmented in a thread while this one projects the tiles: pass 1
    # and the coverage rule do not need the labels (OpenCV's decoding, numpy and the kernels
    # release the GIL)
    segmenting = _segment_pool().submit(segment_view, view, seg, load, len(seg.class_map))
    cam, pose = view.camera, view.cam_from_world
    lower, upper = tileset.bounds()
    radius = 0 if config.radius_px is None else int(config.radius_px)
    canvas = coverage_canvas(cam) if config.radius_px is None else cam   # the coverage rule's guard band
    guard = (canvas.width - cam.width) // 2
    keep = boxes_in_frustum(cam, pose, lower, upper, margin_px=radius + guard + 1.0) if len(lower) else \
        np.zeros(0, bool)
    tiles = [tileset.tiles[i] for i in np.flatnonzero(keep)]
    model = depth_model(cam, merged_zbuffer(canvas, pose, tileset, tiles, radius_px=radius),
                        radius_px=config.radius_px, max_radius_px=config.max_radius_px,
                        abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol)
    winner_normals = winner_points = None
    if tileset.has_normals:
        model, winner_normals, winner_points = _winner_normals(model, tileset, tiles)
    _, segmentation, labels = segmenting.result()
    conf = segmentation.confidence_image() if config.weighting == "confidence" else None
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    in_view = seen = labelled = 0
    voted = []
    for tile in tiles:
        rows, labs, weights, inside = votes_against(
            model, cam, pose, tileset.xyz(tile), labels, conf, abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol,
            normals=tileset.normals(tile), winner_normals=winner_normals, winner_points=winner_points,
            incidence_weighting=config.incidence_weighting, distance_scale_m=config.distance_scale_m)
        in_view += inside
        if rows.size:
            np.savez(folder / f"{tile.name}.npz", rows=rows, labels=labs, weights=weights)
            voted.append(tile.name)
            seen += int(rows.size)
            labelled += int((labs >= 0).sum())
    vis = model.visibility("zbuffer", in_view=in_view, visible=seen, covered=model.covered)
    out = {"k": k, "name": view.name, "seen": seen, "labelled": labelled, "visibility": asdict(vis),
           "tiles": voted, "culled": len(tileset.tiles) - len(tiles)}
    write_atomic(done, lambda tmp: tmp.write_text(json.dumps(out)))
    return out


def _merge_task(tileset: TileSet, t: int, start: int, upto: int, work: str, num_classes: int) -> int:
    """Add the votes of views ``max(done, start)..upto-1`` to tile ``t``'s table, in view order
    (views before ``start`` are in every table already); returns ``upto``."""
    from crossdomain.transfer.votes import VoteTable

    tile = tileset.tiles[t]
    path = Path(work) / "tables" / f"{tile.name}.npz"
    table = VoteTable(tile.count, num_classes)
    done = 0
    if path.is_file():
        with np.load(path) as f:
            table.votes[:], table.views[:], table.voters[:], done = f["votes"], f["views"], f["voters"], int(f["done"])
    if done >= upto:
        return upto
    for k in range(max(done, start), upto):
        view = Path(work) / "views" / f"{k:06d}"
        if not (view / "report.json").is_file():
            raise ValidationError(f"--checkpoint: {view} is incomplete; delete the checkpoint folder and run again")
        part = view / f"{tile.name}.npz"
        if part.is_file():
            with np.load(part) as f:
                table.add(f["rows"], f["labels"], f["weights"])
    _save_npz(path, votes=table.votes, views=table.views, voters=table.voters, done=np.int64(upto))
    return upto


def _resolve_task(tileset: TileSet, t: int, work: str, num_classes: int, min_votes: int, min_agreement: float) -> str:
    """Per-point labels, confidence, votes and views of tile ``t`` into ``work/result/<tile>.npy``."""
    from crossdomain.transfer.votes import VoteTable

    tile = tileset.tiles[t]
    table = VoteTable(tile.count, num_classes)
    path = Path(work) / "tables" / f"{tile.name}.npz"
    if path.is_file():
        with np.load(path) as f:
            table.votes[:], table.views[:], table.voters[:] = f["votes"], f["views"], f["voters"]
    res = table.resolve(min_votes=min_votes, min_agreement=min_agreement)
    out = np.empty(tile.count, RESULT_DTYPE)
    out["labels"], out["confidence"], out["votes"], out["views"] = res.labels, res.confidence, res.votes, res.views
    target = Path(work) / "result" / f"{tile.name}.npy"
    target.parent.mkdir(parents=True, exist_ok=True)
    _save_npy(target, out)
    return str(target)


#: Per-point output of a tiled run, in tile order (``WORK/result/<tile>.npy``).
RESULT_DTYPE = np.dtype([("labels", np.int32), ("confidence", np.float32), ("votes", np.float32),
                         ("views", np.int32)])


def _save_npz(path: Path, **arrays) -> None:
    from crossdomain.io.atomic import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    write_atomic(path, write)


def _save_npy(path: Path, array: np.ndarray) -> None:
    from crossdomain.io.atomic import write_atomic

    def write(tmp):
        with open(tmp, "wb") as f:
            np.save(f, array)
    write_atomic(path, write)


def _fingerprint(tileset: TileSet, views, seg: Any, config: TransferConfig) -> dict:
    return {"format": "crossdomain.tiled-transfer/2",
            "cloud": {"points": tileset.num_points, "xyz_sha1": tileset.xyz_sha1, "tile_size_m": tileset.tile_size_m},
            "views": [{"name": v.name, "camera": v.camera.to_dict(), "cam_from_world": v.cam_from_world.to_dict()}
                      for v in views],
            "segmenter": seg, "transfer": config.to_dict()}


def _remove_merged_views(views_dir: Path, merged: int) -> None:
    """Delete the folders of views already merged that a killed run left behind (killed before deleting them)."""
    if views_dir.is_dir():
        for folder in views_dir.iterdir():
            if folder.name.isdigit() and int(folder.name) < merged:
                shutil.rmtree(folder, ignore_errors=True)


def _checkpoint_state(work: Path, fingerprint: dict) -> tuple[Path, dict]:
    """``(state file, state)`` of a tiled run in ``work``: a new run records its inputs' fingerprint;
    a resumed one must have the same (one-line refusal otherwise)."""
    from crossdomain.io.atomic import write_atomic

    meta, state_path = work / "run.json", work / "state.json"
    if meta.is_file():
        try:
            old = json.loads(meta.read_text())
        except ValueError:
            raise ValidationError(f"--checkpoint: {meta} is not a crossdomain checkpoint (invalid JSON)") from None
        if old != fingerprint:
            what = [k for k in fingerprint if old.get(k) != fingerprint[k]]
            raise ValidationError(f"--checkpoint: {work} holds a run with other inputs ({', '.join(what)} differ); "
                                  "use another folder or delete it")
    else:
        write_atomic(meta, lambda tmp: tmp.write_text(json.dumps(fingerprint, indent=1)))
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"merged": 0, "reports": []}
    return state_path, state


def transfer_tiled(tileset: TileSet, views: Sequence[Any], segmenter: Any, images: Any, *, work: str | os.PathLike,
                   config: TransferConfig = TransferConfig(), scheduler: str = "sync", workers: int | None = None,
                   batch_size: int = 8, identity: Any = None, progress: bool = True) -> list[ViewReport]:
    """Vote over the tiles of ``tileset`` (module docstring) and resolve every tile into
    ``work/result``; returns the reports of all views, in view order.

    Parameters
    ----------
    tileset : :func:`~crossdomain.parallel.tiles.tile_las` of the cloud.
    views : objects with ``name``, ``camera``, ``cam_from_world``.
    segmenter : a segmenter, :class:`~crossdomain.transfer.labels.PrecomputedSegmentations` or
        a :class:`~crossdomain.parallel.views.SegmenterSpec` (worker processes build their own).
    images : folder of the photos (the same path on every worker) or a name -> RGB mapping.
    work : the checkpoint folder (resumed when it holds this run; module docstring).
    scheduler, workers, batch_size, identity : as :func:`~crossdomain.parallel.views.transfer_votes_parallel`.

    Examples
    --------
    Four points in two tiles, seen by one view whose mask is class 0 on the left, 1 on the right:

    >>> import tempfile
    >>> from crossdomain.core import ClassMap, Rigid3
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.io.cameras import RigView
    >>> from crossdomain.parallel.tiles import tile_points
    >>> from crossdomain.transfer.labels import PrecomputedSegmentations
    >>> folder = Path(tempfile.mkdtemp())
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> ts = tile_points(np.c_[np.arange(4.0) - 1.5, np.zeros(4), np.full(4, 2.0)], folder / "tiles", tile_size_m=2.0)
    >>> masks = PrecomputedSegmentations(ClassMap(("deck", "rail")), {"a.png": [[0, 0, 1, 1]] * 3})
    >>> reports = transfer_tiled(ts, [RigView("a.png", cam, Rigid3.identity())], masks, None, work=folder / "work",
    ...                          progress=False)
    >>> [(r.name, r.seen, r.labelled) for r in reports]
    [('a.png', 4, 4)]
    >>> np.concatenate(list(result_chunks(ts, folder / "work")))["labels"].tolist()
    [0, 0, 1, 1]
    """
    from tqdm.auto import tqdm

    from crossdomain.io.atomic import write_atomic
    from crossdomain.parallel.views import SegmenterSpec, _runner, segmenter_identity

    if batch_size < 1:
        raise ValidationError(f"batch_size: expected >= 1, got {batch_size}")
    if config.visibility not in ("auto", "zbuffer"):
        raise ValidationError(f"visibility {config.visibility!r}: tiled runs use the z-buffer only")
    if tileset.num_points >= 2**32:
        raise ValidationError(f"cloud: {tileset.num_points:,} points; tiled runs hold at most 2^32 - 1")
    names = [v.name for v in views]
    if len(set(names)) != len(names):
        raise ValidationError("views: view names must be unique")
    local = segmenter.build() if isinstance(segmenter, SegmenterSpec) else segmenter
    num_classes = len(local.class_map)
    if images is not None and not hasattr(images, "keys") and hasattr(local, "mask_paths"):
        local.mask_paths([Path(images) / v.name for v in views])  # one mask per photo, checked before any work
    work = Path(work).resolve()   # absolute: tasks on other machines open it by this path
    work.mkdir(parents=True, exist_ok=True)
    fingerprint = _fingerprint(tileset, views, segmenter_identity(segmenter) if identity is None else identity, config)
    state_path, state = _checkpoint_state(work, fingerprint)
    n_tiles = len(tileset.tiles)
    positions = {tile.name: t for t, tile in enumerate(tileset.tiles)}
    bar = tqdm(total=len(views), initial=state["merged"], desc="views", unit="view", disable=not progress)
    tbar = tqdm(total=n_tiles, desc="tiles", unit="tile", disable=not progress, leave=False)
    views_dir = work / "views"
    _remove_merged_views(views_dir, state["merged"])
    batches = [(a, min(a + batch_size, len(views))) for a in range(state["merged"], len(views), batch_size)]
    with _runner(scheduler, workers) as run:
        # a distributed scheduler gets the next batch's views while this batch's views finish and
        # its merges run (the merges first: a higher priority), so no worker waits at a batch's end;
        # the merges of a batch start after the previous batch's have finished (view order per tile)
        pipelined = hasattr(run, "submit")

        def views_of(i):
            calls = [(tileset, k, views[k], segmenter, images, config, str(work)) for k in range(*batches[i])]
            return run.submit(calls, fn=_view_task) if pipelined else calls
        pending = {0: views_of(0)} if batches else {}
        for i, (start, stop) in enumerate(batches):
            if pipelined and i + 1 < len(batches):
                pending[i + 1] = views_of(i + 1)
            reports = run.gather(pending.pop(i)) if pipelined else run(pending.pop(i), fn=_view_task)
            touched = sorted({positions[name] for r in reports for name in r["tiles"]})
            tbar.reset(total=len(touched))
            merges = [(tileset, t, start, stop, str(work), num_classes) for t in touched]
            for _ in (run.gather(run.submit(merges, fn=_merge_task, priority=1)) if pipelined
                      else run(merges, fn=_merge_task)):
                tbar.update()
            state = {"merged": stop, "reports": state["reports"] + [
                {k: r[k] for k in ("name", "seen", "labelled", "visibility", "culled")} for r in reports]}
            write_atomic(state_path, lambda tmp: tmp.write_text(json.dumps(state)))
            for k in range(start, stop):
                shutil.rmtree(views_dir / f"{k:06d}", ignore_errors=True)
            bar.update(stop - start)
            if not pipelined and i + 1 < len(batches):
                pending[i + 1] = views_of(i + 1)
        run([(tileset, t, str(work), num_classes, config.min_votes, config.min_agreement) for t in range(n_tiles)],
            fn=_resolve_task)
    bar.close()
    tbar.close()
    return [ViewReport(r["name"], r["seen"], r["labelled"], ViewVisibility(**{
        k: tuple(v) if isinstance(v, list) else v for k, v in r["visibility"].items()})) for r in state["reports"]]


def result_chunks(tileset: TileSet, work: str | os.PathLike, what: str = "result"):
    """Per input chunk, in input order: the (n,) per-point results of its points from the tiles'
    ``work/<what>/<tile>.npy`` (``result``: :data:`RESULT_DTYPE`; ``refined``: the refinement's).

    Examples
    --------
    Per-tile results put back into the input's order, two points a chunk:

    >>> import tempfile
    >>> from crossdomain.parallel.tiles import tile_points
    >>> work = Path(tempfile.mkdtemp())
    >>> ts = tile_points(np.c_[[5.0, 0.0, 6.0, 1.0], np.zeros(4), np.zeros(4)], work / "tiles", tile_size_m=3.0,
    ...                  chunk_points=2)
    >>> (work / "scores").mkdir()
    >>> for tile in ts.tiles:
    ...     np.save(work / "scores" / f"{tile.name}.npy", ts.xyz(tile)[:, 0] * 10)
    >>> [chunk.tolist() for chunk in result_chunks(ts, work, "scores")]
    [[50.0, 0.0], [60.0, 10.0]]
    """
    dtype = np.load(Path(work) / what / f"{tileset.tiles[0].name}.npy", mmap_mode="r").dtype if tileset.tiles \
        else RESULT_DTYPE
    for c in range(tileset.num_chunks):
        first = c * tileset.chunk_points
        n = min(tileset.chunk_points, tileset.num_points - first)
        out = np.zeros(max(n, 0), dtype)
        for tile in tileset.tiles:
            a, b = tile.chunk_starts[c], tile.chunk_starts[c + 1]
            if b > a:
                res = np.load(Path(work) / what / f"{tile.name}.npy", mmap_mode="r")
                out[tileset.index(tile, mmap=True)[a:b] - first] = res[a:b]
                del res
        yield out


def temporary_work(checkpoint: str | os.PathLike | None, near: str | os.PathLike):
    """The checkpoint folder, or a temporary folder beside ``near`` (removed on exit).

    Examples
    --------
    >>> out = Path(tempfile.mkdtemp()) / "labelled.laz"
    >>> with temporary_work(None, out) as work:
    ...     work.parent == out.parent.resolve(), work.name.startswith(".crossdomain-tiles-")
    (True, True)
    >>> work.exists()
    False
    >>> with temporary_work(out.parent / "checkpoint", out) as kept:
    ...     kept.name
    'checkpoint'
    """
    import contextlib

    if checkpoint is not None:
        return contextlib.nullcontext(Path(checkpoint))
    return _TempFolder(Path(near).resolve().parent)


class _TempFolder:
    def __init__(self, parent: Path):
        self.parent = parent

    def __enter__(self) -> Path:
        self.path = Path(tempfile.mkdtemp(prefix=".crossdomain-tiles-", dir=self.parent))
        return self.path

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


__all__ = ["RESULT_DTYPE", "merged_zbuffer", "result_chunks", "temporary_work", "transfer_tiled"]
