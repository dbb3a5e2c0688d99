"""The camera geometry layer: z-buffer, visibility, rendering, frustum culling, poses.

Names are loaded lazily, and numba with the compiled kernels only on the first call, so
importing one submodule (``crossdomain.geometry.poses``) stays cheap.

>>> from crossdomain.geometry import zbuffer, visible, project_points
>>> callable(zbuffer) and callable(visible) and callable(project_points)
True
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports
# The function, bound eagerly: once the submodule of the same name is imported, the package
# attribute would otherwise be the module. (zbuffer.py imports numba only when called.)
from crossdomain.geometry.zbuffer import zbuffer  # noqa: E402

# public name -> module that defines it
_EXPORTS = {
    "FOOTPRINTS": "crossdomain.geometry.zbuffer",
    "MAX_RADIUS_PX": "crossdomain.geometry.zbuffer",
    "NEAR_PLANE_M": "crossdomain.geometry.zbuffer",
    "visible": "crossdomain.geometry.visibility",
    "project_points": "crossdomain.geometry.visibility",
    "Projection": "crossdomain.geometry.visibility",
    "coverage_depth": "crossdomain.geometry.coverage",
    "CoverageRule": "crossdomain.geometry.coverage",
    "CoverageDepth": "crossdomain.geometry.coverage",
    "render_colors": "crossdomain.geometry.render",
    "render_labels": "crossdomain.geometry.render",
    "render_depth": "crossdomain.geometry.render",
    "frustum_mask": "crossdomain.geometry.frustum",
    "boxes_in_frustum": "crossdomain.geometry.frustum",
    "frustum_planes": "crossdomain.geometry.frustum",
    "look_at": "crossdomain.geometry.poses",
    "depth_from_uint16": "crossdomain.geometry.depth",
    "depth_to_uint16": "crossdomain.geometry.depth",
    "unproject_depth": "crossdomain.geometry.depth",
    "unproject_depth_valid": "crossdomain.geometry.depth",
    "camera_from_colmap": "crossdomain.geometry.convert",
    "camera_to_colmap": "crossdomain.geometry.convert",
    "rigid_from_colmap": "crossdomain.geometry.convert",
    "rigid_to_colmap": "crossdomain.geometry.convert",
    "camera_from_open3d": "crossdomain.geometry.convert",
    "camera_to_open3d": "crossdomain.geometry.convert",
    "rigid_from_open3d_extrinsic": "crossdomain.geometry.convert",
    "rigid_to_open3d_extrinsic": "crossdomain.geometry.convert",
    "from_opengl_pose": "crossdomain.geometry.convert",
    "to_opengl_pose": "crossdomain.geometry.convert",
    "camera_from_projection": "crossdomain.geometry.convert",
    "read_trajectory_log": "crossdomain.geometry.convert",
    "parse_trajectory_log": "crossdomain.geometry.convert",
    "format_trajectory_log": "crossdomain.geometry.convert",
    "LogFrame": "crossdomain.geometry.convert",
}

__all__ = ["zbuffer", *_EXPORTS]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
