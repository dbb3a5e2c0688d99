"""Lane markings from lidar intensity (the lane paper's pipeline, made robust).

``detect_lanes(cloud, config=LaneConfig())`` finds the painted marking lines of a road cloud;
``write_lane_outputs`` writes them (GeoJSON, JSON, the labelled cloud, a bird's-eye PNG, the
config). See docs/lanes.md.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "LaneConfig": "crossdomain.pipelines.lanes.detect",
    "Lane": "crossdomain.pipelines.lanes.detect",
    "LaneResult": "crossdomain.pipelines.lanes.detect",
    "detect_lanes": "crossdomain.pipelines.lanes.detect",
    "read_lane_input": "crossdomain.pipelines.lanes.outputs",
    "write_lane_outputs": "crossdomain.pipelines.lanes.outputs",
    "lanes_geojson": "crossdomain.pipelines.lanes.outputs",
    "render_lanes_bev": "crossdomain.pipelines.lanes.outputs",
    "LocalFrame": "crossdomain.io.local_frame",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
