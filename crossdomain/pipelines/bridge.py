"""The bridge / survey workflow: photos -> z-buffer label projection with voting -> region
growing -> quantile filtering (Martens, Blut, Blankenbach: cross-domain matching for semantic
point cloud segmentation based on image segmentation and geometric reasoning).

Every stage's labels are kept, so a run can be scored stage by stage as in the paper's Fig. 13.
The defaults of :class:`BridgeConfig` are the paper's where it gives them (k-nearest
neighbourhoods, planarity-sorted seeds, curvature and verticality growth constraints, the 75 %
quantile filter rules); its thresholds, which the paper leaves to the user, are ours, chosen on
the synthetic bridge and documented in docs/refine.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.refine.filters import BRIDGE_RULES, FilterRule
from crossdomain.transfer.labels import TransferConfig, transfer_labels

STAGES = ("projected", "region_growing", "filtered")


@dataclass(frozen=True)
class BridgeConfig:
    """Settings of the bridge chain (serialisable to YAML/JSON, echoed into every output).

    Attributes
    ----------
    transfer : label projection and voting (:class:`~crossdomain.transfer.labels.TransferConfig`).
    k : neighbourhood size of the kNN graph shared by features and region growing.
    curvature_threshold : largest curvature (``curvature_feature``) difference along a growth edge.
    verticality_threshold_deg : largest verticality difference along a growth edge.
    min_region_size : regions with fewer points are discarded (the paper's vegetation case).
    min_labelled_points, min_labelled_fraction : evidence a region needs to take a class.
    curvature_feature : ``"surface_variation"`` (l3 / S) or ``"curvature"`` (l1 / S, eq. 3).
    background_competes : a region keeps its points' own labels when more of them were projected
        as background than as its winning class. The paper counts only component labels (it
        assumes masks with very few false positives); with a real segmenter a few stray component
        labels would otherwise take over a whole ground region.
    rules : quantile filter rules (the paper's by default).
    """

    transfer: TransferConfig = TransferConfig()
    k: int = 20
    curvature_threshold: float = 0.02
    verticality_threshold_deg: float = 10.0
    min_region_size: int = 50
    min_labelled_points: int = 10
    min_labelled_fraction: float = 0.0
    curvature_feature: str = "surface_variation"
    background_competes: bool = True
    rules: tuple[FilterRule, ...] = BRIDGE_RULES

    def to_dict(self) -> dict:
        from crossdomain.io.config import config_to_dict
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> "BridgeConfig":
        from crossdomain.io.config import config_from_dict
        return config_from_dict(cls, dict(data))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "BridgeConfig":
        from crossdomain.io.config import load_config
        return load_config(cls, path)

    def save(self, path: str | os.PathLike) -> Path:
        from crossdomain.io.config import save_config
        return save_config(self, path)


@dataclass(eq=False)
class RefineResult:
    """Labels after refinement, each stage's labels, the features and the regions."""

    labels: np.ndarray
    stages: dict[str, np.ndarray]
    features: dict[str, np.ndarray]
    regions: np.ndarray


def refine_labels(cloud: PointCloud, class_map: ClassMap, *, config: BridgeConfig = BridgeConfig(),
                  labels: np.ndarray | None = None, features: dict | None = None, graph: Any = None,
                  progress: bool = False) -> RefineResult:
    """Region growing then quantile filtering of projected labels (paper sections 3.3.1, 3.3.2).

    Parameters
    ----------
    cloud : the points; ``labels`` field used when ``labels`` is None.
    class_map : resolves the class names of the filter rules.
    labels : (N,) int projected labels, -1 unlabelled.
    features, graph : precomputed :func:`~crossdomain.refine.compute_features` output and kNN
        graph of these points (computed when None; pass them to refine several label sets).
    """
    from crossdomain.refine import compute_features, knn_graph, label_regions, region_growing
    from crossdomain.refine.filters import apply_filter_rules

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
    regions = region_growing(cloud.xyz, graph=graph, features=features,
                             curvature_threshold=config.curvature_threshold,
                             verticality_threshold_deg=config.verticality_threshold_deg,
                             min_region_size=config.min_region_size, curvature_feature=config.curvature_feature)
    grown = label_regions(regions, labels, min_labelled_points=config.min_labelled_points,
                          min_labelled_fraction=config.min_labelled_fraction)
    if config.background_competes:
        grown = _keep_background_regions(regions, labels, grown)
    filtered = apply_filter_rules(grown, features, config.rules, class_map=class_map)
    stages = {"region_growing": np.asarray(grown, np.int32), "filtered": np.asarray(filtered, np.int32)}
    return RefineResult(labels=stages["filtered"], stages=stages, features=features, regions=regions)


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
    ``votes``, ``views``, ``region``), each stage's labels and the per-view reports."""

    cloud: PointCloud
    stages: dict[str, np.ndarray]
    refine: RefineResult
    view_reports: list = field(default_factory=list)


def run_bridge(cloud: PointCloud, views: Sequence[Any], segmenter: Any, *, images: Any = None,
               config: BridgeConfig = BridgeConfig(), progress: bool = True,
               features: dict | None = None, graph: Any = None) -> BridgeResult:
    """The whole chain on one cloud: transfer, region growing, filtering.

    Parameters
    ----------
    cloud : input cloud (its fields are kept).
    views, segmenter, images : as :func:`~crossdomain.transfer.labels.transfer_labels`.
    config : BridgeConfig.
    features, graph : precomputed refinement inputs (see :func:`refine_labels`).
    """
    tr = transfer_labels(cloud, views, segmenter, images=images, config=config.transfer, progress=progress)
    projected = tr.cloud.fields["labels"].copy()
    ref = refine_labels(tr.cloud, segmenter.class_map, config=config, labels=projected, features=features, graph=graph)
    out = tr.cloud
    stages = {"projected": projected, **ref.stages}
    for name, lab in stages.items():
        out.set_field(f"labels_{name}", lab)
    out.set_field("labels", ref.labels)
    out.set_field("region", ref.regions.astype(np.int32))
    return BridgeResult(cloud=out, stages=stages, refine=ref, view_reports=tr.views)
