"""Label transfer with the views spread over Dask tasks, checkpointed, identical to one process.

The expensive part of transfer is per view (segment the photo, z-buffer, look labels up); the
vote table is a sum over views. Each view therefore becomes one Dask task that returns its
sparse votes (the rows of the points it saw), and the driver adds them to the table **in the
views' order**. A view adds at most one vote per (point, class), so adding a view's partial
table (``0 + w = w`` exactly) to the running table is the same floating-point operation as
accumulating that view in place: the table, and so every label, is bit for bit the one a
single-process :func:`~crossdomain.transfer.labels.transfer_labels` gives, whatever the
scheduler, the number of workers or the order in which tasks finish.

Schedulers (``scheduler=``): ``"sync"`` (one thread, for debugging and small inputs),
``"threads"`` (a thread pool in this process; the kernels release the GIL), ``"local"`` (a
``dask.distributed`` LocalCluster of worker processes on this machine) or ``"tcp://HOST:PORT"``
(an existing distributed scheduler: its workers must see the image folder at the same path).
Lost workers are handled by Dask itself: their tasks are recomputed elsewhere, and since a
task is a pure function of its inputs the result does not change.

Checkpoints: with ``checkpoint=DIR`` the table is saved atomically after every batch of views
(``DIR/votes.npz``) beside a fingerprint of the inputs (``DIR/checkpoint.json``: the cloud's
size and a hash of its coordinates, the views, the segmenter (its SPEC, classes, remap and mask
values, and a hash of the content of the files it names) and the transfer config). A run
killed at any moment and started again with the same inputs resumes after the last saved batch
and ends with the same table; other inputs are refused with one line.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.transfer.labels import TransferConfig, ViewReport, accumulate_views
from crossdomain.transfer.votes import VoteTable

SCHEDULERS = ("sync", "threads", "local")


@dataclass(frozen=True)
class SegmenterSpec:
    """A segmenter named by its SPEC, built once per worker process instead of being shipped to it.

    Examples
    --------
    >>> spec = SegmenterSpec("hf:nvidia/segformer-b0-finetuned-ade-512-512", remap=(("road", "ground"),),
    ...                      class_names=("ground",))
    >>> spec.device, spec.identity()["remap"]
    ('cpu', [['road', 'ground']])
    """

    spec: str
    device: str = "cpu"
    class_names: tuple[str, ...] | None = None
    #: ``--remap`` as (model class, target class) pairs: ``class_names`` are then the targets.
    remap: tuple[tuple[str, str], ...] | None = None
    #: ``--mask-values`` of a ``masks:`` SPEC.
    mask_values: str | None = None

    def identity(self) -> dict:
        """What the checkpoint fingerprint holds of this segmenter: every field, and the SHA-1 of
        the content of each file the SPEC names (a ``python:`` module, a ``masks:`` or ``hf:``
        folder, a weights or model file), so that another segmenter behind the same path is seen.

        Examples
        --------
        >>> SegmenterSpec("masks:no/such/dir", class_names=("bg", "crack")).identity()["files"]
        {}
        """
        return {"spec": self.spec, "device": self.device,
                "class_names": None if self.class_names is None else list(self.class_names),
                "remap": None if self.remap is None else [list(pair) for pair in self.remap],
                "mask_values": self.mask_values, "files": spec_files_sha1(self.spec)}

    def build(self) -> Any:
        from crossdomain._threads import pin_late_libraries

        seg = _build_segmenter(self.spec, self.device, self.class_names, self.remap, self.mask_values)
        pin_late_libraries()   # a model's torch, loaded after the worker was pinned, gets the same share
        return seg


def spec_files_sha1(spec: str) -> dict[str, str]:
    """SHA-1 of each file or folder (all its files, by relative path) that a segmenter SPEC names.

    The argument is split at its colons; a part that is an existing path, or the importable
    module of a ``python:module:callable`` SPEC, is hashed. Keys are the parts as written.

    Examples
    --------
    The hash follows the content of the masks folder, not its name:

    >>> import tempfile
    >>> masks = Path(tempfile.mkdtemp())
    >>> _ = (masks / "a.png").write_bytes(b"mask one")
    >>> before = spec_files_sha1(f"masks:{masks}")
    >>> _ = (masks / "a.png").write_bytes(b"mask two")
    >>> list(before) == [str(masks)], len(before[str(masks)]), spec_files_sha1(f"masks:{masks}") == before
    (True, 40, False)
    """
    import importlib.util

    kind, _, arg = spec.partition(":")
    parts = arg.split(":")
    out: dict[str, str] = {}
    for i, part in enumerate(parts):
        path = Path(part) if part else None
        if (path is None or not path.exists()) and kind == "python" and i == 0 and len(parts) > 1:
            try:
                found = importlib.util.find_spec(part)
            except (ImportError, ValueError):
                found = None
            path = Path(found.origin) if found is not None and found.origin not in (None, "built-in", "frozen") else None
        if path is not None and path.exists():
            out[part] = _path_sha1(path)
    return out


def _path_sha1(path: Path) -> str:
    digest = hashlib.sha1()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        digest.update(str(f.relative_to(path) if f != path else f.name).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        digest.update(b"\0")
    return digest.hexdigest()


def segmenter_identity(segmenter: Any) -> Any:
    """The segmenter part of a checkpoint fingerprint: :meth:`SegmenterSpec.identity` for a SPEC;
    for an object, its type, name and class names (an object built from a SPEC is better named
    by the SPEC: pass ``identity=``).

    Examples
    --------
    >>> from crossdomain.core import ClassMap
    >>> from crossdomain.transfer.labels import PrecomputedSegmentations
    >>> segmenter_identity(PrecomputedSegmentations(ClassMap(("deck", "rail")), {}))
    {'type': 'PrecomputedSegmentations', 'name': '', 'class_names': ['deck', 'rail']}
    >>> segmenter_identity(SegmenterSpec("masks:none/here"))["spec"]
    'masks:none/here'
    """
    if isinstance(segmenter, SegmenterSpec):
        return segmenter.identity()
    class_map = getattr(segmenter, "class_map", None)
    return {"type": type(segmenter).__name__, "name": str(getattr(segmenter, "name", "")),
            "class_names": None if class_map is None else list(class_map.names)}


@lru_cache(maxsize=4)
def _build_segmenter(spec: str, device: str, class_names: tuple[str, ...] | None,
                     remap: tuple[tuple[str, str], ...] | None = None, mask_values: str | None = None) -> Any:
    from crossdomain.core.classmap import ClassMap
    from crossdomain.segmenters import get_segmenter

    classes = ClassMap(class_names) if class_names else None
    if remap is not None:
        seg = get_segmenter(spec, device=device, remap_to=classes, remap=dict(remap))
    else:
        seg = get_segmenter(spec, device=device, class_map=classes)
    if mask_values is not None:
        from crossdomain.segmenters.masks import parse_mask_values

        seg.values = parse_mask_values(mask_values, seg.class_map)
    return seg


def _view_task(points_in_world: np.ndarray, view: Any, segmenter: Any, images: Any, config: TransferConfig,
               normals: np.ndarray | None, observations: Any = None) -> tuple:
    """One view's votes as the rows it touched: (rows, votes (R, C) float64, seen (R,) int32,
    voters (R,) int32, view fingerprint, report)."""
    seg = segmenter.build() if isinstance(segmenter, SegmenterSpec) else segmenter
    table = VoteTable(len(points_in_world), len(seg.class_map))
    [report] = accumulate_views(table, points_in_world, [view], seg, images, config=config, normals=normals,
                                observations=observations, progress=False)
    rows = np.flatnonzero(table.views)
    return rows, table.votes[rows], table.views[rows], table.voters[rows], table.view_fingerprints[view.name], report


def _coordinates_sha1(points_in_world: np.ndarray) -> str:
    """SHA-1 of all coordinates: any edit or reordering of the cloud changes it."""
    return hashlib.sha1(np.ascontiguousarray(points_in_world, dtype=np.float64).tobytes()).hexdigest()


def _fingerprint(points_in_world, views, seg: Any, config: TransferConfig) -> dict:
    return {"format": "crossdomain.checkpoint/2",
            "cloud": {"points": int(len(points_in_world)), "xyz_sha1": _coordinates_sha1(points_in_world)},
            "views": [{"name": v.name, "camera": v.camera.to_dict(), "cam_from_world": v.cam_from_world.to_dict()}
                      for v in views],
            "segmenter": seg, "transfer": config.to_dict()}


def _load_checkpoint(folder: Path, fingerprint: dict, num_points: int, num_classes: int) -> VoteTable:
    from crossdomain.io.atomic import write_atomic

    folder.mkdir(parents=True, exist_ok=True)
    meta, votes = folder / "checkpoint.json", folder / "votes.npz"
    if meta.is_file():
        try:
            old = json.loads(meta.read_text())
        except json.JSONDecodeError:
            raise ValidationError(f"--checkpoint: {meta} is not a crossdomain checkpoint (invalid JSON)") from None
        if old != fingerprint:
            what = [k for k in fingerprint if old.get(k) != fingerprint[k]]
            raise ValidationError(f"--checkpoint: {folder} holds a run with other inputs ({', '.join(what)} differ); "
                                  "use another folder or delete it")
        if votes.is_file():
            table = VoteTable.load(votes)
            if (table.num_points, table.num_classes) != (num_points, num_classes):
                raise ValidationError(f"--checkpoint: {votes} holds {table.num_points} x {table.num_classes} votes, "
                                      f"expected {num_points} x {num_classes}")
            return table
    else:
        write_atomic(meta, lambda tmp: tmp.write_text(json.dumps(fingerprint, indent=1)))
    return VoteTable(num_points, num_classes)


@contextlib.contextmanager
def _runner(scheduler: str, workers: int | None) -> Iterator[Callable[[list[tuple]], list]]:
    """A function ``run(calls, fn=_view_task)`` that runs ``fn`` on each argument tuple of ``calls``
    as Dask tasks and returns their results in order. On a distributed scheduler it also has
    ``run.submit(calls, fn, priority=0)`` (futures, returned at once; a higher priority runs
    first, equal ones in submission order) and ``run.gather(futures)``."""
    try:
        import dask
        import distributed  # noqa: F401
    except ImportError:
        raise ValidationError("--scheduler: Dask is not installed; pip install 'crossdomain[dask]'") from None
    if scheduler in ("sync", "threads"):

        import uuid

        def run(calls, fn=_view_task):
            # arguments as opaque graph nodes: Dask would otherwise walk every tuple and dataclass in them
            opaque: dict[int, Any] = {}
            for args in calls:
                for a in args:
                    if id(a) not in opaque:
                        opaque[id(a)] = dask.delayed(a, name=f"arg-{uuid.uuid4().hex}", traverse=False)
            tasks = [dask.delayed(fn, pure=False)(*(opaque[id(a)] for a in args)) for args in calls]
            return list(dask.compute(*tasks, scheduler=scheduler, num_workers=workers))
        from crossdomain._threads import available_cores, set_kernel_threads
        from crossdomain.parallel.workers import share

        # task threads share the cores: each one's kernels get cores // threads
        threads = 1 if scheduler == "sync" else workers or available_cores()
        previous = set_kernel_threads(share(available_cores(), threads)) if threads > 1 else None
        try:
            yield run
        finally:
            if threads > 1:
                set_kernel_threads(previous)
        return
    from distributed import Client, LocalCluster

    from crossdomain._threads import available_cores
    from crossdomain.parallel.workers import register

    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers or available_cores(), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        client.wait_for_workers(len(cluster.workers))
    elif scheduler.startswith("tcp://"):
        cluster, client = None, Client(scheduler)
    else:
        raise ValidationError(f"--scheduler: {scheduler!r}: expected one of {list(SCHEDULERS)} or tcp://HOST:PORT")
    register(client)   # each worker's kernels on its share of its machine's cores
    scattered: dict[int, Any] = {}

    def submit(calls, fn=_view_task, priority=0):
        futures = []
        for args in calls:
            sent = []
            for a in args:   # the cloud, its normals and observations travel to each worker once
                if isinstance(a, np.ndarray) or hasattr(a, "points_of"):
                    if id(a) not in scattered:
                        scattered[id(a)] = client.scatter(a, broadcast=True)
                    a = scattered[id(a)]
                sent.append(a)
            futures.append(client.submit(fn, *sent, pure=False, retries=2, priority=priority))
        return futures

    def run(calls, fn=_view_task):
        return client.gather(submit(calls, fn))
    # tasks in flight across calls (a pipelined driver): futures now, results later, in order
    run.submit, run.gather = submit, client.gather
    try:
        yield run
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def transfer_votes_parallel(table: VoteTable | None, points_in_world: np.ndarray, views: Sequence[Any], segmenter: Any,
                            images: Any, *, config: TransferConfig = TransferConfig(), normals: np.ndarray | None = None,
                            observations: Any = None, scheduler: str = "sync", workers: int | None = None, batch_size: int = 8,
                            checkpoint: str | os.PathLike | None = None, identity: Any = None,
                            progress: bool = True) -> tuple[VoteTable, list[ViewReport]]:
    """Accumulate the votes of ``views`` with Dask (module docstring); the result equals one process's.

    Parameters
    ----------
    table : a table to add to (a resumed ``--votes`` file), or None for a new one.
    points_in_world : (N, 3) float64.
    views : objects with ``name``, ``camera``, ``cam_from_world``.
    segmenter : a segmenter object (threads / sync / picklable ones on a cluster) or a
        :class:`SegmenterSpec` that each worker builds for itself.
    images : folder of the photos (the same path on every worker) or a name -> RGB mapping.
    scheduler : ``"sync"``, ``"threads"``, ``"local"`` or ``"tcp://HOST:PORT"``.
    workers : threads or worker processes (``"threads"`` / ``"local"``); default: one per core.
    batch_size : views per batch; the checkpoint is written after each batch.
    checkpoint : folder for the checkpoint; None keeps nothing.
    identity : what names the segmenter in the checkpoint's fingerprint (JSON-able); default
        :func:`segmenter_identity` (the CLI passes its SPEC's, so that the content of the
        files it names, ``--classes``, ``--remap`` and ``--mask-values`` are part of it).
    observations : the cloud's tracks or ``.vis`` (:class:`~crossdomain.core.observations.Observations`),
        used as ``config.visibility`` says.

    Returns
    -------
    (table, reports of the views computed in this call, in view order).

    Examples
    --------
    Four points seen by two views, one batch each, checkpointed; a second call resumes and has
    nothing left to compute:

    >>> import tempfile
    >>> from crossdomain.core import ClassMap, Rigid3
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.io.cameras import RigView
    >>> from crossdomain.transfer.labels import PrecomputedSegmentations
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> points = np.c_[np.arange(4.0) - 1.5, np.zeros(4), np.full(4, 2.0)]
    >>> views = [RigView("a.png", cam, Rigid3.identity()), RigView("b.png", cam, Rigid3.identity())]
    >>> masks = PrecomputedSegmentations(ClassMap(("deck", "rail")), {"a.png": [[0, 0, 1, 1]] * 3,
    ...                                                                "b.png": [[0, 1, 1, 1]] * 3})
    >>> checkpoint = Path(tempfile.mkdtemp())
    >>> table, reports = transfer_votes_parallel(None, points, views, masks, None, batch_size=1,
    ...                                          checkpoint=checkpoint, progress=False)
    >>> table.votes.tolist(), [r.labelled for r in reports]
    ([[2.0, 0.0], [1.0, 1.0], [0.0, 2.0], [0.0, 2.0]], [4, 4])
    >>> again, more = transfer_votes_parallel(None, points, views, masks, None, checkpoint=checkpoint, progress=False)
    >>> again.views_done, more
    (['a.png', 'b.png'], [])
    """
    from tqdm.auto import tqdm

    from crossdomain.core.validation import as_points

    points_in_world = as_points(points_in_world, name="points_in_world")
    if batch_size < 1:
        raise ValidationError(f"batch_size: expected >= 1, got {batch_size}")
    local = segmenter.build() if isinstance(segmenter, SegmenterSpec) else segmenter
    class_map = local.class_map
    if not isinstance(images, Mapping) and images is not None and hasattr(local, "mask_paths"):
        local.mask_paths([Path(images) / v.name for v in views])  # one mask per photo, checked across all views
    if checkpoint is not None:
        seg_id = segmenter_identity(segmenter) if identity is None else identity
        saved = _load_checkpoint(Path(checkpoint), _fingerprint(points_in_world, views, seg_id, config),
                                 len(points_in_world), len(class_map))
        if table is None or saved.views_done:
            table = saved
    if table is None:
        table = VoteTable(len(points_in_world), len(class_map))
    table.bind(points_in_world, class_map)
    table.check(views=views)
    pending = [v for v in views if v.name not in table.views_done]
    reports: list[ViewReport] = []
    bar = tqdm(total=len(views), initial=len(views) - len(pending), desc="views", unit="view", disable=not progress)
    with _runner(scheduler, workers) as run:
        for start in range(0, len(pending), batch_size):
            batch = pending[start:start + batch_size]
            results = run([(points_in_world, v, segmenter, images, config, normals, observations) for v in batch])
            for view, (rows, votes, seen, voters, fingerprint, report) in zip(batch, results):
                table.votes[rows] += votes
                table.views[rows] += seen
                table.voters[rows] += voters
                table.views_done.append(view.name)
                table.view_fingerprints[view.name] = fingerprint
                reports.append(report)
            if checkpoint is not None:
                table.save(Path(checkpoint) / "votes.npz")
            bar.update(len(batch))
    bar.close()
    return table, reports


__all__ = ["SCHEDULERS", "SegmenterSpec", "segmenter_identity", "spec_files_sha1", "transfer_votes_parallel"]
