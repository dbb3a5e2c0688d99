"""Depth-camera clustering: outlier removal, voxel grid, seeded growth stopped at depth jumps,
small-segment merge, CRF smoothing, a class per cluster (:mod:`~crossdomain.pipelines.depthcam.cluster`
composes :mod:`~crossdomain.pipelines.depthcam.stages`; the edge model is
:mod:`~crossdomain.pipelines.depthcam.pretrain`). See docs/rgbd.md.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "DepthCamConfig": "crossdomain.pipelines.depthcam.cluster",
    "DepthCamResult": "crossdomain.pipelines.depthcam.cluster",
    "cluster_cloud": "crossdomain.pipelines.depthcam.cluster",
    "cluster_frame": "crossdomain.pipelines.depthcam.cluster",
    "evaluate_clusters": "crossdomain.pipelines.depthcam.cluster",
    "cube_clusters": "crossdomain.pipelines.depthcam.cluster",
    "EdgeModel": "crossdomain.pipelines.depthcam.pretrain",
    "edge_differences": "crossdomain.pipelines.depthcam.pretrain",
    "fit_edge_model": "crossdomain.pipelines.depthcam.pretrain",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
