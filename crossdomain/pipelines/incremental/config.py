"""Settings of the incremental instance map and the report of one scan step.

:class:`IncrementalConfig` holds the paper's values where it gives them (0.1 m voxels, the
15 m crop) and ours where it does not (neighbour distance, normal threshold, the robust join
rule's parameters; docs/incremental.md says how they were set). :class:`ScanReport` is what one
:meth:`~crossdomain.pipelines.incremental.InstanceMap.add_scan` did, one row of ``scans.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive

#: Instances of fewer points than this are counted as small in the reports (fragments).
SMALL_POINTS = 5
#: With the robust rule a new point keeps its given class while that class holds at least this
#: share of its neighbourhood (neighbours of any class within radius_m); else it takes the most
#: frequent one. A fifth: an isolated error flips, the rim of a small object on the ground keeps
#: its class (a third cost the clean corridor 0.05 NMI; a tenth let 20 % flips through,
#: docs/incremental.md).
KEEP_CLASS_SHARE = 0.2
#: The join rules of :class:`IncrementalConfig`.
JOIN_RULES = ("robust", "paper")


@dataclass(frozen=True)
class IncrementalConfig:
    """Settings of the incremental instance map (serialisable to YAML/JSON).

    Attributes
    ----------
    voxel_size_m : side of the voxel hash; one map point per voxel (the paper's 0.1 m).
    crop_m : keep scan points within +-crop_m of the sensor in x, y and z (the paper's 15 m);
        None keeps all.
    radius_m : neighbour distance ("distance limit k" of Algorithm 1; not given by the paper).
    normal_angle_deg : largest angle between two normals of one instance (not given by the paper).
    max_linearity : a neighbourhood with linearity (l1 - l2) / l1 above this has no normal.
    ignore_labels : classes that get no instance (-1 never gets one).
    join_rule : ``"robust"`` (default): a new point's class is first smoothed over its
        neighbours of any class within ``radius_m`` (it takes their most frequent class unless
        its own holds :data:`KEEP_CLASS_SHARE`, a fifth, of them; a point so changed links to
        its nearest neighbour of the new class only, so it never bridges two groups); an
        instance shows only with ``min_instance_points`` points or more (a smaller one keeps a
        hidden id and reads -1 until later points linked to it make it large enough); a group
        that reaches several instances merges them (union-find). ``"paper"``: Algorithm 1 as
        written: the given classes, every group opens an instance or joins the oldest it
        reaches, no merge.
    min_instance_points : the fewest points of an instance shown (``"robust"`` only; 20, set
        on the synthetic street of seed 0, docs/incremental.md).
    """

    voxel_size_m: float = 0.1
    crop_m: float | None = 15.0
    radius_m: float = 0.5
    normal_angle_deg: float = 15.0
    max_linearity: float = 0.9
    ignore_labels: tuple[int, ...] = ()
    join_rule: str = "robust"
    min_instance_points: int = 20

    def __post_init__(self) -> None:
        positive(self.voxel_size_m, name="voxel_size_m")
        if self.crop_m is not None:
            positive(self.crop_m, name="crop_m")
        positive(self.radius_m, name="radius_m")
        if not 0 <= self.normal_angle_deg <= 90:
            raise ValidationError(f"normal_angle_deg: expected a value in [0, 90], got {self.normal_angle_deg}")
        if not 0 < self.max_linearity <= 1:
            raise ValidationError(f"max_linearity: expected a value in (0, 1], got {self.max_linearity}")
        object.__setattr__(self, "ignore_labels", tuple(int(v) for v in self.ignore_labels))
        if self.join_rule not in JOIN_RULES:
            raise ValidationError(f"join_rule: expected one of {JOIN_RULES}, got {self.join_rule!r}")
        if not isinstance(self.min_instance_points, (int, np.integer)) or self.min_instance_points < 1:
            raise ValidationError(f"min_instance_points: expected an integer >= 1, got {self.min_instance_points!r}")


@dataclass(frozen=True)
class ScanReport:
    """What one :meth:`InstanceMap.add_scan` did.

    Attributes
    ----------
    scan : index of the scan (0 for the first added).
    name : the name it was given ("" when none).
    points_in : points given; points_cropped : those inside the crop box.
    points_new : points added to the map (first in a free voxel); the rest were duplicates.
    points_neighbors : map points within ``radius_m`` of a new point (their normals were updated).
    points_touched : distinct map points the step read (new points, their neighbours and the
        neighbours' neighbours): the work of the scan.
    edges : neighbour pairs examined.
    opened : ids of the instances this scan opened.
    joined : ids of existing instances that received points.
    merges : (kept, merged) id pairs, in the order they happened.
    seconds : wall time of the instance step.
    new_rows : (points_new,) int64 rows of ``points_in_scan`` that became map points, in map order.
    pending : map points in groups still under ``min_instance_points`` (instance -1 until they
        grow) after this scan.
    instances : live instances after this scan; small_instances : those of fewer than
        :data:`SMALL_POINTS` points; small_share : the share of the map's points with an
        instance that lie in those.
    beyond_by_class : per class of the given labels (>= 0), (class, points beyond the crop,
        points given), sorted by class.
    """

    scan: int
    name: str
    points_in: int
    points_cropped: int
    points_new: int
    points_neighbors: int
    points_touched: int
    edges: int
    opened: tuple[int, ...]
    joined: tuple[int, ...]
    merges: tuple[tuple[int, int], ...]
    seconds: float
    new_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    pending: int = 0
    instances: int = 0
    small_instances: int = 0
    small_share: float = 0.0
    beyond_by_class: tuple[tuple[int, int, int], ...] = ()

    def row(self) -> dict:
        """The report as one flat CSV row."""
        return {"scan": self.scan, "name": self.name, "points_in": self.points_in,
                "points_cropped": self.points_cropped, "points_beyond_crop": self.points_in - self.points_cropped,
                "points_new": self.points_new,
                "points_duplicate": self.points_cropped - self.points_new, "points_neighbors": self.points_neighbors,
                "points_touched": self.points_touched, "edges": self.edges, "opened": len(self.opened),
                "joined": len(self.joined), "merges": " ".join(f"{a}<-{b}" for a, b in self.merges),
                "pending": self.pending, "instances": self.instances,
                "small_instances": self.small_instances, "small_share": round(self.small_share, 6),
                "beyond_by_class": " ".join(f"{c}:{b}/{n}" for c, b, n in self.beyond_by_class),
                "seconds": round(self.seconds, 6)}
