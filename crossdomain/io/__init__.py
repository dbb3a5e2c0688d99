"""Files in and out: point clouds (PLY, PCD, LAS/LAZ, E57, text, KITTI), images and masks.

Names are loaded on first use, so ``import crossdomain.io`` imports none of laspy, open3d,
pye57 or plyfile; each format module imports its library inside the functions that need it.

>>> from crossdomain.io import SUPPORTED_EXTENSIONS
>>> SUPPORTED_EXTENSIONS
('.bin', '.csv', '.e57', '.las', '.laz', '.pcd', '.ply', '.pts', '.txt', '.xyz')
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports
# public name -> module that defines it
_EXPORTS = {
    "read_cloud": "crossdomain.io.clouds",
    "write_cloud": "crossdomain.io.clouds",
    "cloud_format": "crossdomain.io.clouds",
    "SUPPORTED_EXTENSIONS": "crossdomain.io.clouds",
    "read_kitti_label": "crossdomain.io.kitti",
    "write_kitti_label": "crossdomain.io.kitti",
    "read_image": "crossdomain.io.images",
    "write_image": "crossdomain.io.images",
    "read_mask": "crossdomain.io.images",
    "write_mask": "crossdomain.io.images",
    "list_images": "crossdomain.io.images",
    "write_atomic": "crossdomain.io.atomic",
    "read_camera": "crossdomain.io.cameras",
    "write_camera": "crossdomain.io.cameras",
    "read_rig": "crossdomain.io.cameras",
    "write_rig": "crossdomain.io.cameras",
    "Rig": "crossdomain.io.cameras",
    "RigView": "crossdomain.io.cameras",
    "read_colmap": "crossdomain.io.colmap",
    "read_colmap_points": "crossdomain.io.colmap",
    "read_rgbd": "crossdomain.io.rgbd",
    "RGBDFrame": "crossdomain.io.rgbd",
    "load_config": "crossdomain.io.config",
    "save_config": "crossdomain.io.config",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
