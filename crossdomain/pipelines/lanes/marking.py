"""What makes a cluster of bright road voxels a painted marking, and why others are not.

Real paint is a thin bright stripe on the asphalt: narrow across the road (0.1-0.3 m), with
asphalt on both sides of it that is darker, long along the road and continuous or regularly
dashed. The bright lines a lidar also returns along a road are not: a kerb's foot or a fence's
base is the edge of the surface (no asphalt beyond it), a verge or a car is off the surface
(:mod:`.surface`), a bright patch is wide. :func:`judge_lanes` applies the checks in order
and gives the first one a cluster fails as its reason (``lanes.json``'s ``rejected``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crossdomain.pipelines.lanes.fit import LaneFit

#: The side strips of a lane start this far from its curve (clear of the paint's own voxels)
#: and end at ``SIDE_OUTER_M``.
SIDE_INNER_M = 0.25
SIDE_OUTER_M = 1.0
#: Each side strip must hold road surface voxels in at least this fraction of the lane's
#: painted 1 m steps.
MIN_SIDE_STEPS = 0.5
#: Largest fraction of a lane's points in one stretch of ``min_lane_length_m`` (a bright patch
#: and a far return or two make a long "line" whose points are nearly all in one place).
MAX_BUNCH = 0.75


@dataclass(frozen=True)
class MarkingRule:
    """The checks of :func:`judge_lanes` (fields of ``LaneConfig`` of the same names)."""

    min_lane_length_m: float = 4.0
    min_lane_coverage: float = 0.15
    max_marking_width_m: float = 0.4
    min_lane_contrast: float = 8.0
    cluster_eps_m: float = 0.2


@dataclass(frozen=True)
class RoadVoxels:
    """The road surface voxels in the road frame: ``s`` (V,), ``t`` (V,) metres, ``value`` (V,)
    normalised intensity, ``limit`` (V,) each one's threshold."""

    s: np.ndarray
    t: np.ndarray
    value: np.ndarray
    limit: np.ndarray

    @property
    def bright(self) -> np.ndarray:
        return self.value > self.limit


def _painted_steps(fit: LaneFit, s: np.ndarray) -> np.ndarray:
    s0 = fit.s_range[0]
    return np.unique(np.floor(s[fit.inliers] - s0).astype(np.int64))


def judge_lanes(fits: list[tuple[np.ndarray, LaneFit]], cand_s: np.ndarray, road: RoadVoxels,
                rule: MarkingRule) -> list[str]:
    """The reason each ``(members, fit)`` cluster is not a marking, ``""`` for a marking.

    Checks, in order: at least ``min_lane_length_m`` long; points in ``min_lane_coverage`` of
    its 1 m steps; at most :data:`MAX_BUNCH` of its points in one ``min_lane_length_m``
    stretch (a line's points spread along it, a dashed line's over its dashes); at most ``max_marking_width_m`` wide (twice the 90th percentile of its
    inliers' lateral residual, plus a voxel's spread); road surface on both sides (strips
    0.25-1 m from the curve, over the steps it is painted in, :data:`MIN_SIDE_STEPS` of them);
    both sides darker (their median intensity below their threshold: asphalt, not paint); its
    strip (``cluster_eps_m`` either side) holding bright voxels in ``min_lane_contrast`` times
    the proportion of its side strips.

    ``cand_s`` (M,) are the along-road coordinates of the candidates the fits' members index.
    """
    reasons = [""] * len(fits)
    bright = road.bright
    for j, (members, fit) in enumerate(fits):
        reasons[j] = _shape_reason(fit, rule)
        if not reasons[j]:
            reasons[j] = _surroundings_reason(fit, cand_s[members], road, bright, rule)
    return reasons


def _surroundings_reason(fit: LaneFit, cand_s: np.ndarray, road: RoadVoxels, bright: np.ndarray,
                         rule: MarkingRule) -> str:
    """Why the road around a lane-shaped cluster says it is no marking ("" when it is one)."""
    ends = fit.lateral(np.linspace(fit.s_range[0], fit.s_range[1], 9))
    near = np.flatnonzero((road.s >= fit.s_range[0]) & (road.s <= fit.s_range[1])
                          & (road.t >= ends.min() - 2 * SIDE_OUTER_M) & (road.t <= ends.max() + 2 * SIDE_OUTER_M))
    road = RoadVoxels(road.s[near], road.t[near], road.value[near], road.limit[near])
    bright = bright[near]
    steps = _painted_steps(fit, cand_s)
    step = np.floor(road.s - fit.s_range[0]).astype(np.int64)
    along = (road.s >= fit.s_range[0]) & (road.s <= fit.s_range[1]) & np.isin(step, steps)
    offset = road.t - fit.lateral(road.s)
    sides = np.zeros(len(road.s), bool)
    for sign, name in ((-1.0, "right"), (1.0, "left")):
        side = along & (sign * offset >= SIDE_INNER_M) & (sign * offset <= SIDE_OUTER_M)
        covered = len(np.unique(step[side])) / max(len(steps), 1)
        if covered < MIN_SIDE_STEPS:
            return (f"no road surface on its {name} side in {1 - covered:.0%} of its painted metres "
                    "(the surface's edge: a kerb, verge, fence or guardrail line)")
        excess = float(np.median(road.value[side] - road.limit[side]))
        if excess >= 0:
            return f"not brighter than the road on its {name} side (its median is {excess:.3g} above the threshold)"
        sides |= side
    if rule.min_lane_contrast == 0:
        return ""
    strip = along & (np.abs(offset) <= rule.cluster_eps_m)
    inside = bright[strip].mean() if strip.any() else 0.0
    beside = bright[sides].mean()
    if inside < rule.min_lane_contrast * beside:
        return (f"its strip holds bright points in {inside / max(beside, 1e-12):.1f}x the proportion of the road "
                f"beside it, below {rule.min_lane_contrast:g}x")
    return ""


def _shape_reason(fit: LaneFit, rule: MarkingRule) -> str:
    length = float(fit.s_range[1] - fit.s_range[0])
    bunch = _bunch(fit, rule.min_lane_length_m)
    if length < rule.min_lane_length_m:
        return f"{length:.1f} m long, shorter than {rule.min_lane_length_m:g} m"
    if fit.coverage < rule.min_lane_coverage:
        return f"points in {fit.coverage:.2f} of its 1 m steps, below {rule.min_lane_coverage:g}"
    if bunch > MAX_BUNCH:
        return (f"{bunch:.0%} of its points lie in one {rule.min_lane_length_m:g} m stretch (a patch, not a "
                "continuous or dashed line)")
    width = fit.width_m
    if width > rule.max_marking_width_m:
        return f"{width:.2f} m wide across the road, wider than {rule.max_marking_width_m:g} m (not a stripe)"
    return ""


def _bunch(fit: LaneFit, window_m: float) -> float:
    """Largest fraction of the fit's inliers within any ``window_m`` along the road."""
    ss = np.sort(fit.inlier_s)
    if len(ss) == 0:
        return 0.0
    ends = np.searchsorted(ss, ss + window_m, side="right")
    return float((ends - np.arange(len(ss))).max() / len(ss))
