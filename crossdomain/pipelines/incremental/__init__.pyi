"""Static names of ``crossdomain.pipelines.incremental`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .map import IncrementalConfig, InstanceMap, ScanReport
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
    "label_scan",
    "list_scans",
    "photo_labeller",
    "poses_for",
    "read_calib_tr",
    "read_poses",
    "run_sequence",
]
