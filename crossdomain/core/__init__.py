"""Data types of crossdomain (NumPy only): clouds, class maps, transforms, cameras, z-buffers."""

from crossdomain.core.camera import Camera, OrthographicCamera, PinholeCamera, camera_from_dict
from crossdomain.core.classmap import BACKGROUND, UNLABELLED, ClassMap
from crossdomain.core.errors import CrossdomainError, FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.core.segmentation import InstanceMask, Segmentation
from crossdomain.core.zbuffer import ZBuffer

__all__ = [
    "BACKGROUND", "UNLABELLED", "Camera", "ClassMap", "CrossdomainError", "FileFormatError",
    "InstanceMask", "OrthographicCamera", "PinholeCamera", "PointCloud", "Rigid3", "Segmentation",
    "UnsupportedFormatError", "ValidationError", "ZBuffer", "camera_from_dict",
]
