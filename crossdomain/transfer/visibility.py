"""Per-view label lookup: which points a photo really sees, and the label at their pixel.

Three sources of visibility (``visibility=``):

``"zbuffer"``
    The depth test against a z-buffer of the cloud. With ``radius_px`` None (the default) the
    z-buffer has one pixel per point and the *coverage rule* of
    :mod:`crossdomain.geometry.coverage` decides where a nearer surface covers a pixel: holes
    that a nearer surface encloses are closed (random samples, scan lines), a silhouette margin
    of a share of the measured sample gap is added per tile and direction, and nothing is
    splatted over what lies beside a surface. The z-buffer covers a guard band of
    ``max_gap_px`` (32) pixels beyond the image on every side, so that a surface that leaves
    the image still encloses the holes at the border. A point at pixel ``p`` with depth ``d``
    is visible when ``d <= closed(p) + tol(d)`` and it passes the margin test below,
    ``tol(d) = abs_tol_m + rel_tol * d``. With a fixed ``radius_px`` the z-buffer is splatted
    with that radius instead (the user's override) and only the depth test applies.
``"tracks"``
    The cloud's own observations (SfM tracks, the ``.vis`` file of an MVS fusion): a point is
    visible in exactly the views whose images observed it. Exact where it applies, but only
    as complete as the matching was: a point seen but not matched in a photo gets no vote.
``"both"``
    The union: the observations, and the z-buffer for every other point.

The margin test
---------------
The silhouette margin carries one depth over several pixels, so on a surface seen at a grazing
angle the nearest depth within ``r`` pixels of a point is nearer than the point itself although
nothing hides it: by up to ``r * (z / f) * tan(theta)``, with ``theta`` the angle between the
viewing ray and the surface normal. The test has to tell the point's own surface from a nearer
one:

With normals
    Three tests, with ``X``, ``n`` the point and its normal turned towards the camera centre
    ``C`` (``n . (C - X) >= 0``), ``X_q``, ``n_q`` those of a point ``q`` of the one-pixel
    z-buffer, ``tan(theta)`` the point's incidence (capped at :data:`MAX_SLOPE`) and
    ``pixel(d) = d / f``:

    *Own-pixel slope allowance.* Where the point's pixel is not enclosed, the point passes the
    depth test also with ``d <= depth0(p) + tol(d) + pixel(d) * tan(theta)``: a surface seen at
    a grazing angle puts several of its points, up to that much apart in depth, in one pixel.
    Whether the pixel's winner is on the point's own surface is then decided by the two tests
    below, which look at the winner as at any point of the window.

    *Tangent-plane test* (within the margin, ``rho_rows`` rows, ``rho_cols`` columns): a point
    ``q`` nearer than ``d - tol(d)`` hides the point when it lies in front of the point's
    tangent plane by more than ``tol(d)``, ``n . (X_q - X) > tol(d)``. The point's own surface,
    however grazing, lies on the plane and hides nothing; a nearer surface (the column in front
    of the ground) lies in front of it, even where a nearer sample of the point's own surface
    (the ground in front of the column's foot) is the margin's nearest.

    *Crease test* (within ``max(rho, CREASE_PX)`` pixels, :data:`CREASE_PX` = 2): where a nearer
    surface meets the point's own surface (a column standing on the ground, the deck on a
    column's top, an abutment on the ground), its samples next to the crease lie within
    ``tol(d)`` of the point's tangent plane and the tangent-plane test lets the points just
    behind the crease through. ``q`` also hides the point when, at pixel offset ``k``:
    ``n . (X_q - X) >= -tol(d)`` (not behind the point's plane), ``d - d_q <= tol(d) +
    (k + 1) pixel(d) tan(theta)`` (no farther behind ``q`` than the point's own surface reaches
    from ``q``'s pixel: a crease, not a distant surface beside a silhouette),
    ``|n . n_q| < cos(CREASE_DEG)`` (:data:`CREASE_DEG` = 60: two surfaces, not one curved or
    noisy one) and the point lies behind ``q``'s tangent plane by more than ``tol(d)``,
    ``n_q . (X_q - X) > tol(d)`` (``n_q`` turned towards the camera).

    Cost: a window scan only for the points that pass the depth test and have a depth below
    ``d - tol(d)`` within the margin or the crease window (one separable min filter of the
    depth image per view says which).
Without normals
    ``d <= dilated(p) + tol(d) + r * (z / f) * 10`` (the coverage rule's ``margin_slope``,
    ``r`` the larger margin of the tile): a depth step smaller than a surface tilted 84 degrees
    gives over the margin is taken for one surface. Nearer surfaces closer than that leak, and
    only the points within ``tol(d)`` of their pixel's nearest depth are visible: a surface
    seen at a grazing angle keeps one depth per pixel (30 % of the visible ground of
    :func:`~crossdomain.synthetic.occlusion.wall_on_ground_scene`, 95 % with normals).

Failure modes with normals: a rough surface (grass) whose bumps stand out of the tangent plane
by more than ``tol(d)`` hides its own points behind a bump within the margin; a surface behind
the plane of a perpendicular nearer surface, within 2 px of its samples and within its own
reach of them, is hidden (the ground just beside a column's silhouette near its foot); a
convex object whose normals turn by more than 60 degrees within 2 px (a thin rail seen up
close) can hide its own far side's visible rim; noisy normals (PCA normals of single lidar scan
lines) make both plane tests unreliable: on KITTI 000008, 94.8 % of the points in the 3D boxes
keep their class with ``compute_features`` normals, 96.5 % without normals.
With a fixed radius the slope allowance applies as without the
coverage rule: ``r * (z / f) * tan(theta)`` (``tan(theta)`` capped at :data:`MAX_SLOPE`)
where the point that won the pixel has a normal within :data:`SAME_SURFACE_DEG` of the point's
own, nothing else beyond ``tol``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba
import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3

#: Largest tan(incidence) used by the slope allowance (about 84 degrees).
MAX_SLOPE = 10.0
#: Largest angle between two normals of one surface, for the slope allowance.
SAME_SURFACE_DEG = 25.0
#: Half-width in pixels of the crease test's window (at least; the silhouette margin where larger).
CREASE_PX = 2
#: Smallest angle between the normals of two surfaces that meet at a crease (module docstring).
CREASE_DEG = 60.0
COS_CREASE = float(np.cos(np.deg2rad(CREASE_DEG)))
#: Visibility sources (module docstring).
VISIBILITY_MODES = ("zbuffer", "tracks", "both")


@dataclass(frozen=True)
class ViewVisibility:
    """How one view decided visibility.

    rule : ``"coverage"`` (automatic), ``"radius"`` (fixed ``radius_px``), ``"tracks"``, or
        ``"coverage+tracks"`` / ``"radius+tracks"`` for ``visibility="both"``.
    radius_px : the fixed splat radius, None for the coverage rule.
    margin_px : (rows, cols) median silhouette margin over the tiles that hold samples.
    max_margin_px : (rows, cols) largest silhouette margin.
    max_scale_px : largest enclosed-hole scale of the view (0: none closed).
    in_view : points that project into the image.
    visible : of those, points found visible.
    covered : share of the image's pixels that hold a point (of the one-pixel z-buffer for the
        coverage rule, of the splatted one for a fixed radius, of the visible points for tracks).
    """

    rule: str
    radius_px: int | None
    margin_px: tuple[int, int]
    max_margin_px: tuple[int, int]
    max_scale_px: int
    in_view: int
    visible: int
    covered: float

    @property
    def hidden_share(self) -> float:
        """Share of the in-view points found hidden."""
        return 1.0 - self.visible / self.in_view if self.in_view else 0.0

    def describe(self) -> str:
        """One line: rule and parameters, hidden share, covered share."""
        if self.rule.startswith("coverage"):
            how = (f"{self.rule} (margin {self.margin_px[0]}/{self.margin_px[1]} px rows/cols, up to "
                   f"{self.max_margin_px[0]}/{self.max_margin_px[1]}; holes closed up to {self.max_scale_px} px)")
        elif self.rule.startswith("radius"):
            how = f"{self.rule} {self.radius_px} px"
        else:
            how = self.rule
        return f"{how}: {self.hidden_share:.1%} of {self.in_view:,} points in view hidden, {self.covered:.1%} of the image covered"


@dataclass(frozen=True)
class ViewVotes:
    """The votes of one view, aligned with the points that it sees.

    point_index : (M,) int64 rows of the cloud seen by the view (visible, in the image).
    labels : (M,) int32 label at their pixel (-1 where the segmenter made no decision).
    weights : (M,) float64 vote weights.
    visibility : ViewVisibility, how visibility was decided.
    """

    point_index: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    visibility: ViewVisibility

    @property
    def radius_px(self) -> int | None:
        """The fixed splat radius, None for the coverage rule or tracks."""
        return self.visibility.radius_px


def view_votes(camera, cam_from_world: Rigid3, points_in_world: np.ndarray, label_image: np.ndarray,
               confidence_image: np.ndarray | None = None, *, radius_px: int | None = None,
               visibility: str = "zbuffer", observed: np.ndarray | None = None, max_radius_px: int = 6,
               abs_tol_m: float = 0.02, rel_tol: float = 0.005, normals: np.ndarray | None = None,
               incidence_weighting: bool = False, distance_scale_m: float | None = None) -> ViewVotes:
    """Labels a photo gives to the points it sees.

    Parameters
    ----------
    camera : PinholeCamera (or OrthographicCamera) of the photo.
    cam_from_world : Rigid3 pose of the photo.
    points_in_world : (N, 3) float64.
    label_image : (H, W) int labels of the segmenter, -1 = no decision.
    confidence_image : (H, W) float in [0, 1]; vote weight factor when given.
    radius_px : fixed z-buffer splat radius; None applies the coverage rule (module docstring).
    visibility : ``"zbuffer"``, ``"tracks"`` or ``"both"`` (module docstring).
    observed : (K,) int rows of the points whose observations include this view (tracks,
        ``.vis``); required for ``"tracks"`` and ``"both"``.
    max_radius_px : upper bound of the coverage rule's silhouette margin.
    abs_tol_m, rel_tol : a point is visible when its depth is at most
        ``zbuffer_depth + abs_tol_m + rel_tol * depth`` at its own pixel.
    normals : (N, 3) unit normals: the slope allowance (module docstring) and
        ``incidence_weighting`` use them.
    incidence_weighting : multiply weights by ``|cos|`` of the angle between ray and normal.
    distance_scale_m : when given, multiply weights by ``1 / (1 + (depth / distance_scale_m)^2)``.

    Returns
    -------
    ViewVotes for the visible points inside the image, with the view's :class:`ViewVisibility`.

    Examples
    --------
    A board of 100 points in front of a wall: the wall's points behind it are hidden.

    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5)
    >>> g = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, 10), np.linspace(-0.2, 0.2, 10)), -1).reshape(-1, 2)
    >>> wall = np.stack(np.meshgrid(np.linspace(-2, 2, 80), np.linspace(-1.5, 1.5, 60)), -1).reshape(-1, 2)
    >>> pts = np.r_[np.c_[g, np.full(100, 1.0)], np.c_[wall, np.full(len(wall), 2.0)]]
    >>> vv = view_votes(cam, Rigid3.identity(), pts, np.zeros((30, 40), np.int32))
    >>> behind = (np.abs(pts[:, 0]) < 0.35) & (np.abs(pts[:, 1]) < 0.35) & (pts[:, 2] == 2.0)
    >>> bool(np.isin(np.flatnonzero(behind), vv.point_index).any()), vv.visibility.rule
    (False, 'coverage')
    """
    from crossdomain.geometry import zbuffer

    camera.check_image(label_image, name="label_image")
    if visibility not in VISIBILITY_MODES:
        raise ValidationError(f"visibility: expected one of {VISIBILITY_MODES}, got {visibility!r}")
    zb = None if visibility == "tracks" else \
        zbuffer(coverage_canvas(camera) if radius_px is None else camera, cam_from_world, points_in_world,
                radius_px=0 if radius_px is None else int(radius_px))
    model = depth_model(camera, zb, radius_px=radius_px, max_radius_px=max_radius_px, abs_tol_m=abs_tol_m,
                        rel_tol=rel_tol)
    idx, labels, weights, in_view = votes_against(
        model, camera, cam_from_world, points_in_world, label_image, confidence_image, visibility=visibility,
        observed=observed, abs_tol_m=abs_tol_m, rel_tol=rel_tol, normals=normals,
        incidence_weighting=incidence_weighting, distance_scale_m=distance_scale_m)
    covered = model.covered
    if covered is None:   # tracks: the share of the pixels of the visible points
        proj_rows, proj_cols = _pixels(camera, cam_from_world, points_in_world, idx)
        filled = np.zeros(camera.height * camera.width, bool)
        filled[proj_rows * camera.width + proj_cols] = True
        covered = float(filled.mean())
    return ViewVotes(point_index=idx, labels=labels, weights=weights,
                     visibility=model.visibility(visibility, in_view=in_view, visible=int(idx.size), covered=covered))


def _pixels(camera, cam_from_world, points_in_world, idx):
    from crossdomain.geometry import project_points

    proj = project_points(camera, cam_from_world, np.asarray(points_in_world)[idx])
    return proj.rows.astype(np.int64), proj.cols.astype(np.int64)


@dataclass(frozen=True, eq=False)
class DepthModel:
    """What a view's points are depth-tested against, built from the view's z-buffer alone.

    Everything here is a function of the z-buffer of *all* the cloud's points (of radius 0 for
    the coverage rule, of ``radius_px`` for a fixed radius), so a tiled run that merges its
    tiles' z-buffers into one (``crossdomain.parallel.tiled``) gets the same model and the same
    votes as one that projects the whole cloud at once.

    Attributes
    ----------
    closed : (H, W) float32 enclosed-hole depth (coverage rule), (0, 0) otherwise.
    depth, index : (H, W) float32 / int64 depth and point row the test compares with (the
        silhouette-dilated one for the coverage rule, the splatted one for a fixed radius).
    rho : (TY, TX) int64 silhouette margin per ``tile_px`` tile.
    tile_px, slope : tile side and the slope allowance without normals.
    test : False for tracks only (no depth test).
    rule, radius_px, margins, max_scale_px, covered : for :class:`ViewVisibility` (``covered``
        None: computed from the visible points, tracks only).
    depth0, index0 : the one-pixel z-buffer of the coverage rule's guard-banded canvas
        (:func:`coverage_canvas`), for the tangent-plane margin test; (0, 0) otherwise.
    rho_rows, rho_cols : (TY, TX) int64 margin per tile and direction (coverage rule).
    off : guard band: canvas pixel = image pixel + ``off`` (coverage rule), else 0.
    """

    closed: np.ndarray
    depth: np.ndarray
    index: np.ndarray
    rho: np.ndarray
    tile_px: int
    slope: float
    test: bool
    rule: str
    radius_px: int | None
    margins: tuple = ((0, 0), (0, 0))
    max_scale_px: int = 0
    covered: float | None = None
    depth0: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0), np.float32))
    index0: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0), np.int64))
    rho_rows: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1), np.int64))
    rho_cols: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1), np.int64))
    off: int = 0

    def visibility(self, visibility: str, *, in_view: int, visible: int, covered: float) -> ViewVisibility:
        rule = self.rule + ("+tracks" if visibility == "both" else "")
        return ViewVisibility(rule=rule, radius_px=self.radius_px, margin_px=self.margins[0],
                              max_margin_px=self.margins[1], max_scale_px=self.max_scale_px, in_view=int(in_view),
                              visible=int(visible), covered=float(covered))


def coverage_canvas(camera):
    """``camera`` with a guard band of the coverage rule's largest enclosed scale
    (``CoverageRule.max_gap_px``) on every side: the canvas its z-buffer is built on, so that a
    surface that leaves the image still encloses the holes at the border."""
    from crossdomain.geometry.coverage import CoverageRule

    off = int(CoverageRule().max_gap_px)
    return dataclasses.replace(camera, width=camera.width + 2 * off, height=camera.height + 2 * off,
                               cx=camera.cx + off, cy=camera.cy + off)


def depth_model(camera, zb, *, radius_px: int | None = None, max_radius_px: int = 6, abs_tol_m: float = 0.02,
                rel_tol: float = 0.005) -> DepthModel:
    """The :class:`DepthModel` of a view from its z-buffer ``zb`` (radius 0 on the
    :func:`coverage_canvas` of ``camera`` when ``radius_px`` is None: the coverage rule; splatted
    with ``radius_px`` otherwise; None: tracks only)."""
    from crossdomain.geometry.coverage import CoverageRule, coverage_depth

    if abs_tol_m < 0 or rel_tol < 0:
        raise ValidationError(f"abs_tol_m, rel_tol: expected values >= 0, got {abs_tol_m}, {rel_tol}")
    h, w = camera.height, camera.width
    if zb is None:
        return DepthModel(closed=np.zeros((0, 0), np.float32), depth=np.zeros((1, 1), np.float32),
                          index=np.full((1, 1), -1, np.int64), rho=np.zeros((1, 1), np.int64), tile_px=max(h, w),
                          slope=0.0, test=False, rule="tracks", radius_px=None)
    if radius_px is not None:
        return DepthModel(closed=np.zeros((0, 0), np.float32), depth=zb.depth, index=zb.index,
                          rho=np.full((1, 1), int(radius_px), np.int64), tile_px=max(h, w), slope=0.0, test=True,
                          rule="radius", radius_px=int(radius_px), covered=float((zb.index >= 0).mean()))
    rule_cfg = CoverageRule(max_dilation_px=int(max_radius_px))
    canvas = coverage_canvas(camera)
    off = (canvas.width - w) // 2
    cov = coverage_depth(canvas, zb, abs_tol_m=abs_tol_m, rel_tol=rel_tol, rule=rule_cfg)
    margins = ((0, 0), (0, 0))
    sampled = (cov.rho_rows >= 0) & (cov.scale_px > 0)
    if sampled.any():
        margins = ((int(np.median(cov.rho_rows[sampled])), int(np.median(cov.rho_cols[sampled]))),
                   (int(cov.rho_rows.max()), int(cov.rho_cols.max())))
    return DepthModel(closed=cov.closed, depth=cov.dilated.depth, index=cov.dilated.index,
                      rho=np.maximum(cov.rho_rows, cov.rho_cols), tile_px=cov.tile_px, slope=rule_cfg.margin_slope,
                      test=True, rule="coverage", radius_px=None, margins=margins,
                      max_scale_px=int(cov.scale_px.max()) if cov.scale_px.size else 0,
                      covered=float(np.isfinite(cov.closed[off:off + h, off:off + w]).mean()), depth0=zb.depth,
                      index0=zb.index, rho_rows=cov.rho_rows, rho_cols=cov.rho_cols, off=off)


def votes_against(model: DepthModel, camera, cam_from_world: Rigid3, points_in_world: np.ndarray,
                  label_image: np.ndarray, confidence_image: np.ndarray | None = None, *, visibility: str = "zbuffer",
                  observed: np.ndarray | None = None, abs_tol_m: float = 0.02, rel_tol: float = 0.005,
                  normals: np.ndarray | None = None, winner_normals: np.ndarray | None = None,
                  winner_points: np.ndarray | None = None, incidence_weighting: bool = False,
                  distance_scale_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The votes of ``points_in_world`` tested against ``model`` (the arguments of :func:`view_votes`).

    ``winner_normals`` and ``winner_points`` are the normals and positions ``model.index`` and
    ``model.index0`` refer to (default ``normals`` and ``points_in_world``: the model indexes
    these points); a tiled run passes those of the points that won the merged z-buffer's pixels. Returns (rows, labels, weights, points in the image).
    """
    from crossdomain.core.camera import OrthographicCamera
    from crossdomain.geometry import project_points

    if confidence_image is not None:
        camera.check_image(confidence_image, name="confidence_image")
    if visibility != "zbuffer" and observed is None:
        raise ValidationError(f"observed: required for visibility={visibility!r} (the cloud's tracks or .vis)")
    proj = project_points(camera, cam_from_world, points_in_world)
    rows, cols, depth, valid = proj.rows, proj.cols, proj.depth, proj.valid
    n = len(valid)
    if normals is not None:
        normals = np.ascontiguousarray(normals, dtype=np.float32)
        if normals.shape != np.shape(points_in_world):
            raise ValidationError(f"normals: expected shape {np.shape(points_in_world)}, got {normals.shape}")
    elif incidence_weighting:
        raise ValidationError("normals: required for incidence_weighting (compute them with crossdomain.refine)")
    if normals is None:
        winner_normals = np.zeros((0, 3), np.float32)
    elif winner_normals is None:
        winner_normals = normals
    if winner_points is None:
        winner_points = points_in_world
    ortho = isinstance(camera, OrthographicCamera)
    px_m = float(camera.m_per_px) if ortho else 1.0 / float(camera.fx)
    track = np.zeros(n if visibility != "zbuffer" else 0, bool)
    if visibility != "zbuffer":
        obs = np.asarray(observed, dtype=np.int64).ravel()
        if obs.size and (obs.min() < 0 or obs.max() >= n):
            raise ValidationError(f"observed: rows must lie in 0..{n - 1}, got {obs.min()}..{obs.max()}")
        track[obs] = True
    test = model.test and visibility != "tracks"
    conf = np.zeros((0, 0), np.float32) if confidence_image is None else \
        np.ascontiguousarray(confidence_image, dtype=np.float32)
    records = np.zeros((0, 0, RECORD), np.float32)
    if normals is not None and test and model.depth0.shape[0] > 0:
        records = _pixel_records(np.ascontiguousarray(model.depth0, dtype=np.float32),
                                 np.ascontiguousarray(model.depth, dtype=np.float32),
                                 np.ascontiguousarray(model.index0, dtype=np.int64),
                                 np.ascontiguousarray(winner_points, dtype=np.float64),
                                 np.ascontiguousarray(winner_normals, dtype=np.float32),
                                 cam_from_world.center.astype(np.float64))
    idx, labels, weights = _visible_votes(
        np.ascontiguousarray(points_in_world, dtype=np.float64), rows, cols, depth, valid,
        np.ascontiguousarray(model.closed, dtype=np.float32), np.ascontiguousarray(model.depth, dtype=np.float32),
        np.ascontiguousarray(model.index, dtype=np.int64), np.ascontiguousarray(model.depth0, dtype=np.float32),
        np.ascontiguousarray(model.rho_rows, dtype=np.int64), np.ascontiguousarray(model.rho_cols, dtype=np.int64),
        int(model.off), bool(test), track, records,
        np.ascontiguousarray(label_image, dtype=np.int32), conf,
        np.zeros((0, 3), np.float32) if normals is None else normals,
        np.ascontiguousarray(winner_normals, dtype=np.float32), cam_from_world.center.astype(np.float64),
        np.ascontiguousarray(model.rho, dtype=np.int64), int(model.tile_px), px_m, bool(ortho), float(model.slope),
        float(abs_tol_m), float(rel_tol), float(np.cos(np.deg2rad(SAME_SURFACE_DEG))),
        MAX_SLOPE, bool(incidence_weighting), -1.0 if distance_scale_m is None else float(distance_scale_m))
    return idx, labels, weights, int(valid.sum())


