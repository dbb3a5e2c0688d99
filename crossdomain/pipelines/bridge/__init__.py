"""Bridge / survey label transfer (Martens, Blut, Blankenbach): photos -> votes -> refined labels.

``run_bridge(cloud, views, segmenter)`` transfers labels and refines them
(:mod:`~crossdomain.pipelines.bridge.workflow`); ``run_demo`` runs the whole job on the built-in
synthetic bridge (:mod:`~crossdomain.pipelines.bridge.demo`, ``crossdomain demo``). See docs/transfer.md.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "BridgeConfig": "crossdomain.pipelines.bridge.workflow",
    "BridgeResult": "crossdomain.pipelines.bridge.workflow",
    "RefineResult": "crossdomain.pipelines.bridge.workflow",
    "class_counts": "crossdomain.pipelines.bridge.workflow",
    "refine_labels": "crossdomain.pipelines.bridge.workflow",
    "run_bridge": "crossdomain.pipelines.bridge.workflow",
    "DemoConfig": "crossdomain.pipelines.bridge.demo",
    "DemoResult": "crossdomain.pipelines.bridge.demo",
    "run_demo": "crossdomain.pipelines.bridge.demo",
    "small_demo_config": "crossdomain.pipelines.bridge.demo",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
