"""crossdomain: label 3D point clouds from 2D images.

The public API is re-exported here and loaded lazily, so ``import crossdomain`` stays fast and
imports neither torch nor open3d.

>>> import crossdomain
>>> crossdomain.PointCloud([[0.0, 0.0, 0.0]])
PointCloud(1 points; no fields)
"""

from __future__ import annotations

import os

import lazy_loader

from crossdomain._cache import use_user_numba_cache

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

# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
__all__ = ["__version__", *__all__]