RECORD = 8   # float32 per pixel: nearest depth around, normal spread, normal (3), position (3)


def _pixel_records(depth0, margin, index0, zpoints, znormals, centre):
    """(H, W, 8) float32 per canvas pixel, what the margin scan reads about it: 0 the nearest
    depth within :data:`CREASE_PX` pixels and the margin depth ``margin`` at the pixel (a point
    with nothing nearer there skips the scan); 1 the normal spread (:func:`_normal_spread_rows`);
    2-4 the normal of the pixel's radius-0 winner (``index0`` rows of ``zpoints`` /
    ``znormals``) turned to face the camera ``centre``; 5-7 the winner's position minus ``centre`` (float32: micrometres at
    survey distances, against tolerances of centimetres). One record is one cache line's half:
    the scan's points lie anywhere in the image, and reading five images cost five misses a
    point (10M points / 1080p with normals, idle: 0.97 -> 0.88 s per view; the fixed radius
    0.52-0.65 s)."""
    from crossdomain._threads import run_chunks

    h, w = index0.shape
    rec = np.zeros((h, w, RECORD), np.float32)
    run_chunks(_winner_rows, h, index0, zpoints, znormals, centre, rec)
    run_chunks(_normal_spread_rows, h, rec, depth0, CREASE_PX)
    rec[:, :, 0] = _ring_min(depth0, margin, CREASE_PX)
    return rec


