"""Static names of ``crossdomain.refine`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .neighbors import (
    NeighborGraph,
    distance_inliers,
    knn_graph,
    nearest_distance,
    radius_counts,
    radius_graph,
    radius_inliers,
    spatial_order,
    statistical_inliers,
)
from .features import SCALAR_FEATURES, compute_features, eigenvalue_features
from .regions import label_regions, region_growing, seed_order
from .filters import (
    BRIDGE_RULES,
    FilterOutcome,
    FilterRule,
    FilterRuleWarning,
    apply_filter_rules,
    filter_labels,
    load_rules,
    rule_thresholds,
    rules_from_dicts,
    rules_to_dicts,
    save_rules,
)
from .crf import crf_smooth, unary_costs
from .merge import merge_small_segments, segment_adjacency
from .histograms import histogram_image, write_feature_histograms

__all__ = [
    "BRIDGE_RULES",
    "FilterOutcome",
    "FilterRule",
    "FilterRuleWarning",
    "NeighborGraph",
    "SCALAR_FEATURES",
    "apply_filter_rules",
    "compute_features",
    "crf_smooth",
    "distance_inliers",
    "eigenvalue_features",
    "filter_labels",
    "histogram_image",
    "knn_graph",
    "label_regions",
    "load_rules",
    "merge_small_segments",
    "nearest_distance",
    "radius_counts",
    "radius_graph",
    "radius_inliers",
    "region_growing",
    "rule_thresholds",
    "rules_from_dicts",
    "rules_to_dicts",
    "save_rules",
    "seed_order",
    "segment_adjacency",
    "spatial_order",
    "statistical_inliers",
    "unary_costs",
    "write_feature_histograms",
]
