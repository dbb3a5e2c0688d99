"""``crossdomain demo``: the bridge workflow end to end on the built-in synthetic bridge.

Builds the scene, trains the scikit-image pixel classifier on the ground-truth masks of two
photos, segments every photo, transfers, refines, evaluates and writes the results. Stages, as
in Fig. 13 of the bridge paper:

- ``gt_masks_projected``: the ground-truth masks projected (the idealised result);
- ``predicted_projected``: the classifier's masks projected;
- ``region_growing`` and ``filtered``: the predicted labels after each refinement step.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.config import config_to_dict
from crossdomain.metrics import metrics_document
from crossdomain.pipelines.bridge.workflow import BridgeConfig, refine_labels
from crossdomain.refine.filters import FilterRuleWarning
from crossdomain.io.figures import confusion_image, labelled_figure, overview_cameras, photos_figure, stage_table
from crossdomain.synthetic.bridge import BridgeSceneConfig, make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, transfer_labels

DEMO_STAGES = ("gt_masks_projected", "predicted_projected", "outlier_removal", "region_growing", "filtered")


@dataclass(frozen=True)
class DemoConfig:
    """Scene, training photos and pipeline settings of the demo.

    Examples
    --------
    >>> config = DemoConfig(train_views=(0, 5), rf_estimators=10)
    >>> config.scene.image_width, config.bridge.k, config_to_dict(config)["train_views"]
    (320, 20, [0, 5])
    """

    scene: BridgeSceneConfig = BridgeSceneConfig()
    train_views: tuple[int, ...] = (1, 7)
    bridge: BridgeConfig = BridgeConfig()
    rf_estimators: int = 50


@dataclass(eq=False)
class DemoResult:
    """What :func:`run_demo` wrote: the folder, the metrics per stage, the stage table, the files.

    Attributes
    ----------
    out_dir : the output folder.
    metrics : {stage: metrics} for :data:`DEMO_STAGES` (``miou``, ``oa``, ``confusion``, ...).
    table : the per-stage table printed at the end of a run.
    files : every file written, ``run.json`` last.
    seconds : wall time of the run.

    Examples
    --------
    >>> res = DemoResult(out_dir=Path("demo"), metrics={"filtered": {"miou": 0.71}}, table="",
    ...                  files=[Path("demo/labelled.las"), Path("demo/run.json")])
    >>> res.metrics["filtered"]["miou"], [f.name for f in res.files], res.seconds
    (0.71, ['labelled.las', 'run.json'], 0.0)
    """

    out_dir: Path
    metrics: dict
    table: str
    files: list[Path] = field(default_factory=list)
    seconds: float = 0.0


def run_demo(out_dir: str | os.PathLike, *, config: DemoConfig = DemoConfig(), progress: bool = True,
             say: Callable[[str], None] = print) -> DemoResult:
    """Run the demo and write its outputs into ``out_dir`` (created; must not hold a previous run).

    Writes ``labelled.las`` and ``labelled.ply`` (every point with ``labels`` = final stage,
    ``labels_<stage>`` for each stage, ``truth``, ``confidence``, ``votes``, ``views``),
    ``metrics.json`` (a :func:`~crossdomain.metrics.metrics_document`), ``confusion.png`` (final stage),
    ``feature_histograms.png``, ``render_aerial.png`` / ``render_side.png`` (final labels) and
    ``truth_aerial.png``, ``photos.png`` (every photo with its predicted mask) and
    ``config.yaml`` (everything that made the run).

    Examples
    --------
    A run (``crossdomain demo``) writes the files above; the folder and the training photos are
    checked before anything is built:

    >>> import tempfile
    >>> run_demo(Path(tempfile.mkdtemp()), config=DemoConfig(train_views=(1, 12)))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: train_views: expected indices in 0..11, got [1, 12]
    >>> full = Path(tempfile.mkdtemp()); _ = (full / "old.txt").write_text("a previous run")
    >>> run_demo(full)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: out_dir: ... exists and is not empty; choose a new folder
    """
    from crossdomain.refine import compute_features, knn_graph

    t0 = time.perf_counter()
    clock = _StageClock()
    out, n_views = _new_out_dir(out_dir, config)
    # with a cold kernel cache, a second process compiles the kernels of the later stages on a
    # tiny bridge while this one builds the scene and trains (no GIL or compiler lock shared)
    warm_up = _start_warm_up(config)

    say(f"building the synthetic bridge ({config.scene.density_per_m2:g} points/m2, {n_views} photos)...")
    scene = make_bridge_scene(config.scene)
    cloud, cm, views = scene.cloud, scene.class_map, scene.views
    truth = cloud.fields["labels"].astype(np.int64)
    say(f"  {len(cloud):,} points")
    clock.lap("scene")

    say(f"training the pixel classifier on photos {', '.join(views[i].name for i in config.train_views)}...")
    predicted = _segment_photos(config, views, cm, progress)
    clock.lap("training and segmentation")

    _finish_warm_up(warm_up)
    say("projecting labels (z-buffer visibility, multi-view voting)...")
    tcfg = config.bridge.transfer
    gt = transfer_labels(cloud, views, PrecomputedSegmentations(cm, {v.name: v.mask for v in views}),
                         config=tcfg, progress=progress)
    pred = transfer_labels(cloud, views, PrecomputedSegmentations(cm, predicted), config=tcfg, progress=progress)
    clock.lap("projection and voting")

    say("refining: features, region growing, quantile filtering...")
    graph = knn_graph(cloud.xyz, k=config.bridge.k)
    features = compute_features(cloud.xyz, graph=graph)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FilterRuleWarning)   # said below, once
        ref = refine_labels(pred.cloud, cm, config=config.bridge, labels=pred.cloud.fields["labels"],
                            features=features, graph=graph, truth=truth)
    for message in ref.warnings:
        say(f"  warning: {message}")
    clock.lap("refinement")

    stages = {"gt_masks_projected": gt.cloud.fields["labels"], "predicted_projected": pred.cloud.fields["labels"],
              **ref.stages}
    seen = pred.cloud.fields["views"] > 0
    doc = metrics_document(stages, truth, class_names=cm.names, seen=seen, views=len(views))
    metrics = doc["stages"]
    for name, extra in ref.stage_report(cm.names).items():  # per-stage extras: counts per rule, ...
        metrics[name].update(extra)
    table = stage_table(metrics, cm.names, classes=list(range(1, len(cm))))

    say("writing results...")
    labelled = pred.cloud.copy()
    for name, lab in stages.items():
        labelled.set_field(f"labels_{name}", lab)
    labelled.set_field("labels", ref.labels)
    labelled.set_field("truth", truth.astype(np.int32))
    labelled.set_field("region", ref.regions.astype(np.int32))
    files = _write_results(out, config, labelled, cm, views, predicted, doc, features)
    (out / "summary.txt").write_text(table + "\n\n" + ref.summary(cm.names, stages["predicted_projected"]) + "\n")
    files.append(out / "summary.txt")
    clock.lap("writing results")
    files.append(_write_manifest(out, files, cloud, cm, views, predicted, clock.laps))
    return DemoResult(out_dir=out, metrics=metrics, table=table, files=files, seconds=time.perf_counter() - t0)


def _new_out_dir(out_dir: str | os.PathLike, config: DemoConfig) -> tuple[Path, int]:
    """``(folder, number of photos)``: the checked, created output folder of :func:`run_demo`."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValidationError(f"out_dir: {out} is a file; give a folder (new or empty)")
    if out.exists() and any(out.iterdir()):
        raise ValidationError(f"out_dir: {out} exists and is not empty; choose a new folder")
    n_views = len(config.scene.scan_positions_xy) * len(config.scene.yaw_offsets_deg)
    if not config.train_views or any(not 0 <= i < n_views for i in config.train_views):
        raise ValidationError(f"train_views: expected indices in 0..{n_views - 1}, got {list(config.train_views)}")
    out.mkdir(parents=True, exist_ok=True)
    return out, n_views