@numba.njit(cache=True, nogil=True)
def _winner_rows(lo, hi, index0, zpoints, znormals, centre, rec):  # pragma: no cover
    for r in range(lo, hi):
        for c in range(index0.shape[1]):
            j = index0[r, c]
            if j < 0:
                continue
            side = (znormals[j, 0] * (centre[0] - zpoints[j, 0]) + znormals[j, 1] * (centre[1] - zpoints[j, 1])
                    + znormals[j, 2] * (centre[2] - zpoints[j, 2]))
            sign = np.float32(1.0) if side >= 0 else np.float32(-1.0)
            for k in range(3):
                rec[r, c, 2 + k] = sign * znormals[j, k]
                rec[r, c, 5 + k] = zpoints[j, k] - centre[k]


@numba.njit(cache=True, nogil=True)
def _normal_spread_rows(lo, hi, rec, depth0, k):  # pragma: no cover
    """Record field 1: the smallest ``|n . m|`` between the winner normal ``n`` of each pixel and
    the winner normals ``m`` within ``k`` pixels (0 where the pixel has no winner; pixels
    without a winner around it do not count)."""
    h, w = depth0.shape
    for r in range(lo, hi):
        for c in range(w):
            if not depth0[r, c] < np.inf:
                rec[r, c, 1] = 0.0
                continue
            lowest = np.float32(1.0)
            for rr in range(max(0, r - k), min(h, r + k + 1)):
                for cc in range(max(0, c - k), min(w, c + k + 1)):
                    if depth0[rr, cc] < np.inf:
                        dot = abs(rec[r, c, 2] * rec[rr, cc, 2] + rec[r, c, 3] * rec[rr, cc, 3]
                                  + rec[r, c, 4] * rec[rr, cc, 4])
                        lowest = min(lowest, dot)
            rec[r, c, 1] = lowest


