"""Files in and out: point clouds (PLY, PCD, LAS/LAZ, E57, text, KITTI), images and masks.

Names are loaded on first use, so ``import crossdomain.io`` imports none of laspy, open3d,
pye57 or plyfile; each format module imports its library inside the functions that need it.

>>> from crossdomain.io import SUPPORTED_EXTENSIONS
>>> SUPPORTED_EXTENSIONS
('.bin', '.csv', '.e57', '.las', '.laz', '.pcd', '.ply', '.pts', '.txt', '.xyz')
"""

from __future__ import annotations

import importlib
from typing import Any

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
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'crossdomain.io' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
