"""The camera geometry layer: z-buffer, visibility, rendering, frustum culling, poses.

Names are loaded lazily, and numba with the compiled kernels only on the first call, so
importing one submodule (``crossdomain.geometry.poses``) stays cheap.

>>> from crossdomain.geometry import zbuffer, visible, project_points
>>> callable(zbuffer) and callable(visible) and callable(project_points)
True
"""

from __future__ import annotations

import lazy_loader
# The function, bound eagerly: once the submodule of the same name is imported, the package
# attribute would otherwise be the module. (zbuffer.py imports numba only when called.)
from crossdomain.geometry.zbuffer import zbuffer  # noqa: E402


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
