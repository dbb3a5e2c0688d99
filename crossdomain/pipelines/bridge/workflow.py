"""The bridge / survey workflow: photos -> z-buffer label projection with voting -> region
growing -> quantile filtering (Martens, Blut, Blankenbach: cross-domain matching for semantic
point cloud segmentation based on image segmentation and geometric reasoning).

Every stage's labels are kept, so a run can be scored stage by stage as in the paper's Fig. 13.
The defaults of :class:`BridgeConfig` are the paper's where it gives them (k-nearest
neighbourhoods, the nearest-neighbour outlier check, planarity-sorted seeds, curvature and
verticality growth constraints, the 75 % quantile filter rules); its thresholds, which the paper
leaves to the user, are ours: the table "Bridge workflow parameters" in docs/refine.md gives the
paper's value, ours and why for each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.refine.filters import BRIDGE_RULES, FilterRule
from crossdomain.transfer.labels import TransferConfig, transfer_labels
from crossdomain.io.config import ConfigFile

STAGES = ("projected", "outlier_removal", "region_growing", "filtered")


@dataclass(frozen=True)
class BridgeConfig(ConfigFile):
    """Settings of the bridge chain (serialisable to YAML/JSON, echoed into every output).

    Attributes
    ----------
    transfer : label projection and voting (:class:`~crossdomain.transfer.labels.TransferConfig`).
    k : neighbourhood size of the kNN graph shared by features and region growing.
    curvature_threshold : largest curvature (``curvature_feature``) difference along a growth edge.
    verticality_threshold_deg : largest verticality difference along a growth edge.
    min_region_size : regions with fewer points are discarded (the paper's vegetation case).
    outlier_distance_m : points whose nearest other point is farther than this are outliers
        (the paper's check before the 3D stage): they lose their label (-1), join no region and
        are never filtered; None turns the check off.
    min_labelled_points, min_labelled_fraction : evidence a region needs to take a class.
    curvature_feature : ``"surface_variation"`` (l3 / S) or ``"curvature"`` (l1 / S, eq. 3).
    background_competes : a region keeps its points' own labels when more of them were projected
        as background than as its winning class. The paper counts only component labels (it
        assumes masks with very few false positives); with a real segmenter a few stray component
        labels would otherwise take over a whole ground region.
    rules : quantile filter rules (the paper's by default). A rule naming classes the class map
        lacks applies to those it has (a warning names the others; see
        :func:`~crossdomain.refine.filters.filter_labels`).
    filter_max_class_share : a rule that would relabel more than this share of a class's
        labelled points leaves the class alone, with a warning (thin classes such as railings
        are "curved" everywhere); 1.0 is the paper's behaviour.

    Examples
    --------
    >>> config = BridgeConfig(k=10, outlier_distance_m=None)
    >>> config.k, config.min_region_size, len(config.rules)
    (10, 50, 2)
    >>> BridgeConfig(filter_max_class_share=0.0)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: filter_max_class_share: expected a share in (0, 1], got 0.0
    """

    transfer: TransferConfig = TransferConfig()
    k: int = 20
    outlier_distance_m: float | None = 1.0
    curvature_threshold: float = 0.02
    verticality_threshold_deg: float = 10.0
    min_region_size: int = 50
    min_labelled_points: int = 10
    min_labelled_fraction: float = 0.0
    curvature_feature: str = "surface_variation"
    background_competes: bool = True
    rules: tuple[FilterRule, ...] = BRIDGE_RULES
    filter_max_class_share: float = 0.5

    def __post_init__(self) -> None:
        d = self.outlier_distance_m
        if d is not None and (isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0):
            raise ValidationError(f"outlier_distance_m: expected a distance > 0 in metres or None (off), got {d!r}")
        s = self.filter_max_class_share
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 < s <= 1:
            raise ValidationError(f"filter_max_class_share: expected a share in (0, 1], got {s!r}")


@dataclass(eq=False)
class RefineResult:
    """Labels after refinement, each stage's labels, the features and the regions.

    Attributes
    ----------
    labels : (N,) int32 final labels.
    stages : (N,) int32 labels per stage: ``outlier_removal``, ``region_growing``, ``filtered``.
    features, regions : the PCA features and the region id per point (-1 none).
    inliers : (N,) bool, kept by the outlier check.
    filter : :class:`~crossdomain.refine.filters.FilterOutcome` (per rule and class removals).
    warnings : rules skipped for a class (also issued as ``FilterRuleWarning``).

    Examples
    --------
    A 4 m board of 1600 points of which 300 were labelled, and a stray point 5 m above it:

    >>> plane = np.stack(np.meshgrid(np.arange(40) * 0.1, np.arange(40) * 0.1, [0.0]), -1).reshape(-1, 3)
    >>> xyz = np.concatenate([plane, [[2.0, 2.0, 5.0]]])
    >>> labels = np.full(len(xyz), -1, np.int32); labels[:300] = 1; labels[-1] = 1
    >>> res = refine_labels(PointCloud(xyz), ClassMap(("background", "board")), labels=labels,
    ...                     config=BridgeConfig(rules=()))
    >>> {name: int((stage == 1).sum()) for name, stage in res.stages.items()}
    {'outlier_removal': 300, 'region_growing': 1600, 'filtered': 1600}
    >>> int(res.regions.max()) + 1, int((~res.inliers).sum()), res.warnings
    (1, 1, [])
    >>> print(res.summary(("background", "board")))
    points per class after each stage
    class           outlier_removal   region_growing         filtered
    background                    0                0                0
    board                       300            1,600            1,600
    unlabelled                1,301                1                1
    outliers (nearest point farther than the limit): 1
    """

    labels: np.ndarray
    stages: dict[str, np.ndarray]
    features: dict[str, np.ndarray]
    regions: np.ndarray
    inliers: np.ndarray | None = None
    filter: Any = None
    warnings: list = field(default_factory=list)

    def stage_report(self, class_names: Sequence[str], projected: np.ndarray | None = None) -> dict:
        """Per stage: ``class_counts`` {class: points} (``unlabelled`` for -1), plus ``outliers``
        (points removed) for ``outlier_removal`` and ``filter_removals`` (per rule and class) and
        ``removed_per_class`` for ``filtered``; ``projected`` adds that stage's counts."""
        stages = ({"projected": projected} if projected is not None else {}) | self.stages
        out = {name: {"class_counts": class_counts(lab, class_names)} for name, lab in stages.items()}
        if "outlier_removal" in out:
            out["outlier_removal"]["outliers"] = 0 if self.inliers is None else int((~self.inliers).sum())
        if self.filter is not None and "filtered" in out:
            out["filtered"]["filter_removals"] = self.filter.removals
            out["filtered"]["removed_per_class"] = self.filter.removed_per_class
        return out

    def summary(self, class_names: Sequence[str], projected: np.ndarray | None = None) -> str:
        """Text: points per class after each stage, then what each filter rule removed per class."""
        report = self.stage_report(class_names, projected)
        names = list(report)
        head = f"{'class':<14}" + "".join(f"{n[:16]:>17}" for n in names)
        lines = ["points per class after each stage", head]
        for c in list(class_names) + ["unlabelled"]:
            lines.append(f"{c[:14]:<14}" + "".join(f"{report[n]['class_counts'][c]:>17,}" for n in names))
        if "outlier_removal" in report:
            lines.append(f"outliers (nearest point farther than the limit): {report['outlier_removal']['outliers']:,}")
        for r in report.get("filtered", {}).get("filter_removals", []):
            right = "" if r["right"] is None else f", {r['right']:,} of them wrongly labelled (truth)"
            what = f"kept ({r['exempt']})" if r["exempt"] else f"removed {r['removed']:,}{right}"
            lines.append(f"filter rule {r['rule']} ({r['feature']}) on {r['class']}: {r['breaking']:,} of "
                         f"{r['labelled']:,} break it; {what}")
        return "\n".join(lines)


def class_counts(labels: np.ndarray, class_names: Sequence[str]) -> dict[str, int]:
    """{class name: points with that label} and ``unlabelled`` (-1).

    Examples
    --------
    >>> class_counts(np.array([0, 2, 2, -1]), ["background", "deck", "railing"])
    {'background': 1, 'deck': 0, 'railing': 2, 'unlabelled': 1}
    """
    lab = np.asarray(labels)
    counts = np.bincount(lab[lab >= 0], minlength=len(class_names))
    return {str(n): int(counts[i]) for i, n in enumerate(class_names)} | {"unlabelled": int((lab < 0).sum())}


def refine_labels(cloud: PointCloud, class_map: ClassMap, *, config: BridgeConfig = BridgeConfig(),
                  labels: np.ndarray | None = None, features: dict | None = None, graph: Any = None,
                  truth: np.ndarray | None = None, progress: bool = False) -> RefineResult:
    """Outlier check, region growing, quantile filtering of projected labels (paper section 3.3).

    Parameters
    ----------
    cloud : the points; ``labels`` field used when ``labels`` is None.
    class_map : resolves the class names of the filter rules.
    labels : (N,) int projected labels, -1 unlabelled.
    features, graph : precomputed :func:`~crossdomain.refine.compute_features` output and kNN
        graph of these points (computed when None; pass them to refine several label sets).
    truth : optional (N,) int true classes: the filter report then says how many of the labels
        each rule removed were wrong.

    Examples
    --------
    >>> plane = np.stack(np.meshgrid(np.arange(40) * 0.1, np.arange(40) * 0.1, [0.0]), -1).reshape(-1, 3)
    >>> xyz = np.concatenate([plane, [[2.0, 2.0, 5.0]]])   # a stray point 5 m above the board
    >>> cloud = PointCloud(xyz)
    >>> cm = ClassMap(("background", "board"))
    >>> res = refine_labels(cloud, cm, labels=np.ones(len(xyz), np.int32))
    >>> int(res.labels[-1]), int((res.labels[:-1] == 1).sum()) == len(xyz) - 1
    (-1, True)
    """
    import warnings

    from crossdomain.refine import compute_features, knn_graph, label_regions, region_growing
    from crossdomain.refine.filters import FilterRuleWarning, filter_labels
    from crossdomain.refine.neighbors import distance_inliers

    if labels is None:
        if "labels" not in cloud.fields:
            raise ValidationError("cloud: no 'labels' field and no labels given")
        labels = cloud.fields["labels"]
    labels = np.asarray(labels)
    if labels.shape != (len(cloud),):
        raise ValidationError(f"labels: expected shape ({len(cloud)},), got {labels.shape}")
    if graph is None:
        graph = knn_graph(cloud.xyz, k=config.k)
    if features is None:
        features = compute_features(cloud.xyz, graph=graph)
    inliers = (np.ones(len(cloud), bool) if config.outlier_distance_m is None
               else distance_inliers(graph, max_distance_m=config.outlier_distance_m))
    growth_features = features
    if not inliers.all():
        labels = np.where(inliers, labels, -1)
        growth_features = dict(features, valid=np.asarray(features["valid"], bool) & inliers)
    regions = region_growing(cloud.xyz, graph=graph, features=growth_features,
                             curvature_threshold=config.curvature_threshold,
                             verticality_threshold_deg=config.verticality_threshold_deg,
                             min_region_size=config.min_region_size, curvature_feature=config.curvature_feature)
    grown = label_regions(regions, labels, min_labelled_points=config.min_labelled_points,
                          min_labelled_fraction=config.min_labelled_fraction)
    if config.background_competes:
        grown = _keep_background_regions(regions, labels, grown)
    grown = np.where(inliers, grown, -1)
    outcome = filter_labels(grown, features, config.rules, class_map=class_map, truth=truth, valid=inliers,
                            max_class_share=config.filter_max_class_share)
    for message in outcome.warnings:
        warnings.warn(message, FilterRuleWarning, stacklevel=2)
    stages = {"outlier_removal": np.asarray(labels, np.int32), "region_growing": np.asarray(grown, np.int32),
              "filtered": outcome.labels}
    return RefineResult(labels=stages["filtered"], stages=stages, features=features, regions=regions,
                        inliers=inliers, filter=outcome, warnings=list(outcome.warnings))


def _keep_background_regions(regions: np.ndarray, labels: np.ndarray, grown: np.ndarray) -> np.ndarray:
    """Undo the relabelling of regions where background evidence outnumbers the winning class."""
    regions = np.asarray(regions)
    in_region = regions >= 0
    if not in_region.any():
        return grown
    r = regions[in_region]
    n = int(r.max()) + 1
    background = np.bincount(r, weights=(np.asarray(labels)[in_region] == 0), minlength=n)
    winner = np.asarray(grown)[in_region]
    same = np.bincount(r, weights=(np.asarray(labels)[in_region] == winner) & (winner > 0), minlength=n)
    overruled = background > same
    out = np.asarray(grown).copy()
    revert = in_region.copy()
    revert[in_region] = overruled[r]
    out[revert] = np.asarray(labels)[revert]
    return out


@dataclass(eq=False)
class BridgeResult:
    """The labelled cloud (fields ``labels`` = final, ``labels_<stage>`` per stage, ``confidence``,
    ``votes``, ``views``, ``region``), each stage's labels and the per-view reports.

    Examples
    --------
    Two 48x36 photos of a tiny synthetic bridge, their ground-truth masks as the segmenter, no filter rules:

    >>> from crossdomain.synthetic import bridge
    >>> from crossdomain.transfer.labels import PrecomputedSegmentations
    >>> tiny = bridge.BridgeSceneConfig(density_per_m2=4.0, vegetation_clumps=2, vegetation_points=40, image_width=48,
    ...                                 image_height=36, focal_px=34.5, scan_positions_xy=((-9.0, -11.0), (0.0, -12.5)),
    ...                                 yaw_offsets_deg=(-28.0,))
    >>> scene = bridge.make_bridge_scene(tiny)
    >>> gt = PrecomputedSegmentations(scene.class_map, {view.name: view.mask for view in scene.views})
    >>> res = run_bridge(scene.cloud, scene.views, gt, config=BridgeConfig(rules=(), min_region_size=5), progress=False)
    >>> len(res.cloud) == len(scene.cloud), list(res.stages), [r.name for r in res.view_reports]
    (True, ['projected', 'outlier_removal', 'region_growing', 'filtered'], ['scan00_cam00', 'scan01_cam00'])
    >>> bool((res.cloud.fields["labels"] == res.stages["filtered"]).all()), res.refine.labels is res.stages["filtered"]
    (True, True)
    """

    cloud: PointCloud
    stages: dict[str, np.ndarray]
    refine: RefineResult
    view_reports: list = field(default_factory=list)


def run_bridge(cloud: PointCloud, views: Sequence[Any], segmenter: Any, *, images: Any = None,
               config: BridgeConfig = BridgeConfig(), progress: bool = True,
               features: dict | None = None, graph: Any = None, truth: np.ndarray | None = None) -> BridgeResult:
    """The whole chain on one cloud: transfer, region growing, filtering.

    Parameters
    ----------
    cloud : input cloud (its fields are kept).
    views, segmenter, images : as :func:`~crossdomain.transfer.labels.transfer_labels`.
    config : BridgeConfig.
    features, graph, truth : as :func:`refine_labels`.

    Examples
    --------
    The ground-truth masks of the photos as the segmenter; region growing labels more points than
    the photos saw, at about the same accuracy:

    >>> import warnings
    >>> from crossdomain.synthetic.bridge import BridgeSceneConfig, make_bridge_scene
    >>> from crossdomain.transfer.labels import PrecomputedSegmentations
    >>> scene = make_bridge_scene(BridgeSceneConfig(      # a tiny bridge seen by two 48x36 photos
    ...     density_per_m2=4.0, vegetation_clumps=2, vegetation_points=40, image_width=48, image_height=36,
    ...     focal_px=34.5, scan_positions_xy=((-9.0, -11.0), (0.0, -12.5)), yaw_offsets_deg=(-28.0,)))
    >>> masks = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    >>> config = BridgeConfig(min_region_size=5, min_labelled_points=2)
    >>> with warnings.catch_warnings():                   # deck and column exempt from rule 2 here
    ...     warnings.simplefilter("ignore")
    ...     res = run_bridge(scene.cloud, scene.views, masks, config=config, progress=False)
    >>> truth = scene.cloud.fields["labels"]
    >>> for name, stage in res.stages.items():
    ...     seen = stage >= 0
    ...     print(f"{name:<16} labelled {seen.mean():.3f}  correct {(stage[seen] == truth[seen]).mean():.3f}")
    projected        labelled 0.306  correct 0.954
    outlier_removal  labelled 0.306  correct 0.954
    region_growing   labelled 0.362  correct 0.956
    filtered         labelled 0.362  correct 0.946
    >>> sorted(f for f in res.cloud.fields if f.startswith("labels_"))
    ['labels_filtered', 'labels_outlier_removal', 'labels_projected', 'labels_region_growing']
    """
    tr = transfer_labels(cloud, views, segmenter, images=images, config=config.transfer, progress=progress)
    projected = tr.cloud.fields["labels"].copy()
    ref = refine_labels(tr.cloud, segmenter.class_map, config=config, labels=projected, features=features, graph=graph,
                       truth=truth)
    out = tr.cloud
    stages = {"projected": projected, **ref.stages}
    for name, lab in stages.items():
        out.set_field(f"labels_{name}", lab)
    out.set_field("labels", ref.labels)
    out.set_field("region", ref.regions.astype(np.int32))
    return BridgeResult(cloud=out, stages=stages, refine=ref, view_reports=tr.views)
