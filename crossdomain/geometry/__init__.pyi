"""Static names of ``crossdomain.geometry`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .zbuffer import FOOTPRINTS, MAX_RADIUS_PX, NEAR_PLANE_M
from .visibility import Projection, project_points, visible
from .coverage import CoverageDepth, CoverageRule, coverage_depth
from .render import render_colors, render_depth, render_labels
from .frustum import boxes_in_frustum, frustum_mask, frustum_planes
from .poses import look_at
from .depth import depth_from_uint16, depth_to_uint16, unproject_depth, unproject_depth_valid
from .convert import (
    LogFrame,
    camera_from_colmap,
    camera_from_open3d,
    camera_from_projection,
    camera_to_colmap,
    camera_to_open3d,
    format_trajectory_log,
    from_opengl_pose,
    parse_trajectory_log,
    read_trajectory_log,
    rigid_from_colmap,
    rigid_from_open3d_extrinsic,
    rigid_to_colmap,
    rigid_to_open3d_extrinsic,
    to_opengl_pose,
)

__all__ = [
    "CoverageDepth",
    "CoverageRule",
    "FOOTPRINTS",
    "LogFrame",
    "MAX_RADIUS_PX",
    "NEAR_PLANE_M",
    "Projection",
    "boxes_in_frustum",
    "camera_from_colmap",
    "camera_from_open3d",
    "camera_from_projection",
    "camera_to_colmap",
    "camera_to_open3d",
    "coverage_depth",
    "depth_from_uint16",
    "depth_to_uint16",
    "format_trajectory_log",
    "from_opengl_pose",
    "frustum_mask",
    "frustum_planes",
    "look_at",
    "parse_trajectory_log",
    "project_points",
    "read_trajectory_log",
    "render_colors",
    "render_depth",
    "render_labels",
    "rigid_from_colmap",
    "rigid_from_open3d_extrinsic",
    "rigid_to_colmap",
    "rigid_to_open3d_extrinsic",
    "to_opengl_pose",
    "unproject_depth",
    "unproject_depth_valid",
    "visible",
]