def _ring_min(depth0, margin, k):
    """(H, W) float32: the minimum of ``depth0`` over the (2k + 1) x (2k + 1) pixels around each
    pixel and of ``margin`` at the pixel."""
    from crossdomain._threads import run_chunks

    horiz = np.empty_like(depth0)
    out = np.empty_like(depth0)
    run_chunks(_ring_min_rows, depth0.shape[0], depth0, k, horiz)
    run_chunks(_ring_min_cols, depth0.shape[0], horiz, margin, k, out)
    return out


@numba.njit(cache=True, nogil=True)
def _ring_min_rows(lo, hi, depth0, k, horiz):  # pragma: no cover
    w = depth0.shape[1]
    for r in range(lo, hi):
        row = depth0[r]
        out = horiz[r]
        out[:] = row
        for t in range(1, k + 1):
            for c in range(w - t):
                out[c] = min(out[c], row[c + t])
            for c in range(t, w):
                out[c] = min(out[c], row[c - t])


@numba.njit(cache=True, nogil=True)
def _ring_min_cols(lo, hi, horiz, margin, k, out):  # pragma: no cover
    h, w = horiz.shape
    for r in range(lo, hi):
        o = out[r]
        o[:] = margin[r]
        for rr in range(max(0, r - k), min(h, r + k + 1)):
            src = horiz[rr]
            for c in range(w):
                o[c] = min(o[c], src[c])


