"""A lidar road with painted lane markings and ground truth, for the lane pipeline.

The road follows a centreline of arc length ``u`` whose heading turns at curvature
``kappa(u) = curvature_per_m + curvature_rate_per_m2 * u`` (0 / 0: straight; constant: a circular
arc; a rate: a clothoid, as road design joins straights and arcs). ``n_markings`` marking lines run
parallel to it, ``lane_width_m`` apart and ``marking_width_m`` wide; the ``dashed`` ones are painted
``dash_m`` on, ``gap_m`` off. The surface has a longitudinal ``slope`` and a one-sided
``cross_fall``, is bounded by curbs (``curb_height_m`` up) and sidewalks, and carries clutter
(cars standing on it, hiding the road below them; poles; vegetation; stray points in the air).

Intensity (0-1): asphalt ~ N(0.22, 0.09), paint ~ N(0.62, 0.13) (``asphalt_intensity``,
``paint_intensity``), both clipped, so about a fifth of the paint reads below the paper's 0.5 and
a few asphalt points above it; ``intensity_scale`` multiplies them (255: integer readings, as an
8-bit sensor gives; nuScenes-like paint at 20-100 of 255 is ``paint_intensity=(0.235, 0.08)``
on ``asphalt_intensity=(0.04, 0.02)``).

What real roads also have, on request: ``verge_m`` of grass verges instead of the curbs and
sidewalks, raised ``verge_height_m`` (uniform, per 5 m stretch) above the road behind a 0.3 m
slope, with intensity N(0.35, 0.15) (as bright as paint in places); a ``guardrail`` at the
verges' outer edge (posts every 2 m and a rail 0.6-0.9 m up, bright metal N(0.6, 0.15));
``parked_cars`` on the verges; and ``rings``: the sampling of a spinning lidar mid-way on the
centreline (that many beams between -25 and +2 degrees of elevation, a blind circle around it,
the returns kept only on the beams' rings). Density falls with the
range r from a scanner standing on the centreline mid-way: a point is kept with probability
``1 / (1 + (r / range_falloff_m)^2)`` (None: uniform).

:func:`road_rows` gives the same cloud as the paper's rows of latitude, longitude, altitude and
intensity (0-100) around a chosen origin.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.synthetic import surfaces


@dataclass(frozen=True)
class RoadConfig:
    """Geometry, paint and sampling of the synthetic road (metres, radians per metre)."""

    n_markings: int = 8
    lane_width_m: float = 3.5
    length_m: float = 60.0
    heading_deg: float = 20.0
    curvature_per_m: float = 0.0
    curvature_rate_per_m2: float = 0.0
    marking_width_m: float = 0.15
    dashed: tuple[int, ...] = ()
    dash_m: float = 3.0
    gap_m: float = 10.0
    slope: float = 0.0
    cross_fall: float = 0.0
    shoulder_m: float = 0.75
    curb_height_m: float = 0.15
    sidewalk_m: float = 2.0
    density_per_m2: float = 150.0
    range_falloff_m: float | None = 40.0
    noise_m: float = 0.01
    clutter: bool = True
    paint: bool = True
    verge_m: float = 0.0
    verge_height_m: tuple[float, float] = (0.1, 0.4)
    guardrail: bool = False
    parked_cars: int = 0
    rings: int = 0
    asphalt_intensity: tuple[float, float] = (0.22, 0.09)
    paint_intensity: tuple[float, float] = (0.62, 0.13)
    intensity_scale: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_markings < 0:
            raise ValidationError(f"n_markings: expected an integer >= 0, got {self.n_markings!r}")
        for name in ("lane_width_m", "length_m", "marking_width_m", "dash_m", "gap_m", "density_per_m2"):
            if not getattr(self, name) > 0:
                raise ValidationError(f"{name}: expected a value > 0, got {getattr(self, name)!r}")
        if self.verge_m < 0 or self.parked_cars < 0 or self.rings < 0:
            raise ValidationError("verge_m, parked_cars, rings: expected values >= 0, got "
                                  f"{self.verge_m!r}, {self.parked_cars!r}, {self.rings!r}")
        if not self.intensity_scale > 0:
            raise ValidationError(f"intensity_scale: expected a value > 0, got {self.intensity_scale!r}")
        bad = [k for k in self.dashed if not 0 <= k < self.n_markings]
        if bad:
            raise ValidationError(f"dashed: marking indices {bad} outside 0..{self.n_markings - 1}")

    @property
    def half_width_m(self) -> float:
        return max(self.n_markings - 1, 0) * self.lane_width_m / 2 + self.shoulder_m


@dataclass(eq=False)
class RoadScene:
    """The cloud and its truth.

    Attributes
    ----------
    cloud : PointCloud, local metric frame (x east, y north, z up), ``intensity`` float32 0-1.
    marking : (N,) int32 marking index of each point, -1 elsewhere (paint only where it reads
        as paint: the point lies on it).
    markings : per marking, (K, 3) float64 its centre line every 0.1 m along the road.
    offsets_m : (n_markings,) lateral offsets of the markings from the centreline.
    config : the RoadConfig.
    """

    cloud: PointCloud
    marking: np.ndarray
    markings: list[np.ndarray]
    offsets_m: np.ndarray
    config: RoadConfig


def _centreline(cfg: RoadConfig, step_m: float = 0.05):
    u = np.arange(0.0, cfg.length_m + step_m, step_m)
    phi = np.deg2rad(cfg.heading_deg) + cfg.curvature_per_m * u + 0.5 * cfg.curvature_rate_per_m2 * u ** 2
    dx, dy = np.cos(phi), np.sin(phi)
    x = np.concatenate([[0.0], np.cumsum((dx[1:] + dx[:-1]) / 2 * step_m)])
    y = np.concatenate([[0.0], np.cumsum((dy[1:] + dy[:-1]) / 2 * step_m)])
    return u, np.column_stack([x, y]), phi


def _place(cfg: RoadConfig, line, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(M, 3) points at arc length u and lateral offset d (left positive), on the road surface."""
    us, xy, phi = line
    px = np.interp(u, us, xy[:, 0])
    py = np.interp(u, us, xy[:, 1])
    ph = np.interp(u, us, phi)
    z = cfg.slope * u + cfg.cross_fall * d
    return np.column_stack([px - d * np.sin(ph), py + d * np.cos(ph), z])


