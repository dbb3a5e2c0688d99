"""Bridge / survey label transfer (Martens, Blut, Blankenbach): photos -> votes -> refined labels.

``run_bridge(cloud, views, segmenter)`` transfers labels and refines them
(:mod:`~crossdomain.pipelines.bridge.workflow`); ``run_demo`` runs the whole job on the built-in
synthetic bridge (:mod:`~crossdomain.pipelines.bridge.demo`, ``crossdomain demo``). See docs/transfer.md.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
