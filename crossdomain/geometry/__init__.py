"""The camera geometry layer: z-buffer, visibility, rendering, frustum culling, poses.

Names are loaded lazily, and numba with the compiled kernels only on the first call, so
importing one submodule (``crossdomain.geometry.poses``) stays cheap.

>>> from crossdomain.geometry import zbuffer, visible, project_points
>>> callable(zbuffer) and callable(visible) and callable(project_points)
True
"""

from __future__ import annotations

import importlib
from typing import Any

# The function, bound eagerly: once the submodule of the same name is imported, the package
# attribute would otherwise be the module. (zbuffer.py imports numba only when called.)
from crossdomain.geometry.zbuffer import zbuffer  # noqa: E402

# public name -> module that defines it
_EXPORTS = {
    "FOOTPRINTS": "crossdomain.geometry.zbuffer",
    "MAX_RADIUS_PX": "crossdomain.geometry.zbuffer",
    "NEAR_PLANE_M": "crossdomain.geometry.zbuffer",
    "visible": "crossdomain.geometry.visibility",
    "project_points": "crossdomain.geometry.visibility",
    "Projection": "crossdomain.geometry.visibility",
    "render_colors": "crossdomain.geometry.render",
    "render_labels": "crossdomain.geometry.render",
    "render_depth": "crossdomain.geometry.render",
    "frustum_mask": "crossdomain.geometry.frustum",
    "boxes_in_frustum": "crossdomain.geometry.frustum",
    "frustum_planes": "crossdomain.geometry.frustum",
}

__all__ = ["zbuffer", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'crossdomain.geometry' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
