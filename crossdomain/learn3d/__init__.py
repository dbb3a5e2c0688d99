"""The 3D point network trained on transferred labels (DGPointNet: PointNet + DGCNN), closing the
loop photos -> pseudo-labels on clouds -> a network that labels clouds without photos.

torch is imported by :mod:`crossdomain.learn3d.net` and inside functions only, and names load on
first use, so ``import crossdomain.learn3d`` stays light. See docs/learn3d.md.

>>> from crossdomain.learn3d import NetConfig
>>> NetConfig(num_classes=4).k
20
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
