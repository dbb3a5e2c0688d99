"""``detect_lanes``: the lane paper's pipeline on one cloud, and its configuration.

Steps (the paper's, with what it leaves open filled in):

1. **Local frame**: geographic input to east-north-up around the mean position, metric input
   shifted by its mean (:mod:`.frame`).
2. **Voxels** of ``voxel_size_m`` (0.1 m), one point per voxel carrying its maximum intensity.
3. **Radius outlier removal**: a voxel needs ``outlier_min_neighbors`` others within
   ``outlier_radius_m``.
4. **Road surface**: RANSAC planes per ``road_tile_m`` tile with a planarity check
   (:func:`.stages.road_surface`); ``road_tile_m = 0`` fits the paper's single plane.
5. **Intensity threshold** on normalised intensity: raw values divided by the scan's nominal full
   scale (1, 100, 255 or 65535, the smallest holding its 99.9th percentile), so the paper's 0-100
   readings become its 0-1 ones and 0.5 keeps its meaning; ``"otsu"`` picks the threshold from the
   road's intensities instead. Candidates are road voxels *above* the threshold.
6. **Direction, lanes, curves** (:mod:`.fit`): heading and bend by an offset-histogram Hough (or
   PCA) search, DBSCAN on the straightened lateral offsets, a line or quadratic per lane.
   Clusters shorter than ``min_lane_length_m`` are dropped.

The paper's own numbers: 430k points to 84k after steps 2-3, 8 lanes, threshold 0.5.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.pipelines.lanes.fit import (LaneFit, cluster_offsets, fit_lane, from_road, road_coordinates,
                                             road_direction)
from crossdomain.io.local_frame import LocalFrame, local_frame
from crossdomain.pipelines.lanes.stages import (intensity_full_scale, otsu_threshold, radius_outlier_inliers,
                                                road_surface, voxel_max_intensity)
from crossdomain.io.config import ConfigFile

STAGES = ("frame", "voxels", "outliers", "road", "threshold", "lanes")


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
    intensity_threshold : on normalised intensity (paper: 0.5), or ``"otsu"``.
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
    min_lane_contrast : a lane's strip (``cluster_eps_m`` either side of its curve) must hold
        candidates in at least this many times the proportion of the road outside all strips
        (bright asphalt and sidewalk specks make loose clusters; paint is ~100x denser).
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
    intensity_threshold: float | str = 0.5
    intensity_scale: float | str = "auto"
    direction: str = "hough"
    max_curvature_per_m: float = 0.02
    cluster_eps_m: float = 0.2
    cluster_min_points: int = 10
    min_lane_length_m: float = 4.0
    min_lane_coverage: float = 0.15
    min_lane_contrast: float = 20.0
    quadratic_min_gain: float = 0.2
    dash_gap_m: float = 1.5
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("voxel_size_m", "outlier_radius_m", "plane_distance_m", "max_curvature_per_m", "cluster_eps_m",
                     "dash_gap_m"):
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
        if not (t == "otsu" or (isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t < 1)):
            raise ValidationError(f"intensity_threshold: expected a value in [0, 1) or 'otsu', got {t!r}")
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
    id : 0.. by increasing lateral offset (right to left of the road heading).
    fit : the curve in the road frame (:class:`.fit.LaneFit`).
    points : voxels assigned to it.
    polyline_local : (K, 3) float64 the curve sampled every metre, local frame.
    """

    id: int
    fit: LaneFit
    points: int
    polyline_local: np.ndarray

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
    threshold : normalised intensity threshold used; ``intensity_scale`` the full scale used.
    message : why no lane was found ("" when some were).
    timings : seconds per stage.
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

    def summary(self) -> str:
        """``"8 lanes, 83,912 of 430,000 points kept"`` (kept: voxels after outlier removal)."""
        n = len(self.lanes)
        return f"{n} lane{'s' if n != 1 else ''}, {int(self.kept.sum()):,} of {self.input_points:,} points kept"


def _intensity(cloud: PointCloud) -> np.ndarray:
    for name in ("intensity", "reflectance"):
        if name in cloud.fields:
            values = np.asarray(cloud.fields[name], np.float64).reshape(len(cloud), -1)[:, 0]
            if not np.isfinite(values).all():
                raise ValidationError(f"cloud: field {name!r} holds NaN or infinite values")
            return values
    raise ValidationError(f"cloud: lane detection needs an 'intensity' field, the cloud has {sorted(cloud.fields)}")


