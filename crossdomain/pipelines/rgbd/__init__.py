"""RGB-D labelling: GPCP's virtual images (:mod:`~crossdomain.pipelines.rgbd.gpcp`) and the
pre-labelling of a whole RGB-D data set (:mod:`~crossdomain.pipelines.rgbd.prelabel`,
``crossdomain prelabel``). See docs/rgbd.md.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "GPCPConfig": "crossdomain.pipelines.rgbd.gpcp",
    "GPCPResult": "crossdomain.pipelines.rgbd.gpcp",
    "VirtualImage": "crossdomain.pipelines.rgbd.gpcp",
    "FrameLabels": "crossdomain.pipelines.rgbd.gpcp",
    "perturbation": "crossdomain.pipelines.rgbd.gpcp",
    "render_virtual_image": "crossdomain.pipelines.rgbd.gpcp",
    "gpcp_label_cloud": "crossdomain.pipelines.rgbd.gpcp",
    "label_frame": "crossdomain.pipelines.rgbd.gpcp",
    "FramePair": "crossdomain.pipelines.rgbd.prelabel",
    "PrelabelOptions": "crossdomain.pipelines.rgbd.prelabel",
    "PrelabelSummary": "crossdomain.pipelines.rgbd.prelabel",
    "associate_timestamps": "crossdomain.pipelines.rgbd.prelabel",
    "read_timestamp_list": "crossdomain.pipelines.rgbd.prelabel",
    "discover_frames": "crossdomain.pipelines.rgbd.prelabel",
    "default_camera": "crossdomain.pipelines.rgbd.prelabel",
    "prelabel_frame": "crossdomain.pipelines.rgbd.prelabel",
    "prelabel_dataset": "crossdomain.pipelines.rgbd.prelabel",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
