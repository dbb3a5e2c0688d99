"""Static names of ``crossdomain.io`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .clouds import SUPPORTED_EXTENSIONS, cloud_format, read_cloud, write_cloud
from .kitti import read_kitti_label, write_kitti_label
from .images import list_images, read_image, read_mask, write_image, write_mask
from .atomic import write_atomic
from .cameras import Rig, RigView, read_camera, read_rig, write_camera, write_rig
from .colmap import read_colmap, read_colmap_points
from .rgbd import RGBDFrame, read_rgbd
from .config import load_config, save_config

__all__ = [
    "RGBDFrame",
    "Rig",
    "RigView",
    "SUPPORTED_EXTENSIONS",
    "cloud_format",
    "list_images",
    "load_config",
    "read_camera",
    "read_cloud",
    "read_colmap",
    "read_colmap_points",
    "read_image",
    "read_kitti_label",
    "read_mask",
    "read_rgbd",
    "read_rig",
    "save_config",
    "write_atomic",
    "write_camera",
    "write_cloud",
    "write_image",
    "write_kitti_label",
    "write_mask",
    "write_rig",
]