def _segment_photos(config: DemoConfig, views: list, cm: ClassMap, progress: bool) -> dict[str, np.ndarray]:
    """The pixel classifier trained on the training photos' masks; ``{photo name: (H, W) labels}`` of every photo."""
    from tqdm.auto import tqdm

    from crossdomain.segmenters.pixel_rf import train_pixel_classifier

    segmenter = train_pixel_classifier([views[i].image for i in config.train_views],
                                       [views[i].mask for i in config.train_views], class_map=cm,
                                       n_estimators=config.rf_estimators, seed=config.scene.seed, n_jobs=2)
    segmenter.classifier.set_params(n_jobs=None)  # trees fit in parallel (same trees); predictions in one order
    return {v.name: segmenter.segment(v.image).label_image()
            for v in tqdm(views, desc="segmenting", unit="photo", disable=not progress)}


def _write_results(out: Path, config: DemoConfig, labelled: PointCloud, cm: ClassMap, views: list,
                   predicted: dict[str, np.ndarray], doc: dict, features: dict) -> list[Path]:
    """Write the labelled clouds, metrics, pictures and config of :func:`run_demo`; the paths written."""
    from crossdomain.io import write_cloud, write_image
    from crossdomain.io.atomic import write_atomic
    from crossdomain.io.config import save_config
    from crossdomain.refine import write_feature_histograms

    files: list[Path] = []
    for suffix in (".las", ".ply"):
        files.append(write_cloud(labelled, out / f"labelled{suffix}", class_map=cm))
    files.append(write_atomic(out / "metrics.json", lambda tmp: tmp.write_text(json.dumps(doc, indent=2))))
    files.append(write_image(out / "confusion.png", confusion_image(doc["stages"]["filtered"]["confusion"], cm.names,
                                                                     stage="filtered")))
    files.append(write_feature_histograms(features, out / "feature_histograms.png"))
    xyz, final, truth, n = labelled.xyz, labelled.fields["labels"], labelled.fields["truth"], len(labelled)
    for name, cam, pose in overview_cameras(xyz):
        files.append(write_image(out / f"render_{name}.png", labelled_figure(
            xyz, final, cm, cam, pose, colors=labelled.fields["colors"],
            title=f"Final labels (stage 'filtered') of the {n:,} points, {name} view")))
        if name == "aerial":
            files.append(write_image(out / "truth_aerial.png", labelled_figure(
                xyz, truth, cm, cam, pose, title=f"Ground-truth labels of the {n:,} points, {name} view")))
    trained = ", ".join(views[i].name for i in config.train_views)
    files.append(write_image(out / "photos.png", photos_figure(
        [v.image for v in views], [predicted[v.name] for v in views],
        [v.name + (" (training)" if i in config.train_views else "") for i, v in enumerate(views)], cm,
        title=f"All {len(views)} photos (top) and their predicted masks (bottom): the pixel classifier trained on "
              f"the ground-truth masks of {trained}")))
    files.append(save_config(config, out / "config.yaml"))
    return files


