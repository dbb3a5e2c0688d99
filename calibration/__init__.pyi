"""Static names of ``calibration`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from ._common import CalibrationWarning
from .intrinsics import CalibrationResult, Charuco, Checkerboard, calibrate_images, calibrate_points
from .presets import get_preset, list_presets
from .colmap import read_colmap, read_colmap_points, rig_from_colmap
from .undistort import Undistorter, undistort_image, undistort_views, undistorted_camera
from .rig import Mount, read_mounts, read_scan_poses, rig_from_mount, write_mounts
from .registration import PoseEstimate, read_correspondences, refine_pose, reprojection_errors

__all__ = [
    "CalibrationResult",
    "CalibrationWarning",
    "Charuco",
    "Checkerboard",
    "Mount",
    "PoseEstimate",
    "Undistorter",
    "calibrate_images",
    "calibrate_points",
    "get_preset",
    "list_presets",
    "read_colmap",
    "read_colmap_points",
    "read_correspondences",
    "read_mounts",
    "read_scan_poses",
    "refine_pose",
    "reprojection_errors",
    "rig_from_colmap",
    "rig_from_mount",
    "undistort_image",
    "undistort_views",
    "undistorted_camera",
    "write_mounts",
]
