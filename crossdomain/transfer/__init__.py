"""Label transfer: per-view visibility, label lookup and multi-view voting (loaded lazily)."""

from __future__ import annotations

from crossdomain._lazy import lazy_exports
_EXPORTS = {
    "TransferConfig": "crossdomain.transfer.labels",
    "TransferResult": "crossdomain.transfer.labels",
    "PrecomputedSegmentations": "crossdomain.transfer.labels",
    "transfer_labels": "crossdomain.transfer.labels",
    "accumulate_views": "crossdomain.transfer.labels",
    "VoteTable": "crossdomain.transfer.votes",
    "Resolution": "crossdomain.transfer.votes",
    "view_votes": "crossdomain.transfer.visibility",
    "ViewVisibility": "crossdomain.transfer.visibility",
    "SeededSegmenter": "crossdomain.transfer.prompts",
    "view_prompts": "crossdomain.transfer.prompts",
    "merge_instances": "crossdomain.transfer.instances",
    "InstanceResult": "crossdomain.transfer.instances",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
