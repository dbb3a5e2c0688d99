"""Static names of ``crossdomain.pipelines.lanes`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .detect import Lane, LaneConfig, LaneResult, detect_lanes
from .outputs import lanes_geojson, read_lane_input, render_lanes_bev, write_lane_outputs

__all__ = [
    "Lane",
    "LaneConfig",
    "LaneResult",
    "detect_lanes",
    "lanes_geojson",
    "read_lane_input",
    "render_lanes_bev",
    "write_lane_outputs",
]
