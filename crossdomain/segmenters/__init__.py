"""2D segmenters: a protocol, a registry of SPEC strings, and the implementations.

``get_segmenter("masks:DIR" | "torchvision:NAME:WEIGHTS" | "hf:DIR" | "sam:DIR" | "pixel-rf:FILE" | "python:mod:fn")``
returns an object with ``class_map``, ``segment(image_rgb)``, ``segment_batch(images)`` and
``segment_file(path)``. Names are loaded lazily: importing this package loads neither torch nor
scikit-learn.

>>> from crossdomain.segmenters import list_segmenters
>>> "torchvision" in list_segmenters()
True
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
