"""The vote table: per-point, per-class evidence accumulated over views.

Voting is a *sum* over views, so it is associative and commutative: views can be processed in
any order, in chunks, on several workers, and a saved table can be resumed. Floating-point sums
are exact here as long as the weights are exactly representable partial sums (integer weights
always are); with arbitrary float weights two orders agree to float32 rounding, which the
accumulation avoids by summing in float64.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError


@numba.njit(cache=True, nogil=True)
def _accumulate(votes, seen, point_index, labels, weights):  # pragma: no cover - compiled
    n, c = votes.shape
    for i in range(point_index.shape[0]):
        p = point_index[i]
        lab = labels[i]
        if p < 0 or p >= n:
            continue
        seen[p] += 1
        if lab < 0 or lab >= c:
            continue
        votes[p, lab] += weights[i]


@dataclass(eq=False)
class Resolution:
    """Per-point result of :meth:`VoteTable.resolve`, aligned with the cloud.

    labels : (N,) int32, -1 where the evidence is below the thresholds.
    confidence : (N,) float32, winning class's share of the votes (0 where no votes).
    votes : (N,) float32, total vote weight.
    views : (N,) int32, number of views that saw the point (labelled or not).
    """

    labels: np.ndarray
    confidence: np.ndarray
    votes: np.ndarray
    views: np.ndarray


class VoteTable:
    """(N, C) float64 accumulated votes plus (N,) int32 view counts.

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
        #: Names of the views whose votes the table holds (resuming skips them).
        self.views_done: list[str] = []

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
        _accumulate(self.votes, self.views, idx, lab, w)

    def __iadd__(self, other: "VoteTable") -> "VoteTable":
        if other.votes.shape != self.votes.shape:
            raise ValidationError(f"VoteTable: cannot add a {other.votes.shape} table to a {self.votes.shape} one")
        self.votes += other.votes
        self.views += other.views
        self.views_done += [v for v in other.views_done if v not in self.views_done]
        return self

    def __add__(self, other: "VoteTable") -> "VoteTable":
        out = self.copy()
        out += other
        return out

    def copy(self) -> "VoteTable":
        out = VoteTable(self.num_points, self.num_classes)
        out.votes[:] = self.votes
        out.views[:] = self.views
        out.views_done = list(self.views_done)
        return out

    def resolve(self, *, min_votes: float = 1.0, min_agreement: float = 0.0) -> Resolution:
        """Per-point winner: argmax of the votes (ties: the smaller class id).

        Parameters
        ----------
        min_votes : total vote weight a point needs to get a label.
        min_agreement : share of its votes the winning class needs, in [0, 1].
        """
        if not 0.0 <= float(min_agreement) <= 1.0:
            raise ValidationError(f"min_agreement: expected a value in [0, 1], got {min_agreement}")
        total = self.votes.sum(axis=1)
        if self.num_points == 0:
            winner = np.zeros(0, dtype=np.int64)
            top = np.zeros(0)
        else:
            winner = self.votes.argmax(axis=1)
            top = self.votes[np.arange(self.num_points), winner]
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(total > 0, top / np.where(total > 0, total, 1.0), 0.0)
        ok = (total >= float(min_votes)) & (total > 0) & (share >= float(min_agreement))
        return Resolution(labels=np.where(ok, winner, -1).astype(np.int32),
                          confidence=share.astype(np.float32), votes=total.astype(np.float32),
                          views=self.views.copy())

    def save(self, path: str | os.PathLike) -> Path:
        """Write the table as ``.npz`` atomically (resume later with :meth:`load`)."""
        from crossdomain.io.atomic import write_atomic

        p = Path(path)
        if p.suffix != ".npz":
            raise ValidationError(f"{p}: vote tables are saved as .npz")

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, votes=self.votes, views=self.views, views_done=np.array(self.views_done, dtype=str),
                         format=np.array("crossdomain.VoteTable/1"))
        return write_atomic(p, write)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "VoteTable":
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such vote table")
        try:
            with np.load(p, allow_pickle=False) as z:
                if str(z["format"]) != "crossdomain.VoteTable/1":
                    raise FileFormatError(f"{p}: not a crossdomain vote table (format {z['format']!s})")
                votes, views = z["votes"], z["views"]
                done = [str(v) for v in z["views_done"]] if "views_done" in z else []
        except (KeyError, ValueError, OSError) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"{p}: not a readable vote table ({exc})") from None
        if votes.ndim != 2 or views.shape != (votes.shape[0],):
            raise FileFormatError(f"{p}: votes {votes.shape} and views {views.shape} disagree")
        t = cls(*votes.shape)
        t.votes[:] = votes
        t.views[:] = views
        t.views_done = done
        return t
