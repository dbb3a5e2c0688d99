"""Static names of ``crossdomain.pipelines.bridge`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .workflow import BridgeConfig, BridgeResult, RefineResult, class_counts, refine_labels, run_bridge
from .demo import DemoConfig, DemoResult, run_demo, small_demo_config

__all__ = [
    "BridgeConfig",
    "BridgeResult",
    "DemoConfig",
    "DemoResult",
    "RefineResult",
    "class_counts",
    "refine_labels",
    "run_bridge",
    "run_demo",
    "small_demo_config",
]
