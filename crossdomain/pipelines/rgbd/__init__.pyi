"""Static names of ``crossdomain.pipelines.rgbd`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .gpcp import (
    FrameLabels,
    GPCPConfig,
    GPCPResult,
    VirtualImage,
    gpcp_label_cloud,
    label_frame,
    perturbation,
    render_virtual_image,
)
from .prelabel import (
    FramePair,
    PrelabelOptions,
    PrelabelSummary,
    associate_timestamps,
    default_camera,
    discover_frames,
    prelabel_dataset,
    prelabel_frame,
    read_timestamp_list,
)

__all__ = [
    "FrameLabels",
    "FramePair",
    "GPCPConfig",
    "GPCPResult",
    "PrelabelOptions",
    "PrelabelSummary",
    "VirtualImage",
    "associate_timestamps",
    "default_camera",
    "discover_frames",
    "gpcp_label_cloud",
    "label_frame",
    "perturbation",
    "prelabel_dataset",
    "prelabel_frame",
    "read_timestamp_list",
    "render_virtual_image",
]
