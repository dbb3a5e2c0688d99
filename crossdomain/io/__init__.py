"""Files in and out: point clouds (PLY, PCD, LAS/LAZ, E57, text, KITTI), images and masks.

Names are loaded on first use, so ``import crossdomain.io`` imports none of laspy, open3d,
pye57 or plyfile; each format module imports its library inside the functions that need it.

>>> from crossdomain.io import SUPPORTED_EXTENSIONS
>>> SUPPORTED_EXTENSIONS
('.bin', '.csv', '.e57', '.las', '.laz', '.pcd', '.ply', '.pts', '.txt', '.xyz')
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
