"""Static names of ``crossdomain.pipelines.depthcam`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .cluster import (
    DepthCamConfig,
    DepthCamResult,
    cluster_cloud,
    cluster_frame,
    cube_clusters,
    evaluate_clusters,
)
from .pretrain import EdgeModel, edge_differences, fit_edge_model

__all__ = [
    "DepthCamConfig",
    "DepthCamResult",
    "EdgeModel",
    "cluster_cloud",
    "cluster_frame",
    "cube_clusters",
    "edge_differences",
    "evaluate_clusters",
    "fit_edge_model",
]
