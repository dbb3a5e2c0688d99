"""Checks of a scan sequence's inputs: do consecutive scans line up, what does the crop remove.

A wrong pose file (identity poses, SemanticKITTI camera poses used without ``Tr``, poses
matched to the wrong scans) gives a map that looks plausible and is wrong. Two consecutive
scans see mostly the same surfaces, so once both are in the world frame each point of the
later scan lies close to a point of the earlier one: :func:`alignment_residual` is the median
of those nearest-neighbour distances over the part of the later scan that the earlier one
covers (inside its crop box). Registered SemanticKITTI frames give about 0.1 m, the same
frames without ``--calib`` 0.95-1.9 m (docs/incremental.md); :data:`ALIGN_WARN_M` lies between.
"""

from __future__ import annotations

import numpy as np

from crossdomain.core.rigid import Rigid3

#: Median nearest-neighbour residual (metres) above which consecutive scans do not line up.
ALIGN_WARN_M = 0.5

#: A class is reported when more than this share of its labelled points lies beyond the crop.
CROP_WARN_SHARE = 0.5


def crop_box(points_in_scan: np.ndarray, crop_m: float | None) -> np.ndarray:
    """(N,) bool: the points within +-crop_m of the sensor in x, y and z (all with None)."""
    if crop_m is None:
        return np.ones(len(points_in_scan), bool)
    return (np.abs(points_in_scan) <= crop_m).all(axis=1)


def alignment_residual(points_in_scan: np.ndarray, world_from_scan: Rigid3, previous_in_scan: np.ndarray,
                       world_from_previous: Rigid3, *, crop_m: float | None = 15.0, max_points: int = 5000) -> float:
    """Median distance from the later scan's points to their nearest neighbours in the earlier
    scan, both in the world frame, over the later scan's points inside the earlier scan's crop.

    Parameters
    ----------
    points_in_scan : (N, 3) float64 the later scan, its sensor frame, metres.
    world_from_scan : its pose.
    previous_in_scan : (M, 3) float64 the earlier scan, its sensor frame.
    world_from_previous : its pose.
    crop_m : both scans are cropped to +-crop_m of their sensor first (None: not cropped).
    max_points : at most this many of the later scan's points are queried (evenly spaced).

    Returns
    -------
    float metres; NaN when the scans do not overlap (or one is empty).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> ground = np.column_stack([rng.uniform(-10, 10, (4000, 2)), np.zeros(4000)])
    >>> step = Rigid3.from_euler_zyx(0.0, 0.0, 0.0, translation=[1.0, 0, 0])
    >>> right = alignment_residual(step.inverse().apply(ground), step, ground, Rigid3.identity())
    >>> wrong = alignment_residual(step.inverse().apply(ground) + [0, 0, 1.0], step, ground, Rigid3.identity())
    >>> bool(right < 0.2), round(wrong, 2)
    (True, 1.0)
    """
    from scipy.spatial import cKDTree

    later = points_in_scan[crop_box(points_in_scan, crop_m)]
    earlier = previous_in_scan[crop_box(previous_in_scan, crop_m)]
    if not len(later) or not len(earlier):
        return float("nan")
    later_in_world = world_from_scan.apply(later[:: max(1, len(later) // max_points)])
    in_previous = world_from_previous.inverse().apply(later_in_world)
    overlap = later_in_world[crop_box(in_previous, crop_m)]
    if not len(overlap):
        return float("nan")
    distance, _ = cKDTree(world_from_previous.apply(earlier)).query(overlap)
    return float(np.median(distance))


def crop_losses(reports: list[dict]) -> dict[int, tuple[int, int]]:
    """Per class, (points beyond the crop, points given) summed over scan reports whose
    ``beyond_by_class`` column reads ``class:beyond/given ...``.

    Examples
    --------
    >>> crop_losses([{"beyond_by_class": "1:5/10 3:0/4"}, {"beyond_by_class": "1:1/2"}])
    {1: (6, 12), 3: (0, 4)}
    """
    out: dict[int, list[int]] = {}
    for r in reports:
        for item in str(r.get("beyond_by_class", "")).split():
            cls, _, counts = item.partition(":")
            beyond, _, given = counts.partition("/")
            acc = out.setdefault(int(cls), [0, 0])
            acc[0] += int(beyond)
            acc[1] += int(given)
    return {k: (v[0], v[1]) for k, v in sorted(out.items())}


def crop_warnings(reports: list[dict], crop_m: float | None, *, ignore_labels: tuple[int, ...] = (),
                  min_points: int = 100) -> list[str]:
    """One line per class (not in ``ignore_labels``) with more than :data:`CROP_WARN_SHARE` of
    its labelled points (and at least ``min_points`` of them) beyond the crop."""
    if crop_m is None:
        return []
    lines = []
    for cls, (beyond, given) in crop_losses(reports).items():
        if cls not in ignore_labels and given >= min_points and beyond > CROP_WARN_SHARE * given:
            lines.append(f"crop_m: {100 * beyond / given:.0f} % of the {given:,} points labelled class {cls} lie "
                         f"beyond the {crop_m:g} m crop and get no instance; raise crop_m (--config) to keep them")
    return lines
