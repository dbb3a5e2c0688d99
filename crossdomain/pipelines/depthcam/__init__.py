"""Depth-camera clustering: outlier removal, voxel grid, seeded growth stopped at depth jumps,
small-segment merge, CRF smoothing, a class per cluster (:mod:`~crossdomain.pipelines.depthcam.cluster`
composes :mod:`~crossdomain.pipelines.depthcam.stages`; the edge model is
:mod:`~crossdomain.pipelines.depthcam.pretrain`). See docs/rgbd.md.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
