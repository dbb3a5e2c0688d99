"""Static names of ``crossdomain`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .core import (
    ClassMap,
    CrossdomainError,
    FileFormatError,
    OrthographicCamera,
    PinholeCamera,
    PointCloud,
    Rigid3,
    Segmentation,
    UnsupportedFormatError,
    ValidationError,
    ZBuffer,
)
from .io import read_cloud, write_cloud
from .io.rgbd import read_rgbd
from .geometry import visible, zbuffer
from .transfer import transfer_labels
from .segmenters import get_segmenter

__all__ = [
    "ClassMap",
    "CrossdomainError",
    "FileFormatError",
    "OrthographicCamera",
    "PinholeCamera",
    "PointCloud",
    "Rigid3",
    "Segmentation",
    "UnsupportedFormatError",
    "ValidationError",
    "ZBuffer",
    "get_segmenter",
    "read_cloud",
    "read_rgbd",
    "transfer_labels",
    "visible",
    "write_cloud",
    "zbuffer",
]