@numba.njit(cache=True, nogil=True)
def _visible_votes(points, rows, cols, depth, valid, closed, zdepth, zindex, depth0, rho_rows,
                   rho_cols, off, test, track, rec, label_image, conf,
                   normals, znormals, centre, rho, tile, px_m, ortho, slope, abs_tol, rel_tol, cos_same, max_slope,
                   incidence_weighting, distance_scale):  # pragma: no cover
    """One pass over the points: visibility (depth test with the slope allowance, or the
    tracks), label and weight."""
    n = rows.shape[0]
    has_normals = normals.shape[0] == n
    has_conf = conf.shape[0] > 0
    has_track = track.shape[0] == n
    has_closed = closed.shape[0] > 0
    has_scan = depth0.shape[0] > 0
    idx = np.empty(n, np.int64)
    out_labels = np.empty(n, np.int32)
    out_weights = np.empty(n, np.float64)
    m = 0
    for i in range(n):
        if not valid[i]:
            continue
        r, c = rows[i] + off, cols[i] + off  # z-buffer (canvas) pixel; the label image's is (r, c) - off
        d = np.float64(depth[i])
        seen = has_track and track[i]
        scan = test and not seen and has_scan and has_normals
        cos_inc = 1.0
        if has_normals and not scan:
            cos_inc = _cos_incidence(points, normals, centre, i)
        if scan:
            tol = abs_tol + rel_tol * d
            pixel = px_m if ortho else d * px_m
            # an enclosed pixel holds the enclosing surface's depth; elsewhere the pixel's own
            # winner is tested as the margin's points are (the point's own surface at a grazing
            # angle puts several points in one pixel)
            seen = d <= closed[r, c] + tol
            known = False   # cos_inc only where a test needs it: most hidden points fail without it
            if not seen and d <= closed[r, c] + tol + pixel * max_slope:
                cos_inc, known = _cos_incidence(points, normals, centre, i), True
                if cos_inc > 0:
                    tan = min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc, max_slope)
                    seen = d <= closed[r, c] + tol + pixel * tan and closed[r, c] >= depth0[r, c]
            if seen and not known and (incidence_weighting or rec[r, c, 0] < d - tol):
                cos_inc = _cos_incidence(points, normals, centre, i)
            if seen and rec[r, c, 0] < d - tol:  # a nearer point within the margin or the crease ring
                reach = 0.0
                if cos_inc > 0:
                    reach = (px_m if ortho else d * px_m) * min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc,
                                                                max_slope)
                a, b = rho_rows[r // tile, c // tile], rho_cols[r // tile, c // tile]
                # a crease needs a winner within the window whose normal is more than CREASE_DEG
                # from the point's: impossible when the point's angle to its pixel's winner plus
                # the window's spread about that winner stays below it (angles between lines obey
                # the triangle inequality); 1e-4 in cosine keeps float32 rounding on the safe side
                crease = a > CREASE_PX or b > CREASE_PX
                if not crease:
                    ca = min(abs(rec[r, c, 2] * normals[i, 0] + rec[r, c, 3] * normals[i, 1]
                                 + rec[r, c, 4] * normals[i, 2]), 1.0)
                    cw = np.float64(rec[r, c, 1])
                    crease = ca * cw - np.sqrt(max(1.0 - ca * ca, 0.0)) * np.sqrt(max(1.0 - cw * cw, 0.0)) \
                        <= COS_CREASE + 1e-4
                seen = _margin_clear(points, normals, rec, centre, depth0, i, r, c, d, tol, a, b, reach, crease)
        elif test and not seen:
            tol = abs_tol + rel_tol * d
            radius = rho[r // tile, c // tile]
            allow = 0.0
            if radius > 0:
                pixel = px_m if ortho else d * px_m
                if has_normals:
                    w = zindex[r, c]
                    if w >= 0:
                        same = abs(znormals[w, 0] * normals[i, 0] + znormals[w, 1] * normals[i, 1]
                                   + znormals[w, 2] * normals[i, 2])
                        if same >= cos_same:
                            tan = max_slope
                            if cos_inc > 0:
                                tan = min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc, max_slope)
                            allow = radius * pixel * tan
                else:
                    allow = radius * pixel * slope
            seen = d <= zdepth[r, c] + tol + allow
            if has_closed and seen:
                seen = d <= closed[r, c] + tol
        if not seen:
            continue
        weight = 1.0
        if has_conf:
            weight *= min(max(np.float64(conf[r - off, c - off]), 0.0), 1.0)
        if incidence_weighting:
            weight *= cos_inc
        if distance_scale > 0:
            weight /= 1.0 + (d / distance_scale) ** 2
        idx[m] = i
        out_labels[m] = label_image[r - off, c - off]
        out_weights[m] = weight
        m += 1
    return idx[:m].copy(), out_labels[:m].copy(), out_weights[:m].copy()


@numba.njit(cache=True, nogil=True, inline="always")
def _cos_incidence(points, normals, centre, i):  # pragma: no cover
    """|cos| of the angle between the ray from ``centre`` to point ``i`` and its normal (1 at the centre)."""
    rx = points[i, 0] - centre[0]
    ry = points[i, 1] - centre[1]
    rz = points[i, 2] - centre[2]
    norm = np.sqrt(rx * rx + ry * ry + rz * rz)
    if norm > 1e-12:
        return abs(rx * normals[i, 0] + ry * normals[i, 1] + rz * normals[i, 2]) / norm
    return 1.0


@numba.njit(cache=True, nogil=True, inline="always")
def _margin_clear(points, normals, rec, centre, depth0, i, r, c, d, tol, a, b, reach,
                  crease):  # pragma: no cover
    """True when no point ``q`` of the radius-0 z-buffer ``depth0`` (their
    :func:`_pixel_records` ``rec``) near canvas pixel
    (r, c) lies on a nearer surface than point ``i`` (depth ``d``, module docstring). ``q`` hides
    the point when it is nearer in depth by more than ``tol`` and either (tangent-plane test,
    within ``a`` rows and ``b`` columns) lies in front of the point's tangent plane, on the
    camera's side, by more than ``tol``; or (crease test, within ``max(a, CREASE_PX)`` rows and
    ``max(b, CREASE_PX)`` columns) lies no more than ``tol`` behind that plane, no farther in
    front of the point than the point's own surface reaches over that many pixels
    (``tol + (k + 1) reach``, ``k`` the pixel offset, ``reach`` the depth the point's surface
    gains per pixel), has a normal more than ``CREASE_DEG`` from the point's, and the point lies
    behind ``q``'s own tangent plane, away from the camera, by more than ``tol``. ``crease`` False:
    the caller has shown that no winner in the crease window can pass the normal condition, so
    only the tangent-plane test runs."""
    h, w = depth0.shape
    px, py, pz = points[i, 0] - centre[0], points[i, 1] - centre[1], points[i, 2] - centre[2]
    side = (normals[i, 0] * (centre[0] - points[i, 0]) + normals[i, 1] * (centre[1] - points[i, 1])
            + normals[i, 2] * (centre[2] - points[i, 2]))
    sign = 1.0 if side >= 0 else -1.0
    ca, cb = (max(a, CREASE_PX), max(b, CREASE_PX)) if crease else (a, b)
    for rr in range(max(0, r - ca), min(h, r + ca + 1)):
        for cc in range(max(0, c - cb), min(w, c + cb + 1)):
            if not np.float64(depth0[rr, cc]) < d - tol:
                continue
            inside = abs(rr - r) <= a and abs(cc - c) <= b
            # the crease test's conditions are all needed, so the cheap ones go first
            if not inside:
                if d - np.float64(depth0[rr, cc]) > tol + (max(abs(rr - r), abs(cc - c)) + 1) * reach:
                    continue
                cross = rec[rr, cc, 2] * normals[i, 0] + rec[rr, cc, 3] * normals[i, 1] \
                    + rec[rr, cc, 4] * normals[i, 2]
                if abs(cross) >= COS_CREASE:
                    continue
            ex = np.float64(rec[rr, cc, 5]) - px
            ey = np.float64(rec[rr, cc, 6]) - py
            ez = np.float64(rec[rr, cc, 7]) - pz
            s = sign * (normals[i, 0] * ex + normals[i, 1] * ey + normals[i, 2] * ez)
            if s > tol and inside:
                return False
            if s < -tol or not crease:
                continue
            if inside:
                if d - np.float64(depth0[rr, cc]) > tol + (max(abs(rr - r), abs(cc - c)) + 1) * reach:
                    continue   # farther behind than the point's own surface reaches from there: not a crease
                cross = rec[rr, cc, 2] * normals[i, 0] + rec[rr, cc, 3] * normals[i, 1] \
                    + rec[rr, cc, 4] * normals[i, 2]
                if abs(cross) >= COS_CREASE:
                    continue
            if rec[rr, cc, 2] * ex + rec[rr, cc, 3] * ey + rec[rr, cc, 4] * ez > tol:
                return False
    return True
