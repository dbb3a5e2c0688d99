"""Lane markings from lidar intensity (the lane paper's pipeline, made robust).

``detect_lanes(cloud, config=LaneConfig())`` finds the painted marking lines of a road cloud;
``write_lane_outputs`` writes them (GeoJSON, JSON, the labelled cloud, a bird's-eye PNG, the
config). See docs/lanes.md.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