def _contrasted(fits: list, cand_s: np.ndarray, road_xy: np.ndarray, road_bright: np.ndarray, heading: float,
                center: np.ndarray, config: LaneConfig) -> list:
    """The fits whose strip (``cluster_eps_m`` either side, over the 1 m steps where the lane has
    points: a dashed line's dashes) is ``min_lane_contrast`` times brighter than the road outside
    all strips."""
    if not fits or config.min_lane_contrast == 0:
        return fits
    s, t = road_coordinates(road_xy, heading, center)
    strips = np.zeros((len(fits), len(s)), bool)
    for j, (members, fit) in enumerate(fits):
        s0 = fit.s_range[0]
        painted = np.unique(np.floor(cand_s[members][fit.inliers] - s0).astype(np.int64))
        step = np.floor(s - s0).astype(np.int64)
        strips[j] = ((s >= s0) & (s <= fit.s_range[1]) & np.isin(step, painted)
                     & (np.abs(t - fit.lateral(s)) <= config.cluster_eps_m))
    outside = ~strips.any(axis=0)
    background = road_bright[outside].mean() if outside.any() else 0.0
    keep = []
    for j, item in enumerate(fits):
        inside = road_bright[strips[j]].mean() if strips[j].any() else 0.0
        if inside >= config.min_lane_contrast * background:
            keep.append(item)
    return keep


def detect_lanes(cloud: PointCloud, *, config: LaneConfig = LaneConfig(), progress: bool = False) -> LaneResult:
    """Lane markings of a road cloud from its lidar intensity (module notes for the steps).

    Parameters
    ----------
    cloud : PointCloud with an ``intensity`` field; geographic CRS (lon, lat, height) or metric.
    config : LaneConfig.
    progress : show a progress bar over the stages (tqdm).

    Returns
    -------
    LaneResult (no lanes, with ``message`` saying why, when nothing passes).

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
    kept_idx = np.flatnonzero(kept)
    road_kept, _ = road_surface(grid.centroids[kept_idx], distance_m=config.plane_distance_m,
                                iterations=config.plane_iterations, max_tilt_deg=config.max_tilt_deg,
                                tile_m=config.road_tile_m, seed=config.seed)
    road = np.zeros(len(grid), bool)
    road[kept_idx[road_kept]] = True
    t = stage("road", t)
    road_idx = np.flatnonzero(road)
    threshold = otsu_threshold(vi[road_idx]) if config.intensity_threshold == "otsu" else float(config.intensity_threshold)
    cand = road_idx[vi[road_idx] > threshold]
    t = stage("threshold", t)

    voxel_lane = np.full(len(grid), -1, np.int32)
    lanes: list[Lane] = []
    heading, center, message = 0.0, np.zeros(2), ""
    if len(road_idx) == 0:
        message = "no road surface found (no plane passed the planarity check)"
    elif len(cand) == 0:
        top = float(vi[road_idx].max())
        message = f"no road point above the intensity threshold {threshold:.3g} (brightest: {top:.3g})"
    else:
        xy = grid.centroids[cand, :2]
        rng = np.random.default_rng(config.seed)
        heading, bend, center = road_direction(xy, method=config.direction, bin_m=config.voxel_size_m,
                                               max_curvature_per_m=config.max_curvature_per_m, rng=rng)
        s, tt = road_coordinates(xy, heading, center)
        straight = tt - bend * s * s
        span = float(np.ptp(straight)) if len(straight) else 0.0
        even = int(np.ceil(len(straight) * 2 * config.cluster_eps_m / span)) if span > 0 else 0
        labels = cluster_offsets(straight, eps_m=config.cluster_eps_m, min_points=max(config.cluster_min_points, even))
        fits = []
        for k in range(int(labels.max()) + 1 if len(labels) else 0):
            members = np.flatnonzero(labels == k)
            fit = fit_lane(s[members], tt[members], grid.centroids[cand[members], 2],
                           quadratic_min_gain=config.quadratic_min_gain, dash_gap_m=config.dash_gap_m)
            if fit.s_range[1] - fit.s_range[0] >= config.min_lane_length_m and fit.coverage >= config.min_lane_coverage:
                fits.append((members, fit))
        fits = _contrasted(fits, s, grid.centroids[road_idx, :2], vi[road_idx] > threshold, heading, center, config)
        for members, fit in fits:
            lane_id = len(lanes)
            voxel_lane[cand[members[fit.inliers]]] = lane_id
            n_samples = max(2, int(np.ceil(fit.s_range[1] - fit.s_range[0])) + 1)
            ss = np.linspace(fit.s_range[0], fit.s_range[1], n_samples)
            poly = np.column_stack([from_road(ss, fit.lateral(ss), heading, center), fit.height(ss)])
            lanes.append(Lane(lane_id, fit, int(fit.inliers.sum()), poly))
        if not lanes:
            message = (f"{len(cand):,} road points above the intensity threshold {threshold:.3g}, but they form "
                       f"no lane ({config.min_lane_length_m:g} m or longer, {config.min_lane_coverage:g} covered, "
                       f"{config.min_lane_contrast:g}x the "
                       "road's proportion of bright points)")
    point_norm = np.clip(raw / scale, 0.0, 1.0)
    point_lane = voxel_lane[grid.voxel_of_point]
    point_lane[point_norm <= threshold] = -1
    stage("lanes", t)
    bar.close()
    return LaneResult(lanes, frame, float(heading), np.asarray(center, np.float64), grid.centroids, vi, kept, road,
                      voxel_lane, point_lane.astype(np.int32), threshold, scale, len(cloud), message, timings)
