"""Static names of ``crossdomain.transfer`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .labels import (
    PrecomputedSegmentations,
    TransferConfig,
    TransferResult,
    accumulate_views,
    transfer_labels,
)
from .votes import Resolution, VoteTable
from .visibility import ViewVisibility, view_votes
from .prompts import SeededSegmenter, view_prompts
from .instances import InstanceResult, merge_instances

__all__ = [
    "InstanceResult",
    "PrecomputedSegmentations",
    "Resolution",
    "SeededSegmenter",
    "TransferConfig",
    "TransferResult",
    "ViewVisibility",
    "VoteTable",
    "accumulate_views",
    "merge_instances",
    "transfer_labels",
    "view_prompts",
    "view_votes",
]
