"""Cameras and poses for label transfer: intrinsics from board photos, presets, COLMAP models,
scanner-mounted camera rigs and PnP pose refinement.

Submodules: :mod:`calibration.intrinsics`, :mod:`calibration.presets`, :mod:`calibration.colmap`,
:mod:`calibration.undistort`, :mod:`calibration.rig`, :mod:`calibration.registration`. The names
below load their submodule on first use, so ``import calibration`` stays cheap (no OpenCV, no
pycolmap). Rig and camera files are read and written by :mod:`crossdomain.io.cameras`.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "CalibrationWarning": "calibration._common",
    "Checkerboard": "calibration.intrinsics",
    "Charuco": "calibration.intrinsics",
    "CalibrationResult": "calibration.intrinsics",
    "calibrate_images": "calibration.intrinsics",
    "calibrate_points": "calibration.intrinsics",
    "get_preset": "calibration.presets",
    "list_presets": "calibration.presets",
    "read_colmap": "calibration.colmap",
    "read_colmap_points": "calibration.colmap",
    "rig_from_colmap": "calibration.colmap",
    "Undistorter": "calibration.undistort",
    "undistort_image": "calibration.undistort",
    "undistort_views": "calibration.undistort",
    "undistorted_camera": "calibration.undistort",
    "Mount": "calibration.rig",
    "read_mounts": "calibration.rig",
    "write_mounts": "calibration.rig",
    "read_scan_poses": "calibration.rig",
    "rig_from_mount": "calibration.rig",
    "PoseEstimate": "calibration.registration",
    "read_correspondences": "calibration.registration",
    "refine_pose": "calibration.registration",
    "reprojection_errors": "calibration.registration",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