#: Kernels of the stages after the scene; when the cache holds them all, no warm-up runs.
_LATE_KERNELS = (("crossdomain.refine._knn", "_knn_cells"), ("crossdomain.refine._pca", "_pca_range"),
                 ("crossdomain.refine.regions", "_union_parts"), ("crossdomain.transfer._vote_kernels", "_first_pass"),
                 ("crossdomain.geometry._ckernels", "_close_enclosed_rows"))


def _kernels_cached() -> bool:
    """True when numba's cache holds an entry of the current source for every _LATE_KERNELS
    (numba's private cache index; any doubt counts as not cached)."""
    import importlib

    try:
        for module, name in _LATE_KERNELS:
            kernel = getattr(importlib.import_module(module), name)
            if not kernel._cache._cache_file._load_index():
                return False
        return True
    except Exception:  # noqa: BLE001 - a numba without these internals: warm up
        return False


def _start_warm_up(config: DemoConfig) -> subprocess.Popen | None:
    """Start :func:`_warm_up_main` in a child process unless the kernels are cached.

    The child fills the same cache (``NUMBA_CACHE_DIR`` is inherited); the demo loads its
    kernels from there once :func:`_finish_warm_up` returned. Compiling in a thread instead
    would wait on numba's compiler lock while this process compiles the scene's kernels."""
    if _kernels_cached():
        return None
    try:
        child = subprocess.Popen([sys.executable, "-c", "from crossdomain.pipelines.bridge.demo import _warm_up_main; "
                                  "_warm_up_main()"], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        child.stdin.write(pickle.dumps(config))
        child.stdin.close()
        return child
    except Exception:  # noqa: BLE001 - compiling ahead is an optimisation only
        return None


def _finish_warm_up(child: subprocess.Popen | None, timeout_s: float = 600.0) -> None:
    """Wait for the warm-up child (compiling the same kernels here at the same time would only
    repeat its work); a child that fails or hangs only means the kernels compile on first use."""
    if child is None:
        return
    try:
        child.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


def _warm_up_main() -> None:
    """Child process of :func:`_start_warm_up`: :func:`_warm_up` with the pickled
    :class:`DemoConfig` read from stdin."""
    _warm_up(pickle.loads(sys.stdin.buffer.read()))


def _warm_up(config: DemoConfig) -> None:
    """Run kNN and features on random points, then transfer, kNN, features and refinement on
    a tiny bridge, so numba compiles and caches the kernels of those stages for the demo's own
    argument types. The kNN comes first: it needs no scene, and by the time the tiny bridge is
    built the demo has cached the renderer's kernels (this process then loads them)."""
    from crossdomain.refine import compute_features, knn_graph

    xyz = np.random.default_rng(0).random((4000, 3)) * np.array([40.0, 30.0, 10.0])
    compute_features(xyz, graph=knn_graph(xyz, k=config.bridge.k))
    scene = config.scene
    tiny = replace(scene, density_per_m2=4.0, vegetation_clumps=2, vegetation_points=40, image_width=48,
                   image_height=36, focal_px=scene.focal_px * 48 / scene.image_width,
                   scan_positions_xy=scene.scan_positions_xy[:2], yaw_offsets_deg=scene.yaw_offsets_deg[:1])
    bridge = make_bridge_scene(tiny)
    cloud, views, class_map = bridge.cloud, bridge.views, bridge.class_map
    res = transfer_labels(cloud, views, PrecomputedSegmentations(class_map, {v.name: v.mask for v in views}),
                          config=config.bridge.transfer, progress=False)
    graph = knn_graph(cloud.xyz, k=config.bridge.k)
    features = compute_features(cloud.xyz, graph=graph)
    # no filter rules: they run no compiled kernel, and would warn about the tiny cloud
    refine_labels(res.cloud, class_map, config=replace(config.bridge, rules=()), labels=res.cloud.fields["labels"],
                  features=features, graph=graph)


class _StageClock:
    """Seconds per stage, in the order the stages ran."""

    def __init__(self) -> None:
        self.laps: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.laps[stage] = now - self._t
        self._t = now


#: Titles of the demo's pictures in its run manifest (and so in its report).
_PICTURE_TITLES = {
    "confusion.png": "Confusion matrix of the final (filtered) stage",
    "feature_histograms.png": "PCA features of the cloud with the filter thresholds",
    "render_aerial.png": "Final labels, aerial view",
    "render_side.png": "Final labels, side view",
    "truth_aerial.png": "Ground truth, aerial view",
    "photos.png": "Photos with their predicted masks",
}


def _write_manifest(out: Path, files: list[Path], cloud, class_map, views, predicted: dict, timings: dict) -> Path:
    from crossdomain.io.runs import view_entry, write_run_manifest, write_view_thumbnails

    entries = []
    for v in views:
        photo, mask = write_view_thumbnails(out / "views", v.name, v.image, predicted[v.name], class_map)
        entries.append(view_entry(v, image=photo, mask=mask, mask_source="predicted by the pixel classifier"))
    pictures = [(f, _PICTURE_TITLES[f.name]) for f in files if f.name in _PICTURE_TITLES]
    return write_run_manifest(out / "run.json", command="demo", class_map=class_map, cloud=out / "labelled.ply",
                              inputs=[{"path": "synthetic bridge (crossdomain.synthetic.bridge)", "points": len(cloud)}],
                              views=entries, metrics=out / "metrics.json", config=out / "config.yaml",
                              pictures=pictures, timings_s=timings)


def small_demo_config() -> DemoConfig:
    """A reduced demo for tests and quick looks (about a quarter of the points, 6 photos).

    Examples
    --------
    >>> config = small_demo_config()
    >>> scene = config.scene
    >>> len(scene.scan_positions_xy) * len(scene.yaw_offsets_deg), (scene.image_width, scene.image_height)
    (6, (160, 120))
    >>> scene.density_per_m2, config.train_views, config.rf_estimators
    (30.0, (1, 4), 20)
    """
    return DemoConfig(scene=BridgeSceneConfig(density_per_m2=30.0, vegetation_clumps=12, vegetation_points=300,
                                              image_width=160, image_height=120, focal_px=115.0,
                                              scan_positions_xy=((-9.0, -11.0), (0.0, -12.5), (9.0, -11.0)),
                                              yaw_offsets_deg=(-28.0, 28.0)),
                      train_views=(1, 4), bridge=BridgeConfig(min_region_size=20, min_labelled_points=5),
                      rf_estimators=20)


__all__ = ["DEMO_STAGES", "DemoConfig", "DemoResult", "run_demo", "small_demo_config", "config_to_dict"]
