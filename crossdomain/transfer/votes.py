"""The vote table: per-point, per-class evidence accumulated over views.

Voting is a *sum* over views, so it is associative and commutative: views can be processed in
any order, in chunks, on several workers, and a saved table can be resumed. Floating-point sums
are exact here as long as the weights are exactly representable partial sums (integer weights
always are); with arbitrary float weights two orders agree to float32 rounding, which the
accumulation avoids by summing in float64.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError

_FORMAT = "crossdomain.VoteTable/2"


@numba.njit(cache=True, nogil=True)
def _accumulate(votes, seen, voters, point_index, labels, weights):  # pragma: no cover - compiled
    n, c = votes.shape
    for i in range(point_index.shape[0]):
        p = point_index[i]
        lab = labels[i]
        if p < 0 or p >= n:
            continue
        seen[p] += 1
        if lab < 0 or lab >= c:
            continue
        voters[p] += 1
        votes[p, lab] += weights[i]


def cloud_fingerprint(points_in_world: np.ndarray) -> dict:
    """What identifies a cloud for a vote table: point count, bounds, and a hash of the
    coordinates of up to 4,096 points spread over the rows (so a re-export with its points in
    another order, or moved, does not match).

    Examples
    --------
    >>> a = np.arange(12.0).reshape(4, 3)
    >>> cloud_fingerprint(a) == cloud_fingerprint(a.copy()), cloud_fingerprint(a) == cloud_fingerprint(a[::-1])
    (True, False)
    """
    xyz = np.ascontiguousarray(points_in_world, dtype=np.float64)
    n = len(xyz)
    rows = np.unique(np.linspace(0, n - 1, min(n, 4096)).astype(np.int64)) if n else np.zeros(0, np.int64)
    bounds = np.concatenate([xyz.min(axis=0), xyz.max(axis=0)]).tolist() if n else []
    return {"points": int(n), "bounds": bounds, "sample_sha256": hashlib.sha256(xyz[rows].tobytes()).hexdigest()}


def view_fingerprint(view: Any) -> str:
    """A hash of a view's name, camera (every parameter) and ``cam_from_world`` pose.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> a = view_fingerprint(RigView("a.png", cam, Rigid3.identity()))
    >>> moved = view_fingerprint(RigView("a.png", cam, Rigid3(np.eye(3), np.array([0.0, 0.0, 0.001]))))
    >>> len(a), a == view_fingerprint(RigView("a.png", cam, Rigid3.identity())), a == moved
    (64, True, False)
    """
    import dataclasses

    cam = view.camera
    params = dataclasses.asdict(cam) if dataclasses.is_dataclass(cam) else dict(vars(cam))
    pose = np.asarray(view.cam_from_world.matrix(), np.float64)
    text = json.dumps([str(view.name), type(cam).__name__, _plain(params)], sort_keys=True)
    return hashlib.sha256(text.encode() + pose.tobytes()).hexdigest()


def _plain(value: Any) -> Any:
    """JSON-able form of camera parameters; floats as exact hex strings."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value).hex()
    if isinstance(value, np.generic):
        return value.item()
    return value if value is None or isinstance(value, (bool, int, str)) else repr(value)


@dataclass(eq=False)
class Resolution:
    """Per-point result of :meth:`VoteTable.resolve`, aligned with the cloud.

    labels : (N,) int32, -1 where the evidence is below the thresholds.
    confidence : (N,) float32, winning class's share of the votes (0 where no votes).
    votes : (N,) float32, total vote weight.
    views : (N,) int32, number of views that saw the point (labelled or not).
    voters : (N,) int32, number of views that cast a class vote for the point.

    Examples
    --------
    >>> t = VoteTable(2, 2)
    >>> t.add(np.array([0, 0, 1]), np.array([1, 1, -1]))
    >>> r = t.resolve()
    >>> r.labels.tolist(), r.views.tolist(), r.voters.tolist(), r.votes.tolist()
    ([1, -1], [2, 1], [2, 0], [2.0, 0.0])
    """

    labels: np.ndarray
    confidence: np.ndarray
    votes: np.ndarray
    views: np.ndarray
    voters: np.ndarray


