"""3D refinement: neighbourhood graphs, PCA features, region growing, filtering, CRF, merging.

The bridge paper's fine segmentation (Martens, Blut, Blankenbach, section 3.3) and the
depth-camera paper's post-processing, as kernels on arrays. Names load on first use (numba
compiles on first call), so ``import crossdomain.refine`` is cheap.

>>> import numpy as np
>>> from crossdomain.refine import knn_graph, compute_features, region_growing
>>> xyz = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0), [0.0]), -1).reshape(-1, 3)
>>> graph = knn_graph(xyz, k=9)
>>> features = compute_features(xyz, graph=graph)
>>> ids = region_growing(xyz, graph=graph, features=features, min_region_size=10)
>>> int(ids.max()), bool((ids[features["valid"]] == 0).all())
(0, True)
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "NeighborGraph": "crossdomain.refine.neighbors",
    "knn_graph": "crossdomain.refine.neighbors",
    "radius_graph": "crossdomain.refine.neighbors",
    "radius_counts": "crossdomain.refine.neighbors",
    "nearest_distance": "crossdomain.refine.neighbors",
    "spatial_order": "crossdomain.refine.neighbors",
    "distance_inliers": "crossdomain.refine.neighbors",
    "statistical_inliers": "crossdomain.refine.neighbors",
    "radius_inliers": "crossdomain.refine.neighbors",
    "SCALAR_FEATURES": "crossdomain.refine.features",
    "compute_features": "crossdomain.refine.features",
    "eigenvalue_features": "crossdomain.refine.features",
    "region_growing": "crossdomain.refine.regions",
    "label_regions": "crossdomain.refine.regions",
    "seed_order": "crossdomain.refine.regions",
    "FilterRule": "crossdomain.refine.filters",
    "BRIDGE_RULES": "crossdomain.refine.filters",
    "apply_filter_rules": "crossdomain.refine.filters",
    "filter_labels": "crossdomain.refine.filters",
    "FilterOutcome": "crossdomain.refine.filters",
    "FilterRuleWarning": "crossdomain.refine.filters",
    "rule_thresholds": "crossdomain.refine.filters",
    "load_rules": "crossdomain.refine.filters",
    "save_rules": "crossdomain.refine.filters",
    "rules_from_dicts": "crossdomain.refine.filters",
    "rules_to_dicts": "crossdomain.refine.filters",
    "crf_smooth": "crossdomain.refine.crf",
    "unary_costs": "crossdomain.refine.crf",
    "merge_small_segments": "crossdomain.refine.merge",
    "segment_adjacency": "crossdomain.refine.merge",
    "histogram_image": "crossdomain.refine.histograms",
    "write_feature_histograms": "crossdomain.refine.histograms",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
