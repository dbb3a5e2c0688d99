"""crossdomain: label 3D point clouds from 2D images.

The public API is re-exported here and loaded lazily, so ``import crossdomain`` stays fast and
imports neither torch nor open3d.

>>> import crossdomain
>>> crossdomain.PointCloud([[0.0, 0.0, 0.0]])
PointCloud(1 points; no fields)
"""

from __future__ import annotations

import lazy_loader

from crossdomain._cache import use_user_numba_cache

__version__ = "0.1.0"

# compiled kernels go to a per-user cache folder, not into the installed package (see _cache)
use_user_numba_cache()


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
__all__ = ["__version__", *__all__]