class VoteTable:
    """(N, C) float64 accumulated votes plus (N,) int32 counts of the views that saw each point
    and of those that voted for a class.

    A table remembers what its votes belong to: the cloud (:func:`cloud_fingerprint`), the
    class names and each view done (:func:`view_fingerprint`); :meth:`check` refuses a cloud,
    class map or re-posed view that differs, so a resumed table never votes for the wrong points.

    Examples
    --------
    >>> t = VoteTable(3, 2)
    >>> t.add(np.array([0, 0, 1]), np.array([1, 1, 0]))
    >>> t.add(np.array([0, 2]), np.array([0, -1]))  # point 2 seen, no label
    >>> r = t.resolve()
    >>> r.labels.tolist(), [round(float(c), 3) for c in r.confidence], r.views.tolist()
    ([1, 0, -1], [0.667, 1.0, 0.0], [3, 1, 1])
    """

    def __init__(self, num_points: int, num_classes: int):
        if int(num_points) < 0 or int(num_classes) < 1:
            raise ValidationError(f"VoteTable: expected num_points >= 0 and num_classes >= 1, got {num_points}, {num_classes}")
        self.votes = np.zeros((int(num_points), int(num_classes)), dtype=np.float64)
        self.views = np.zeros(int(num_points), dtype=np.int32)
        self.voters = np.zeros(int(num_points), dtype=np.int32)
        #: Names of the views whose votes the table holds (resuming skips them).
        self.views_done: list[str] = []
        #: view name -> :func:`view_fingerprint` of the views done (when known).
        self.view_fingerprints: dict[str, str] = {}
        #: :func:`cloud_fingerprint` of the cloud the votes are for, and the class names (once bound).
        self.cloud: dict | None = None
        self.class_names: list[str] | None = None

    @property
    def num_points(self) -> int:
        return self.votes.shape[0]

    @property
    def num_classes(self) -> int:
        return self.votes.shape[1]

    def add(self, point_index: Any, labels: Any, weights: Any = None) -> None:
        """Add one vote per (point, label) pair; label -1 marks the point as seen without a vote.

        Parameters
        ----------
        point_index : (M,) int, rows of the cloud.
        labels : (M,) int, class ids in 0..C-1 or -1.
        weights : (M,) float, default 1.
        """
        idx = np.ascontiguousarray(point_index, dtype=np.int64)
        lab = np.ascontiguousarray(labels, dtype=np.int64)
        if idx.ndim != 1 or lab.shape != idx.shape:
            raise ValidationError(f"point_index and labels: expected equal (M,) arrays, got {idx.shape} and {lab.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_points):
            raise ValidationError(f"point_index: expected rows in 0..{self.num_points - 1}, got {idx.min()}..{idx.max()}")
        if lab.size and (lab.min() < -1 or lab.max() >= self.num_classes):
            raise ValidationError(
                f"labels: expected class ids in -1..{self.num_classes - 1}, got {lab.min()}..{lab.max()}")
        w = np.ones(idx.size) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
        if w.shape != idx.shape or not np.isfinite(w).all() or (w.size and w.min() < 0):
            raise ValidationError(f"weights: expected ({idx.size},) finite values >= 0, got shape {w.shape}")
        _accumulate(self.votes, self.views, self.voters, idx, lab, w)

    def bind(self, points_in_world: np.ndarray | None = None, class_map: Any = None, *, name: str = "table") -> None:
        """Check the table against a cloud and class map (:meth:`check`) and record them where
        it does not know them yet."""
        self.check(points_in_world, class_map, name=name)
        if points_in_world is not None and self.cloud is None:
            self.cloud = cloud_fingerprint(points_in_world)
        if class_map is not None and self.class_names is None:
            self.class_names = [str(n) for n in class_map.names]

    def check(self, points_in_world: np.ndarray | None = None, class_map: Any = None, views: Any = (), *,
              name: str = "table") -> None:
        """Refuse a cloud, class map or views that differ from those the votes were cast for.

        Parameters
        ----------
        points_in_world : (N, 3) the cloud to resume on; compared by :func:`cloud_fingerprint`.
        class_map : its names must be the table's, in the same order.
        views : views whose names the table has done must have the same camera and pose.
        name : how messages call the table (the CLI passes ``--votes PATH``).

        Raises
        ------
        ValidationError
            One line naming what differs.
        """
        if points_in_world is not None and len(points_in_world) != self.num_points:
            raise ValidationError(f"{name}: holds votes for {self.num_points:,} points, the cloud has "
                                  f"{len(points_in_world):,}")
        if points_in_world is not None and self.cloud is not None:
            got = cloud_fingerprint(points_in_world)
            if got != self.cloud:
                what = "other bounds" if got["bounds"] != self.cloud["bounds"] else \
                    "the same count and bounds but other coordinates or point order (a re-export?)"
                raise ValidationError(f"{name}: its votes were cast on another cloud ({what}); "
                                      "use the cloud they were cast on, or another vote file")
        if class_map is not None and self.class_names is not None \
                and [str(n) for n in class_map.names] != self.class_names:
            raise ValidationError(f"{name}: its classes are {self.class_names}, the segmenter's are "
                                  f"{list(class_map.names)}")
        if class_map is not None and len(class_map) != self.num_classes:
            raise ValidationError(f"{name}: holds {self.num_classes} classes, the segmenter has {len(class_map)}")
        for view in views:
            known = self.view_fingerprints.get(view.name)
            if known is not None and known != view_fingerprint(view):
                raise ValidationError(f"{name}: view {view.name!r} was voted with another camera or pose; "
                                      "use another vote file to vote with the new one")

    def __iadd__(self, other: "VoteTable") -> "VoteTable":
        if other.votes.shape != self.votes.shape:
            raise ValidationError(f"VoteTable: cannot add a {other.votes.shape} table to a {self.votes.shape} one")
        shared = sorted(set(self.views_done) & set(other.views_done))
        if shared:
            raise ValidationError(f"VoteTable: both tables hold the votes of views {shared[:5]}"
                                  f"{' ...' if len(shared) > 5 else ''}; adding them would count those views twice")
        if self.cloud is not None and other.cloud is not None and self.cloud != other.cloud:
            raise ValidationError("VoteTable: the tables hold votes for different clouds")
        if self.class_names is not None and other.class_names is not None and self.class_names != other.class_names:
            raise ValidationError(f"VoteTable: classes {self.class_names} and {other.class_names} differ")
        self.votes += other.votes
        self.views += other.views
        self.voters += other.voters
        self.views_done += other.views_done
        self.view_fingerprints.update(other.view_fingerprints)
        self.cloud = self.cloud if self.cloud is not None else other.cloud
        self.class_names = self.class_names if self.class_names is not None else other.class_names
        return self

    def __add__(self, other: "VoteTable") -> "VoteTable":
        out = self.copy()
        out += other
        return out

    def copy(self) -> "VoteTable":
        out = VoteTable(self.num_points, self.num_classes)
        out.votes[:] = self.votes
        out.views[:] = self.views
        out.voters[:] = self.voters
        out.views_done = list(self.views_done)
        out.view_fingerprints = dict(self.view_fingerprints)
        out.cloud = None if self.cloud is None else dict(self.cloud)
        out.class_names = None if self.class_names is None else list(self.class_names)
        return out

    def resolve(self, *, min_votes: int = 1, min_agreement: float = 0.0) -> Resolution:
        """Per-point winner: argmax of the votes (ties: the smaller class id).

        Parameters
        ----------
        min_votes : number of views that must cast a class vote for a point before it gets a
            label. A count, so it means the same whatever the weights are (one vote per view,
            the segmenter's confidence, incidence or distance weights).
        min_agreement : share of its vote weight the winning class needs, in [0, 1].
        """
        if not 0.0 <= float(min_agreement) <= 1.0:
            raise ValidationError(f"min_agreement: expected a value in [0, 1], got {min_agreement}")
        if float(min_votes) != int(min_votes) or int(min_votes) < 0:
            raise ValidationError(f"min_votes: expected a whole number of views >= 0, got {min_votes}")
        total = self.votes.sum(axis=1)
        if self.num_points == 0:
            winner = np.zeros(0, dtype=np.int64)
            top = np.zeros(0)
        else:
            winner = self.votes.argmax(axis=1)
            top = self.votes[np.arange(self.num_points), winner]
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(total > 0, top / np.where(total > 0, total, 1.0), 0.0)
        ok = (self.voters >= int(min_votes)) & (total > 0) & (share >= float(min_agreement))
        return Resolution(labels=np.where(ok, winner, -1).astype(np.int32),
                          confidence=share.astype(np.float32), votes=total.astype(np.float32),
                          views=self.views.copy(), voters=self.voters.copy())

    def save(self, path: str | os.PathLike) -> Path:
        """Write the table and what it belongs to as ``.npz`` atomically (resume with :meth:`load`)."""
        from crossdomain.io.atomic import write_atomic

        p = Path(path)
        if p.suffix != ".npz":
            raise ValidationError(f"{p}: vote tables are saved as .npz")
        meta = {"cloud": self.cloud, "class_names": self.class_names, "view_fingerprints": self.view_fingerprints}

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, votes=self.votes, views=self.views, voters=self.voters,
                         views_done=np.array(self.views_done, dtype=str), meta=np.array(json.dumps(meta)),
                         format=np.array(_FORMAT))
        return write_atomic(p, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "VoteTable":
        """Read a table written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            No such file.
        FileFormatError
            Not a vote table (any other file, or one from a crossdomain without fingerprints).
        """
        import zipfile

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such vote table")
        expected = "expected a vote table (.npz) written by `crossdomain transfer --votes` or VoteTable.save"
        if not zipfile.is_zipfile(p):
            raise FileFormatError(f"{p}: not a vote table; {expected}")
        try:
            with np.load(p, allow_pickle=False) as z:
                fmt = str(z["format"]) if "format" in z else "none"
                if fmt != _FORMAT:
                    old = fmt == "crossdomain.VoteTable/1"
                    raise FileFormatError(
                        f"{p}: a vote table of an older crossdomain, without the fingerprints that keep a resumed run "
                        "on the same cloud and views; start a new one" if old else
                        f"{p}: not a vote table (format {fmt}); {expected}")
                votes, views, voters = z["votes"], z["views"], z["voters"]
                done = [str(v) for v in z["views_done"]]
                meta = json.loads(str(z["meta"]))
        except (KeyError, ValueError, OSError, zipfile.BadZipFile) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"{p}: not a readable vote table ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}); {expected}") from None
        if votes.ndim != 2 or views.shape != (votes.shape[0],) or voters.shape != views.shape:
            raise FileFormatError(f"{p}: votes {votes.shape}, views {views.shape} and voters {voters.shape} disagree")
        t = cls(*votes.shape)
        t.votes[:] = votes
        t.views[:] = views
        t.voters[:] = voters
        t.views_done = done
        t.view_fingerprints = {str(k): str(v) for k, v in (meta.get("view_fingerprints") or {}).items()}
        t.cloud = meta.get("cloud")
        t.class_names = meta.get("class_names")
        return t
