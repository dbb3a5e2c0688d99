"""crossdomain: label 3D point clouds from 2D images.

The public API is re-exported here and loaded lazily, so ``import crossdomain`` stays fast and
imports neither torch nor open3d.

>>> import crossdomain
>>> crossdomain.PointCloud([[0.0, 0.0, 0.0]])
PointCloud(1 points; no fields)
"""

from __future__ import annotations

import os

from crossdomain._cache import use_user_numba_cache
from crossdomain._lazy import lazy_exports

__version__ = "0.1.0"

# compiled kernels go to a per-user cache folder, not into the installed package (see _cache)
use_user_numba_cache()

# OpenMP threads (torch's, BLAS's) sleep at a barrier instead of spinning: on a busy machine a
# spinning thread burns the core its partner waits for (a 5,742-point scan at the 3D network's
# full width on 2 threads of 2 busy cores: 16-18 CPU-s spinning, 2.2 passive; docs/learn3d.md).
# Read when the OpenMP runtime loads, so here, before torch; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# torch's CPU tensors of 2 MB and more on transparent huge pages where the kernel allows them
# (madvise): a training step's per-edge tensors fault 512 times fewer pages (a full-width step of
# 8 blocks of 4,096 points 17.6 -> 14.5 CPU-s on one thread, the kernel's share most of it).
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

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
