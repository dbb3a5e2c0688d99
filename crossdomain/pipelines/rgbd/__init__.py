"""RGB-D labelling: GPCP's virtual images (:mod:`~crossdomain.pipelines.rgbd.gpcp`) and the
pre-labelling of a whole RGB-D data set (:mod:`~crossdomain.pipelines.rgbd.prelabel`,
``crossdomain prelabel``). See docs/rgbd.md.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
