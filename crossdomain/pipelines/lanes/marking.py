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


@dataclass(frozen=True)
class MarkingRule:
    """The checks of :func:`judge_lanes` (fields of ``LaneConfig`` of the same names)."""

    min_lane_length_m: float = 4.0
    min_lane_coverage: float = 0.15
    max_marking_width_m: float = 0.4
    max_lane_gap_m: float = 12.0
    min_lane_contrast: float = 20.0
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
    its 1 m steps; no gap longer than ``max_lane_gap_m`` between its points (dashes recur); at most ``max_marking_width_m`` wide (twice the 90th percentile of its
    inliers' lateral residual, plus a voxel's spread); road surface on both sides (strips
    0.25-1 m from the curve, over the steps it is painted in, :data:`MIN_SIDE_STEPS` of them);
    both sides darker (their median intensity below their threshold: asphalt, not paint); its strip (``cluster_eps_m`` either side) holding bright voxels in
    ``min_lane_contrast`` times the proportion of the road outside all strips.

    ``cand_s`` (M,) are the along-road coordinates of the candidates the fits' members index.
    """
    reasons = [""] * len(fits)
    strips = np.zeros(len(road.s), bool)
    for j, (members, fit) in enumerate(fits):
        reasons[j] = _shape_reason(fit, rule)
        if reasons[j]:
            continue
        steps = _painted_steps(fit, cand_s[members])
        step = np.floor(road.s - fit.s_range[0]).astype(np.int64)
        along = (road.s >= fit.s_range[0]) & (road.s <= fit.s_range[1]) & np.isin(step, steps)
        offset = road.t - fit.lateral(road.s)
        strips |= along & (np.abs(offset) <= rule.cluster_eps_m)
        for sign, name in ((-1.0, "right"), (1.0, "left")):
            side = along & (sign * offset >= SIDE_INNER_M) & (sign * offset <= SIDE_OUTER_M)
            covered = len(np.unique(step[side])) / max(len(steps), 1)
            if covered < MIN_SIDE_STEPS:
                reasons[j] = (f"no road surface on its {name} side in {1 - covered:.0%} of its painted metres "
                              "(the surface's edge: a kerb, verge, fence or guardrail line)")
                break
            excess = float(np.median(road.value[side] - road.limit[side]))
            if excess >= 0:
                reasons[j] = (f"not brighter than the road on its {name} side (its median is {excess:.3g} above "
                              "the threshold)")
                break
    outside = ~strips
    bright = road.bright
    background = bright[outside].mean() if outside.any() else 0.0
    for j, (members, fit) in enumerate(fits):
        if reasons[j] or rule.min_lane_contrast == 0:
            continue
        steps = _painted_steps(fit, cand_s[members])
        step = np.floor(road.s - fit.s_range[0]).astype(np.int64)
        strip = ((road.s >= fit.s_range[0]) & (road.s <= fit.s_range[1]) & np.isin(step, steps)
                 & (np.abs(road.t - fit.lateral(road.s)) <= rule.cluster_eps_m))
        inside = bright[strip].mean() if strip.any() else 0.0
        if inside < rule.min_lane_contrast * background:
            reasons[j] = (f"its strip holds bright points in {inside / max(background, 1e-12):.1f}x the road's "
                          f"proportion, below {rule.min_lane_contrast:g}x")
    return reasons


def _shape_reason(fit: LaneFit, rule: MarkingRule) -> str:
    length = float(fit.s_range[1] - fit.s_range[0])
    if length < rule.min_lane_length_m:
        return f"{length:.1f} m long, shorter than {rule.min_lane_length_m:g} m"
    if fit.coverage < rule.min_lane_coverage:
        return f"points in {fit.coverage:.2f} of its 1 m steps, below {rule.min_lane_coverage:g}"
    if fit.max_gap_m > rule.max_lane_gap_m:
        return (f"a gap of {fit.max_gap_m:.1f} m along it, longer than {rule.max_lane_gap_m:g} m (neither continuous "
                "nor regularly dashed)")
    width = fit.width_m
    if width > rule.max_marking_width_m:
        return f"{width:.2f} m wide across the road, wider than {rule.max_marking_width_m:g} m (not a stripe)"
    return ""
