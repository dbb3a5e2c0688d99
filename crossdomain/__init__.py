"""crossdomain: label 3D point clouds from 2D images.

The public API is re-exported here and loaded lazily, so ``import crossdomain`` stays fast and
imports neither torch nor open3d.

>>> import crossdomain
>>> crossdomain.PointCloud([[0.0, 0.0, 0.0]])
PointCloud(1 points; no fields)
"""

from __future__ import annotations

from crossdomain._cache import use_user_numba_cache
from crossdomain._lazy import lazy_exports

__version__ = "0.1.0"

# compiled kernels go to a per-user cache folder, not into the installed package (see _cache)
use_user_numba_cache()

# public name -> module that defines it
_EXPORTS = {
    "PointCloud": "crossdomain.core",
    "ClassMap": "crossdomain.core",
    "Rigid3": "crossdomain.core",
    "PinholeCamera": "crossdomain.core",
    "OrthographicCamera": "crossdomain.core",
    "ZBuffer": "crossdomain.core",
    "Segmentation": "crossdomain.core",
    "CrossdomainError": "crossdomain.core",
    "FileFormatError": "crossdomain.core",
    "ValidationError": "crossdomain.core",
    "UnsupportedFormatError": "crossdomain.core",
    "read_cloud": "crossdomain.io",
    "write_cloud": "crossdomain.io",
    "read_rgbd": "crossdomain.io.rgbd",
    "zbuffer": "crossdomain.geometry",
    "visible": "crossdomain.geometry",
    "transfer_labels": "crossdomain.transfer",
    "get_segmenter": "crossdomain.segmenters",
}

__all__ = ["__version__", *_EXPORTS]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
