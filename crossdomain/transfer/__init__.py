"""Label transfer: per-view visibility, label lookup and multi-view voting (loaded lazily)."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "TransferConfig": "crossdomain.transfer.labels",
    "TransferResult": "crossdomain.transfer.labels",
    "PrecomputedSegmentations": "crossdomain.transfer.labels",
    "transfer_labels": "crossdomain.transfer.labels",
    "accumulate_views": "crossdomain.transfer.labels",
    "VoteTable": "crossdomain.transfer.votes",
    "Resolution": "crossdomain.transfer.votes",
    "view_votes": "crossdomain.transfer.visibility",
    "point_spacing": "crossdomain.transfer.visibility",
    "auto_radius_px": "crossdomain.transfer.visibility",
    "merge_instances": "crossdomain.transfer.instances",
    "InstanceResult": "crossdomain.transfer.instances",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'crossdomain.transfer' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
