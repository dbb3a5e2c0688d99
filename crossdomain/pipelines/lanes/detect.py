"""``detect_lanes``: the lane paper's pipeline on one cloud, and its configuration.

Steps (the paper's, with what it leaves open filled in):

1. **Local frame**: geographic input to east-north-up around the mean position, metric input
   shifted by its mean (:mod:`.frame`).
2. **Voxels** of ``voxel_size_m`` (0.1 m), one point per voxel carrying its maximum intensity.
3. **Radius outlier removal**: a voxel needs ``outlier_min_neighbors`` others within
   ``outlier_radius_m``.
4. **Road surface**: RANSAC planes per ``road_tile_m`` tile with a planarity check
   (:func:`.stages.road_surface`; ``road_tile_m = 0`` fits the paper's single plane), then the
   largest continuous piece of it and, on it, the voxels within ``max_height_m`` of the local
   surface (:mod:`.surface`): kerbs, verges, guardrails and cars are off it.
5. **Intensity threshold** on normalised intensity: raw values divided by the scan's nominal full
   scale (1, 100, 255 or 65535, detected robustly: :func:`.stages.intensity_full_scale`).
   ``"relative"`` (the default) puts the threshold at the road surface's median + ``relative_k``
   robust spreads (1.4826 MAD), so it follows the sensor's own asphalt; a number is the paper's
   absolute threshold (0.5); ``"otsu"`` picks it from the road's intensities. Candidates are road
   voxels *above* the threshold.
6. **Direction, lanes, curves** (:mod:`.fit`): heading and bend by an offset-histogram Hough (or
   PCA) search, DBSCAN on the straightened lateral offsets, a line or quadratic per lane.
7. **Marking checks** (:mod:`.marking`): long enough, covered, a narrow stripe, road surface
   and darker asphalt on both sides, denser in bright points than the road; each rejected
   cluster and its reason go to ``LaneResult.rejected``.

The paper's own numbers: 430k points to 84k after steps 2-3, 8 lanes, threshold 0.5.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.pipelines.lanes.fit import (LaneFit, cluster_offsets, fit_lane, from_road, heading_peaks,
                                             road_coordinates, road_direction)
from crossdomain.io.local_frame import LocalFrame, local_frame
from crossdomain.pipelines.lanes.marking import MarkingRule, RoadVoxels, judge_lanes
from crossdomain.pipelines.lanes.stages import (asphalt_statistics, intensity_full_scale, otsu_threshold,
                                                radius_outlier_inliers, road_tiles, voxel_max_intensity)
from crossdomain.pipelines.lanes.surface import continuous_surface, local_level
from crossdomain.io.config import ConfigFile

STAGES = ("frame", "voxels", "outliers", "road", "threshold", "lanes")
#: Headings tried for lanes (:func:`.fit.heading_peaks`): a junction, a lay-by or two roads in one
#: scan have markings in more than one direction.
HEADINGS = 3
#: ... the next one tried only while the lanes found so far leave at least this fraction of the
#: candidates.
LEFT_FOR_ANOTHER_HEADING = 0.1


@dataclass(frozen=True)
class LaneConfig(ConfigFile):
    """Settings of :func:`detect_lanes` (serialisable to YAML/JSON); paper values where it gives them.

    Attributes
    ----------
    voxel_size_m : voxel side of the max-intensity downsampling (paper: 0.1 m).
    outlier_radius_m, outlier_min_neighbors : radius outlier removal (0 neighbours turns it off).
    plane_distance_m : RANSAC inlier band of the road plane.
    plane_iterations : RANSAC hypotheses at most (fewer once the confidence of 0.999 is reached).
    max_tilt_deg : steepest road plane accepted.
    road_tile_m : side of the tiles with a plane each (0: one plane for the whole cloud).
    surface_cell_m, surface_link_m, max_step_m, max_height_m : the continuous surface
        (:func:`.surface.continuous_surface`): cells, how far apart linked cells may be, the
        largest step between them, the largest height of a voxel above its cell's surface.
    intensity_threshold : ``"relative"`` (median + ``relative_k`` robust spreads of the road
        surface's intensity), an absolute value on normalised intensity (paper: 0.5), or ``"otsu"``.
    relative_k : robust spreads above the asphalt's median of the relative threshold.
    intensity_scale : full scale that maps raw intensity to 0-1, or ``"auto"`` (module notes).
    direction : ``"hough"`` or ``"pca"`` start of the heading search.
    max_curvature_per_m : sharpest bend searched (1 / smallest radius in metres).
    cluster_eps_m, cluster_min_points : DBSCAN on the straightened lateral offsets; the
        ``min_samples`` used is at least what a ``2 eps`` window would hold were the candidates
        spread evenly over their offsets (dense scans brighten the asphalt between the lines:
        the max of many points per voxel).
    min_lane_length_m : lanes whose points span less along the road are dropped.
    min_lane_coverage : a lane's points must fall in at least this fraction of the 1 m steps
        along it (a dashed line of 3 m dashes and 10 m gaps covers about 0.3; a row of pole feet 0.05).
    max_marking_width_m : widest stripe (twice the 90th percentile of its lateral residuals).
    min_lane_contrast : a lane's strip (``cluster_eps_m`` either side of its curve) must hold
        candidates in at least this many times the proportion of its side strips (0.25-1 m
        either side: bright asphalt specks make loose clusters, paint is much denser).
    quadratic_min_gain : a quadratic replaces the line when it lowers the RMS residual by this fraction.
    dash_gap_m : gaps longer than this along a lane make it dashed (two at least).
    seed : random seed of RANSAC and of the direction search's subsample.
    """

    voxel_size_m: float = 0.1
    outlier_radius_m: float = 0.3
    outlier_min_neighbors: int = 3
    plane_distance_m: float = 0.1
    plane_iterations: int = 1000
    max_tilt_deg: float = 15.0
    road_tile_m: float = 10.0
    surface_cell_m: float = 1.0
    surface_link_m: float = 3.0
    max_step_m: float = 0.05
    max_height_m: float = 0.06
    intensity_threshold: float | str = "relative"
    relative_k: float = 3.0
    intensity_scale: float | str = "auto"
    direction: str = "hough"
    max_curvature_per_m: float = 0.02
    cluster_eps_m: float = 0.2
    cluster_min_points: int = 10
    min_lane_length_m: float = 4.0
    min_lane_coverage: float = 0.15
    max_marking_width_m: float = 0.4
    min_lane_contrast: float = 8.0
    quadratic_min_gain: float = 0.2
    dash_gap_m: float = 1.5
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("voxel_size_m", "outlier_radius_m", "plane_distance_m", "max_curvature_per_m", "cluster_eps_m",
                     "dash_gap_m", "surface_cell_m", "surface_link_m", "max_step_m", "max_height_m", "relative_k",
                     "max_marking_width_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not np.isfinite(v) or v <= 0:
                raise ValidationError(f"{name}: expected a finite value > 0, got {v!r}")
        for name in ("road_tile_m", "min_lane_length_m", "min_lane_coverage", "min_lane_contrast"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not np.isfinite(v) or v < 0:
                raise ValidationError(f"{name}: expected a finite value >= 0, got {v!r}")
        for name, low in (("outlier_min_neighbors", 0), ("plane_iterations", 1), ("cluster_min_points", 1),
                          ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValidationError(f"{name}: expected an integer >= {low}, got {v!r}")
        if not 0 < self.max_tilt_deg < 90:
            raise ValidationError(f"max_tilt_deg: expected a value in (0, 90), got {self.max_tilt_deg!r}")
        if not 0 <= self.quadratic_min_gain < 1:
            raise ValidationError(f"quadratic_min_gain: expected a value in [0, 1), got {self.quadratic_min_gain!r}")
        t = self.intensity_threshold
        if not (t in ("relative", "otsu") or (isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t < 1)):
            raise ValidationError(f"intensity_threshold: expected a value in [0, 1), 'relative' or 'otsu', got {t!r}")
        sc = self.intensity_scale
        if not (sc == "auto" or (isinstance(sc, (int, float)) and not isinstance(sc, bool) and np.isfinite(sc) and sc > 0)):
            raise ValidationError(f"intensity_scale: expected a value > 0 or 'auto', got {sc!r}")
        if self.direction not in ("hough", "pca"):
            raise ValidationError(f"direction: expected 'hough' or 'pca', got {self.direction!r}")


@dataclass(eq=False)
class Lane:
    """One painted marking line (solid, or dashed with its dashes joined).

    Attributes
    ----------
    id : 0.. by increasing lateral offset (right to left of the road heading), the lanes of
        the first heading first.
    fit : the curve in its road frame (:class:`.fit.LaneFit`).
    points : voxels assigned to it.
    polyline_local : (K, 3) float64 the curve sampled every metre, local frame.
    heading_rad, center_local : its road frame (the result's, unless found at another heading).
    """

    id: int
    fit: LaneFit
    points: int
    polyline_local: np.ndarray
    heading_rad: float = 0.0
    center_local: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def model(self) -> str:
        return self.fit.model

    @property
    def dashed(self) -> bool:
        return self.fit.dashed

    @property
    def length_m(self) -> float:
        return self.fit.length_m()


@dataclass(eq=False)
class LaneResult:
    """What :func:`detect_lanes` found.

    Attributes
    ----------
    lanes : the lanes, by id.
    frame : input coordinates <-> local frame.
    heading_rad, center_local : the road frame (``fit.road_coordinates``), local xy.
    voxels : (V, 3) float64 voxel centroids, local frame; ``voxel_intensity`` (V,) normalised.
    kept : (V,) bool, voxels that survived the outlier removal.
    road : (V,) bool, kept voxels on the road surface.
    voxel_lane : (V,) int32 lane of each voxel, -1 off lane.
    point_lane : (N,) int32 lane of each input point (a lane voxel's points above the threshold), -1 off lane.
    threshold : normalised intensity threshold of the scan (``relative``: the median of the road
        voxels' local thresholds); ``intensity_scale`` the full scale used.
    message : why no lane was found ("" when some were).
    timings : seconds per stage.
    scale_source : ``"auto"`` (detected) or ``"given"``.
    threshold_mode : ``"relative"``, ``"absolute"`` or ``"otsu"``.
    asphalt : median of the road surface's normalised intensity and its robust spread (about the
        local level for ``relative``).
    rejected : the clusters that are not markings: offset, extent, points and the reason.
    off_surface : bright voxels (above the threshold) of the road tiles that are off the
        continuous surface or above it, by reason.
    voxel_threshold : (V,) the threshold of each voxel (the local one of ``relative``; ``threshold``,
        the median of the road's, elsewhere).
    """

    lanes: list[Lane]
    frame: LocalFrame
    heading_rad: float
    center_local: np.ndarray
    voxels: np.ndarray
    voxel_intensity: np.ndarray
    kept: np.ndarray
    road: np.ndarray
    voxel_lane: np.ndarray
    point_lane: np.ndarray
    threshold: float
    intensity_scale: float
    input_points: int
    message: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    scale_source: str = "auto"
    threshold_mode: str = "relative"
    asphalt: tuple[float, float] = (0.0, 0.0)
    rejected: list[dict] = field(default_factory=list)
    off_surface: dict[str, int] = field(default_factory=dict)
    voxel_threshold: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> str:
        """``"8 lanes, 83,912 of 430,000 points kept, intensity 0-1 (auto), threshold 0.61 (relative)"``
        (kept: voxels after outlier removal)."""
        n = len(self.lanes)
        return (f"{n} lane{'s' if n != 1 else ''}, {int(self.kept.sum()):,} of {self.input_points:,} points kept, "
                f"intensity 0-{self.intensity_scale:g} ({self.scale_source}), "
                f"threshold {self.threshold:.3g} ({self.threshold_mode})")


def _intensity(cloud: PointCloud) -> np.ndarray:
    for name in ("intensity", "reflectance"):
        if name in cloud.fields:
            values = np.asarray(cloud.fields[name], np.float64)
            values = values if values.ndim == 1 else values.reshape(len(cloud), -1)[:, 0]
            if not np.isfinite(values).all():
                raise ValidationError(f"cloud: field {name!r} holds NaN or infinite values")
            return values
    raise ValidationError(f"cloud: lane detection needs an 'intensity' field, the cloud has {sorted(cloud.fields)}")


def _empty_result(cloud: PointCloud, config: LaneConfig, message: str) -> LaneResult:
    """The valid result of a cloud with nothing to work on: no lanes, and why."""
    frame = local_frame(cloud)
    scale = 1.0 if config.intensity_scale == "auto" else float(config.intensity_scale)
    threshold = float(config.intensity_threshold) if isinstance(config.intensity_threshold, (int, float)) else 1.0
    n = len(cloud)
    return LaneResult([], frame, 0.0, np.zeros(2), np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool),
                      np.zeros(0, np.int32), np.full(n, -1, np.int32), threshold, scale, n, message,
                      scale_source="auto" if config.intensity_scale == "auto" else "given",
                      threshold_mode=_mode(config))


def _mode(config: LaneConfig) -> str:
    t = config.intensity_threshold
    return t if isinstance(t, str) else "absolute"


def _road(centroids: np.ndarray, kept: np.ndarray, vi: np.ndarray, config: LaneConfig):
    """Road voxels (V,) bool on the continuous surface, and the tile inliers left off it."""
    kept_idx = np.flatnonzero(kept)
    tiles, planes, plane_of, accepted = road_tiles(centroids[kept_idx], distance_m=config.plane_distance_m,
                                                   iterations=config.plane_iterations,
                                                   max_tilt_deg=config.max_tilt_deg, tile_m=config.road_tile_m,
                                                   seed=config.seed)
    tile_idx = kept_idx[tiles]
    on, height = continuous_surface(centroids[tile_idx], planes, plane_of[tiles], cell_m=config.surface_cell_m,
                                    link_m=config.surface_link_m, max_step_m=config.max_step_m,
                                    max_height_m=config.max_height_m)
    road = np.zeros(len(centroids), bool)
    road[tile_idx[on]] = True
    above = np.zeros(len(centroids), bool)
    above[tile_idx[~on & (np.abs(height) > config.max_height_m)]] = True
    apart = np.zeros(len(centroids), bool)
    apart[tile_idx[~on]] = True
    return road, above, apart & ~above


def _threshold(xy: np.ndarray, values: np.ndarray, config: LaneConfig) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Per road voxel threshold (R,), the scan's threshold (their median) and the asphalt's
    (median, spread). ``relative``: the local asphalt level (:func:`.surface.local_level`) plus
    ``relative_k`` robust spreads of the voxels about it; otherwise one value for all."""
    asphalt = asphalt_statistics(values)
    t = config.intensity_threshold
    if t == "relative":
        level = local_level(xy, values, cell_m=config.surface_cell_m, radius_m=config.surface_link_m)
        centre, spread = asphalt_statistics(values - level)
        limit = np.minimum(level + centre + config.relative_k * spread, 1.0)
        return limit, float(np.median(limit)) if len(limit) else 1.0, (asphalt[0], spread)
    value = otsu_threshold(values) if t == "otsu" else float(t)
    return np.full(len(values), value), value, asphalt


def _no_candidates(values: np.ndarray, threshold: float, asphalt: tuple[float, float], config: LaneConfig,
                   scale: float) -> str:
    top = float(values.max())
    if config.intensity_threshold == "relative":
        return (f"no usable intensity contrast: the road surface reads {asphalt[0]:.3g} +- {asphalt[1]:.3g} of "
                f"0-{scale:g} and nothing on it reaches the relative threshold {threshold:.3g} (brightest: {top:.3g})")
    return (f"no road point above the intensity threshold {threshold:.3g} (brightest: {top:.3g})"
            f"{_meaningless(threshold, asphalt, config, scale)}")


def _meaningless(threshold: float, asphalt: tuple[float, float], config: LaneConfig, scale: float) -> str:
    """A hint when an absolute threshold sits far above the scan's asphalt (another sensor's scale)."""
    if isinstance(config.intensity_threshold, str) or asphalt[0] + 2 * config.relative_k * asphalt[1] >= threshold:
        return ""
    return (f"; the asphalt reads {asphalt[0]:.3g} +- {asphalt[1]:.3g} of 0-{scale:g}, so {threshold:g} has no "
            "meaning on this sensor: try --intensity-threshold relative")


def _pass(centroids: np.ndarray, cand: np.ndarray, road: RoadVoxels, road_xy: np.ndarray, config: LaneConfig,
          start_rad: float | None):
    """One heading's clusters of the candidates: (fits, reasons, heading, center, s) with each
    fit's members indexing ``cand``."""
    xy = centroids[cand, :2]
    rng = np.random.default_rng(config.seed)
    heading, bend, center = road_direction(xy, method=config.direction, bin_m=config.voxel_size_m,
                                           max_curvature_per_m=config.max_curvature_per_m, rng=rng,
                                           start_rad=start_rad)
    s, tt = road_coordinates(xy, heading, center)
    straight = tt - bend * s * s
    span = float(np.ptp(straight)) if len(straight) else 0.0
    even = int(np.ceil(len(straight) * 2 * config.cluster_eps_m / span)) if span > 0 else 0
    labels = cluster_offsets(straight, eps_m=config.cluster_eps_m, min_points=max(config.cluster_min_points, even))
    fits = []
    for k in range(int(labels.max()) + 1 if len(labels) else 0):
        members = np.flatnonzero(labels == k)
        fits.append((members, fit_lane(s[members], tt[members], centroids[cand[members], 2],
                                       quadratic_min_gain=config.quadratic_min_gain, dash_gap_m=config.dash_gap_m)))
    rs, rt = road_coordinates(road_xy, heading, center)
    rule = MarkingRule(config.min_lane_length_m, config.min_lane_coverage, config.max_marking_width_m,
                       config.min_lane_contrast, config.cluster_eps_m)
    reasons = judge_lanes(fits, s, RoadVoxels(rs, rt, road.value, road.limit), rule)
    return fits, reasons, heading, center


def _lanes(centroids: np.ndarray, cand: np.ndarray, road_idx: np.ndarray, vi: np.ndarray, limit: np.ndarray,
           config: LaneConfig):
    """Lanes of the candidates (indices into the voxels): (lanes, voxel_lane, rejected, heading, center).

    Up to :data:`HEADINGS` passes, one per heading of :func:`.fit.heading_peaks` (the first the
    ``direction`` method's), each on the candidates the lanes found before it left, while they
    are :data:`LEFT_FOR_ANOTHER_HEADING` of all at least."""
    voxel_lane = np.full(len(centroids), -1, np.int32)
    road = RoadVoxels(np.zeros(0), np.zeros(0), vi[road_idx], limit[road_idx])
    road_xy = centroids[road_idx, :2]
    lanes: list[Lane] = []
    rejected: list[tuple[np.ndarray, dict]] = []
    first: tuple[float, np.ndarray] | None = None
    left = cand
    peaks = np.zeros(0)
    for k in range(HEADINGS):
        if len(left) < max(config.cluster_min_points, LEFT_FOR_ANOTHER_HEADING * len(cand) * (k > 0)):
            break
        start = None
        if k > 0:  # the sweep's peaks, only once a second heading is needed
            peaks = peaks if k > 1 else heading_peaks(centroids[cand, :2], bin_m=config.voxel_size_m,
                                                      count=HEADINGS, rng=np.random.default_rng(config.seed))
            if k >= len(peaks):
                break
            start = float(peaks[k])
        fits, reasons, heading, center = _pass(centroids, left, road, road_xy, config, start)
        first = first or (heading, center)
        for (members, fit), reason in zip(fits, reasons):
            if reason:
                rejected.append((left[members], {
                    "offset_m": round(float(fit.lateral(np.array([np.mean(fit.s_range)]))[0]), 3),
                    "heading_deg": round(float(np.rad2deg(heading)), 2),
                    "s_range_m": [round(float(v), 2) for v in fit.s_range], "points": int(len(members)),
                    "reason": reason}))
                continue
            lane_id = len(lanes)
            voxel_lane[left[members[fit.inliers]]] = lane_id
            n_samples = max(2, int(np.ceil(fit.s_range[1] - fit.s_range[0])) + 1)
            ss = np.linspace(fit.s_range[0], fit.s_range[1], n_samples)
            poly = np.column_stack([from_road(ss, fit.lateral(ss), heading, center), fit.height(ss)])
            lanes.append(Lane(lane_id, fit, int(fit.inliers.sum()), poly, float(heading), np.asarray(center)))
        left = left[voxel_lane[left] < 0]
    # a cluster of one heading that is (mostly) a lane of another is not a rejected line
    kept = [info for voxels, info in rejected if (voxel_lane[voxels] >= 0).mean() < 0.5]
    heading, center = first if first is not None else (0.0, np.zeros(2))
    return lanes, voxel_lane, kept, heading, center


def detect_lanes(cloud: PointCloud, *, config: LaneConfig = LaneConfig(), progress: bool = False) -> LaneResult:
    """Lane markings of a road cloud from its lidar intensity (module notes for the steps).

    Parameters
    ----------
    cloud : PointCloud with an ``intensity`` field; geographic CRS (lon, lat, height) or metric.
    config : LaneConfig.
    progress : show a progress bar over the stages (tqdm).

    Returns
    -------
    LaneResult (no lanes, with ``message`` saying why, when nothing passes; an empty cloud gives
    an empty result too).

    Raises
    ------
    ValidationError
        Not a PointCloud, no intensity field, NaN intensities.

    Examples
    --------
    >>> from crossdomain.synthetic.road import RoadConfig, make_road
    >>> road = make_road(RoadConfig(n_markings=3, length_m=30.0, clutter=False))
    >>> result = detect_lanes(road.cloud)
    >>> len(result.lanes), [lane.model for lane in result.lanes]
    (3, ['line', 'line', 'line'])
    """
    from tqdm.auto import tqdm

    if not isinstance(cloud, PointCloud):
        raise ValidationError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
    if not isinstance(config, LaneConfig):
        raise ValidationError(f"config: expected a LaneConfig, got {type(config).__name__}")
    raw = _intensity(cloud)
    if len(cloud) == 0:
        return _empty_result(cloud, config, "the cloud has no points")
    timings: dict[str, float] = {}
    bar = tqdm(total=len(STAGES), desc="lanes", unit="stage", disable=not progress, leave=False)

    def stage(name: str, t0: float) -> float:
        timings[name] = time.perf_counter() - t0
        bar.set_postfix_str(name)
        bar.update(1)
        return time.perf_counter()

    t = time.perf_counter()
    frame = local_frame(cloud)
    local = frame.to_local(cloud.xyz)
    t = stage("frame", t)
    scale = intensity_full_scale(raw) if config.intensity_scale == "auto" else float(config.intensity_scale)
    grid = voxel_max_intensity(local, raw, voxel_size_m=config.voxel_size_m)
    vi = np.clip(grid.max_intensity.astype(np.float64) / scale, 0.0, 1.0)
    t = stage("voxels", t)
    kept = radius_outlier_inliers(grid.centroids, radius_m=config.outlier_radius_m,
                                  min_neighbors=config.outlier_min_neighbors)
    t = stage("outliers", t)
    road, above, apart = _road(grid.centroids, kept, vi, config)
    t = stage("road", t)
    road_idx = np.flatnonzero(road)
    road_limit, threshold, asphalt = _threshold(grid.centroids[road_idx, :2], vi[road_idx], config)
    limit = np.full(len(grid), threshold)
    limit[road_idx] = road_limit
    cand = road_idx[vi[road_idx] > road_limit]
    off_surface = {"above the local surface": int((above & (vi > threshold)).sum()),
                   "off the continuous surface": int((apart & (vi > threshold)).sum())}
    t = stage("threshold", t)

    voxel_lane = np.full(len(grid), -1, np.int32)
    lanes: list[Lane] = []
    rejected: list[dict] = []
    heading, center, message = 0.0, np.zeros(2), ""
    if len(road_idx) == 0:
        message = "no road surface found (no plane passed the planarity check)"
    elif len(cand) == 0:
        message = _no_candidates(vi[road_idx], threshold, asphalt, config, scale)
    else:
        lanes, voxel_lane, rejected, heading, center = _lanes(grid.centroids, cand, road_idx, vi, limit, config)
        if not lanes:
            why = (f"{len(rejected)} candidate line{'s' if len(rejected) != 1 else ''} rejected: lanes.json lists why"
                   if rejected else f"no cluster of {config.cluster_min_points} or more along one offset")
            message = (f"{len(cand):,} road points above the intensity threshold {threshold:.3g}, but they form "
                       f"no lane ({why}){_meaningless(threshold, asphalt, config, scale)}")
    point_lane = voxel_lane[grid.voxel_of_point]
    point_lane[np.clip(raw / scale, 0.0, 1.0) <= limit[grid.voxel_of_point]] = -1
    stage("lanes", t)
    bar.close()
    return LaneResult(lanes, frame, float(heading), np.asarray(center, np.float64), grid.centroids, vi, kept, road,
                      voxel_lane, point_lane.astype(np.int32), threshold, scale, len(cloud), message, timings,
                      "auto" if config.intensity_scale == "auto" else "given", _mode(config), asphalt, rejected,
                      off_surface, limit)
