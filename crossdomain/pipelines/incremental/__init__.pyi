"""Static names of ``crossdomain.pipelines.incremental`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .config import IncrementalConfig, ScanReport
from .map import InstanceMap
from .scores import instance_scores
from .sequence import (
    label_scan,
    list_scans,
    photo_labeller,
    poses_for,
    read_calib_tr,
    read_poses,
    run_sequence,
)

__all__ = [
    "IncrementalConfig",
    "InstanceMap",
    "ScanReport",
    "instance_scores",
    "label_scan",
    "list_scans",
    "photo_labeller",
    "poses_for",
    "read_calib_tr",
    "read_poses",
    "run_sequence",
]
