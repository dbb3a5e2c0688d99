"""Incremental instance segmentation over a sequence of registered scans (after Algorithm 1 of
the disaster-site paper, with a join rule robust to noisy classes; ``join_rule="paper"`` runs it
as written): :class:`InstanceMap`, :func:`instance_scores` and the scan-sequence driver behind
``crossdomain incremental``. See :mod:`crossdomain.pipelines.incremental.map` and
docs/incremental.md.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "IncrementalConfig": "crossdomain.pipelines.incremental.config",
    "InstanceMap": "crossdomain.pipelines.incremental.map",
    "ScanReport": "crossdomain.pipelines.incremental.config",
    "instance_scores": "crossdomain.pipelines.incremental.scores",
    "label_scan": "crossdomain.pipelines.incremental.sequence",
    "list_scans": "crossdomain.pipelines.incremental.sequence",
    "photo_labeller": "crossdomain.pipelines.incremental.sequence",
    "poses_for": "crossdomain.pipelines.incremental.sequence",
    "read_calib_tr": "crossdomain.pipelines.incremental.sequence",
    "read_poses": "crossdomain.pipelines.incremental.sequence",
    "run_sequence": "crossdomain.pipelines.incremental.sequence",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