def _verges(cfg: RoadConfig, line, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Grass verges (raised, bright in places), guardrails and parked cars on both sides:
    (points, intensity) parts (module notes)."""
    hw, parts = cfg.half_width_m, []
    stretches = np.arange(0.0, cfg.length_m, 5.0)
    for side in (-1.0, 1.0):
        height = rng.uniform(*cfg.verge_height_m, len(stretches))
        n = int(rng.poisson(cfg.length_m * (cfg.verge_m + 0.3) * cfg.density_per_m2))
        uv, across = rng.uniform(0, cfg.length_m, n), rng.uniform(0, cfg.verge_m + 0.3, n)
        p = _place(cfg, line, uv, side * (hw + across))
        top = height[np.minimum((uv // 5.0).astype(np.int64), len(stretches) - 1)]
        p[:, 2] += top * np.clip(across / 0.3, 0, 1) + rng.normal(0, 0.03, n)  # a slope, then rough grass
        parts.append((p, rng.normal(0.35, 0.15, n)))
        if cfg.guardrail:
            outer = side * (hw + cfg.verge_m + 0.3)
            nr = int(rng.poisson(cfg.length_m * 0.3 * cfg.density_per_m2))
            ur = rng.uniform(0, cfg.length_m, nr)
            rail = _place(cfg, line, ur, np.full(nr, outer))
            rail[:, 2] += top[np.minimum((ur // 5.0).astype(np.int64), len(stretches) - 1)] + rng.uniform(0.6, 0.9, nr)
            posts = [surfaces.cylinder(_place(cfg, line, np.array([up]), np.array([outer]))[0], (0, 0, 0.9), 0.05,
                                       density_per_m2=cfg.density_per_m2, rng=rng)[0]
                     for up in np.arange(1.0, cfg.length_m, 2.0)]
            metal = np.vstack([rail, *posts])
            parts.append((metal, rng.normal(0.6, 0.15, len(metal))))
    for k in range(cfg.parked_cars):
        side = -1.0 if k % 2 else 1.0
        uc = rng.uniform(3, max(cfg.length_m - 3, 3.1))
        base = _place(cfg, line, np.array([uc]), np.array([side * (hw + 0.3 + cfg.verge_m / 2)]))[0]
        car, _ = surfaces.box(base + [0, 0, max(cfg.verge_height_m) + 0.8], (4.4, 1.8, 1.5),
                              density_per_m2=cfg.density_per_m2 / 2, rng=rng, faces="xXyYZ")
        parts.append((car, rng.uniform(0.05, 0.95, len(car))))
    for up in np.arange(7.0, cfg.length_m, 15.0):  # poles on the verges
        for side in (-1.0, 1.0):
            b = _place(cfg, line, np.array([up]), np.array([side * (hw + 0.3 + cfg.verge_m * 0.8)]))[0]
            pole, _ = surfaces.cylinder(b, (0, 0, 5.0), 0.08, density_per_m2=cfg.density_per_m2, rng=rng)
            parts.append((pole, rng.normal(0.5, 0.15, len(pole))))
    return parts


def _on_rings(xyz_from_scanner: np.ndarray, beams: int) -> np.ndarray:
    """(N,) bool: points a spinning lidar of ``beams`` beams (elevations -25..+2 degrees) would
    return: within 0.05 degrees of a beam's elevation, outside the blind 2.5 m around it."""
    r = np.linalg.norm(xyz_from_scanner[:, :2], axis=1)
    elevation = np.rad2deg(np.arctan2(xyz_from_scanner[:, 2], r))
    beam = np.linspace(-25.0, 2.0, beams)
    nearest = np.abs(elevation[:, None] - beam[None, :]).min(axis=1)
    return (nearest <= 0.05) & (r > 2.5)


def make_road(config: RoadConfig | None = None) -> RoadScene:
    """Sample the road of ``config`` (module notes).

    Examples
    --------
    >>> scene = make_road(RoadConfig(n_markings=2, length_m=10.0, clutter=False, seed=1))
    >>> len(scene.markings), sorted(set(scene.marking.tolist()))
    (2, [-1, 0, 1])
    """
    cfg = RoadConfig() if config is None else config
    rng = np.random.default_rng(cfg.seed)
    line = _centreline(cfg)
    hw = cfg.half_width_m
    offsets = (np.arange(cfg.n_markings) - (cfg.n_markings - 1) / 2) * cfg.lane_width_m
    # road surface
    area = cfg.length_m * 2 * hw
    m = int(rng.poisson(area * cfg.density_per_m2))
    u = rng.uniform(0, cfg.length_m, m)
    d = rng.uniform(-hw, hw, m)
    marking = np.full(m, -1, np.int32)
    if cfg.paint:
        for k, off in enumerate(offsets):
            on = np.abs(d - off) <= cfg.marking_width_m / 2
            if k in cfg.dashed:
                on &= np.mod(u, cfg.dash_m + cfg.gap_m) < cfg.dash_m
            marking[on] = k
    pts = [_place(cfg, line, u, d)]
    intensity = [np.where(marking >= 0, rng.normal(*cfg.paint_intensity, m), rng.normal(*cfg.asphalt_intensity, m))]
    labels = [marking]
    keep_road = np.ones(m, bool)
    if cfg.verge_m > 0:
        for part in _verges(cfg, line, rng):
            pts.append(part[0])
            intensity.append(part[1])
            labels.append(np.full(len(part[0]), -1, np.int32))
    # curbs and sidewalks on both sides
    for side in (() if cfg.verge_m > 0 else (-1.0, 1.0)):
        mc = int(rng.poisson(cfg.length_m * cfg.curb_height_m * cfg.density_per_m2))
        uc = rng.uniform(0, cfg.length_m, mc)
        p = _place(cfg, line, uc, np.full(mc, side * hw))
        p[:, 2] += rng.uniform(0, cfg.curb_height_m, mc)
        ms = int(rng.poisson(cfg.length_m * cfg.sidewalk_m * cfg.density_per_m2))
        us_, ds = rng.uniform(0, cfg.length_m, ms), side * (hw + rng.uniform(0, cfg.sidewalk_m, ms))
        q = _place(cfg, line, us_, ds)
        q[:, 2] += cfg.curb_height_m
        pts += [p, q]
        intensity += [rng.normal(0.3, 0.08, mc), rng.normal(0.28, 0.08, ms)]
        labels += [np.full(mc, -1, np.int32), np.full(ms, -1, np.int32)]
    if cfg.clutter:
        n_lanes = max(cfg.n_markings - 1, 1)
        for _ in range(max(2, int(cfg.length_m / 15))):  # cars in the lanes, hiding the road below
            lane = rng.integers(0, n_lanes)
            off = (offsets[lane] + cfg.lane_width_m / 2) if cfg.n_markings > 1 else 0.0
            uc = rng.uniform(3, max(cfg.length_m - 3, 3.1))
            under = (np.abs(u - uc) < 2.2) & (np.abs(d - off) < 0.9)
            keep_road &= ~under
            base = _place(cfg, line, np.array([uc]), np.array([off]))[0]
            car, _ = surfaces.box(base + [0, 0, 0.95], (4.4, 1.8, 1.5), density_per_m2=cfg.density_per_m2 / 2,
                                  rng=rng, faces="xXyYZ")
            pts.append(car)
            intensity.append(rng.uniform(0.05, 0.95, len(car)))  # paint, glass, plates: anything
            labels.append(np.full(len(car), -1, np.int32))
        for up in np.arange(5.0, cfg.length_m, 20.0):  # poles and trees beyond the sidewalks
            for side in (-1.0, 1.0):
                b = _place(cfg, line, np.array([up]), np.array([side * (hw + cfg.sidewalk_m + 0.5)]))[0]
                pole, _ = surfaces.cylinder(b, (0, 0, 6.0), 0.1, density_per_m2=cfg.density_per_m2, rng=rng)
                tree, _ = surfaces.blob(b + [0, side * 2.0, 4.0], 2.0, count=int(cfg.density_per_m2 * 8), rng=rng)
                pts += [pole, tree]
                intensity += [rng.normal(0.4, 0.1, len(pole)), rng.normal(0.15, 0.06, len(tree))]
                labels += [np.full(len(pole), -1, np.int32), np.full(len(tree), -1, np.int32)]
        ns = max(10, m // 2000)  # stray returns in the air
        lo, hi = pts[0].min(axis=0), pts[0].max(axis=0)
        pts.append(rng.uniform(lo - [0, 0, -1], hi + [0, 0, 15], (ns, 3)))
        intensity.append(rng.uniform(0, 1, ns))
        labels.append(np.full(ns, -1, np.int32))
    pts[0], intensity[0], labels[0] = pts[0][keep_road], intensity[0][keep_road], labels[0][keep_road]
    xyz = np.concatenate(pts)
    xyz[:, 2] += rng.normal(0, cfg.noise_m, len(xyz))
    inten = np.clip(np.concatenate(intensity), 0, 1) * cfg.intensity_scale
    inten = (np.round(inten) if cfg.intensity_scale > 1 else inten).astype(np.float32)
    lab = np.concatenate(labels)
    scanner = _place(cfg, line, np.array([cfg.length_m / 2]), np.zeros(1))[0] + [0, 0, 1.8]
    if cfg.range_falloff_m is not None:
        r = np.linalg.norm(xyz - scanner, axis=1)
        keep = rng.random(len(xyz)) < 1.0 / (1.0 + (r / cfg.range_falloff_m) ** 2)
        xyz, inten, lab = xyz[keep], inten[keep], lab[keep]
    if cfg.rings:
        keep = _on_rings(xyz - scanner, cfg.rings)
        xyz, inten, lab = xyz[keep], inten[keep], lab[keep]
    order = rng.permutation(len(xyz))
    ut = np.arange(0.0, cfg.length_m + 1e-9, 0.1)
    markings = [_place(cfg, line, ut, np.full(len(ut), off)) for off in offsets]
    return RoadScene(PointCloud(xyz[order], {"intensity": inten[order]}), lab[order], markings, offsets, cfg)


def road_rows(scene: RoadScene, *, lat_deg: float = 50.7, lon_deg: float = 7.1, height_m: float = 60.0) -> np.ndarray:
    """(N, 4) float64 rows ``latitude, longitude, altitude, intensity (0-100)`` of the scene, its local
    frame taken as east-north-up at the given position (pyproj, WGS 84).

    Examples
    --------
    >>> rows = road_rows(make_road(RoadConfig(n_markings=2, length_m=5.0, clutter=False)))
    >>> rows.shape[1], bool(abs(rows[:, 0].mean() - 50.7) < 1e-3), float(rows[:, 3].max()) <= 100
    (4, True, True)
    """
    from crossdomain.io.local_frame import LocalFrame

    frame = LocalFrame(np.array([lon_deg, lat_deg, height_m]), geographic=True, crs="EPSG:4326")
    lonlath = frame.from_local(scene.cloud.xyz)
    return np.column_stack([lonlath[:, 1], lonlath[:, 0], lonlath[:, 2],
                            scene.cloud.fields["intensity"].astype(np.float64) * 100.0])


def write_road_rows(scene: RoadScene, path: str | os.PathLike, **origin: float) -> Path:
    """Write :func:`road_rows` as CSV with a ``lat,lon,alt,intensity`` header (atomically)."""
    from crossdomain.io.atomic import write_atomic

    rows = road_rows(scene, **origin)

    def write(tmp: Path) -> None:
        np.savetxt(tmp, rows, fmt=["%.10f", "%.10f", "%.4f", "%.3f"], delimiter=",", header="lat,lon,alt,intensity",
                   comments="")

    return write_atomic(Path(path), write)
