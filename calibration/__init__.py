"""Cameras and poses for label transfer: intrinsics from board photos, presets, COLMAP models,
scanner-mounted camera rigs and PnP pose refinement.

Submodules: :mod:`calibration.intrinsics`, :mod:`calibration.presets`, :mod:`calibration.colmap`,
:mod:`calibration.undistort`, :mod:`calibration.rig`, :mod:`calibration.registration`. The names
below load their submodule on first use, so ``import calibration`` stays cheap (no OpenCV, no
pycolmap). Rig and camera files are read and written by :mod:`crossdomain.io.cameras`.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
