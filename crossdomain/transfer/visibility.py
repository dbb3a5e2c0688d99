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

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.transfer._vote_kernels import (  # noqa: F401  (CREASE_*: documented here)
    COS_CREASE, CREASE_DEG, CREASE_PX, RECORD, _pixel_records, visible_votes)

#: Largest tan(incidence) used by the slope allowance (about 84 degrees).
MAX_SLOPE = 10.0
#: Largest angle between two normals of one surface, for the slope allowance.
SAME_SURFACE_DEG = 25.0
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

    Examples
    --------
    >>> vis = ViewVisibility("radius", 0, (0, 0), (0, 0), 0, in_view=3, visible=2, covered=0.25)
    >>> round(vis.hidden_share, 3), vis.describe()
    (0.333, 'radius 0 px: 33.3% of 3 points in view hidden, 25.0% of the image covered')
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
        """One line: rule and parameters, hidden share, covered share; for ``tracks`` the points
        the photo's own tracks hold (a sparse model covers next to no pixels, and a point no
        track of this photo names is not "hidden": SfM simply did not match it here).

        Examples
        --------
        >>> ViewVisibility("tracks", None, (0, 0), (0, 0), 0, in_view=976, visible=69, covered=0.0004).describe()
        'tracks: 69 of the 976 points in view are observed in this photo (its SfM tracks / .vis)'
        """
        if self.rule == "tracks":
            return (f"tracks: {self.visible:,} of the {self.in_view:,} points in view are observed in this photo "
                    "(its SfM tracks / .vis)")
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

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0)
    >>> xyz = np.array([[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [1.5, 0.0, 3.0]])   # point 2 behind point 1
    >>> vv = view_votes(cam, Rigid3.identity(), xyz, np.array([[0, 1]]), radius_px=0)
    >>> vv.point_index.tolist(), vv.labels.tolist(), vv.weights.tolist(), vv.radius_px
    ([0, 1], [0, 1], [1.0, 1.0], 0)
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

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> from crossdomain.geometry import zbuffer
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> model = depth_model(cam, zbuffer(coverage_canvas(cam), Rigid3.identity(), [[0.0, 0.0, 2.0]]))
    >>> model.rule, model.off, model.depth0.shape, round(model.covered, 3)   # 1 of 12 pixels
    ('coverage', 32, (67, 68), 0.083)
    >>> model.visibility("zbuffer", in_view=1, visible=1, covered=model.covered).rule
    'coverage'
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
    surface that leaves the image still encloses the holes at the border.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> canvas = coverage_canvas(PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0))
    >>> canvas.width, canvas.height, canvas.cx, canvas.cy, canvas.fx
    (68, 67, 33.5, 33.0, 2.0)
    """
    from crossdomain.geometry.coverage import CoverageRule

    off = int(CoverageRule().max_gap_px)
    return dataclasses.replace(camera, width=camera.width + 2 * off, height=camera.height + 2 * off,
                               cx=camera.cx + off, cy=camera.cy + off)


def depth_model(camera, zb, *, radius_px: int | None = None, max_radius_px: int = 6, abs_tol_m: float = 0.02,
                rel_tol: float = 0.005) -> DepthModel:
    """The :class:`DepthModel` of a view from its z-buffer ``zb`` (radius 0 on the
    :func:`coverage_canvas` of ``camera`` when ``radius_px`` is None: the coverage rule; splatted
    with ``radius_px`` otherwise; None: tracks only).

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> from crossdomain.geometry import zbuffer
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> m = depth_model(cam, zbuffer(cam, Rigid3.identity(), [[0.0, 0.0, 2.0]], radius_px=1), radius_px=1)
    >>> m.rule, m.radius_px, m.covered, m.depth.shape     # a 3 x 3 splat covers 9 of 12 pixels
    ('radius', 1, 0.75, (3, 4))
    >>> depth_model(cam, None).rule, depth_model(cam, None).test
    ('tracks', False)
    """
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

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> pts = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 4.0], [-1.5, 0.0, 2.0]])   # point 1 behind point 0
    >>> labels = np.tile([1, 1, 2, 2], (3, 1))
    >>> from crossdomain.geometry import zbuffer
    >>> model = depth_model(cam, zbuffer(cam, Rigid3.identity(), pts, radius_px=1), radius_px=1)
    >>> rows, votes, weights, in_view = votes_against(model, cam, Rigid3.identity(), pts, labels)
    >>> rows.tolist(), votes.tolist(), weights.tolist(), in_view
    ([0, 2], [2, 1], [1.0, 1.0], 3)
    >>> votes_against(depth_model(cam, None), cam, Rigid3.identity(), pts, labels, visibility="tracks",
    ...               observed=np.array([1]))[0].tolist()    # tracks: no depth test
    [1]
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
    hot, records = np.zeros((0, 0, 2), np.float32), np.zeros((0, 0, RECORD), np.float32)
    if normals is not None and test and model.depth0.shape[0] > 0:
        hot, records = _pixel_records(np.ascontiguousarray(model.depth0, dtype=np.float32),
                                      np.ascontiguousarray(model.depth, dtype=np.float32),
                                      np.ascontiguousarray(model.closed, dtype=np.float32),
                                      np.ascontiguousarray(model.index0, dtype=np.int64),
                                      np.ascontiguousarray(winner_points, dtype=np.float64),
                                      np.ascontiguousarray(winner_normals, dtype=np.float32),
                                      cam_from_world.center.astype(np.float64))
    idx, labels, weights = visible_votes(
        np.ascontiguousarray(points_in_world, dtype=np.float64), rows, cols, depth, valid,
        np.ascontiguousarray(model.closed, dtype=np.float32), np.ascontiguousarray(model.depth, dtype=np.float32),
        np.ascontiguousarray(model.index, dtype=np.int64),
        np.ascontiguousarray(model.rho_rows, dtype=np.int64), np.ascontiguousarray(model.rho_cols, dtype=np.int64),
        int(model.off), bool(test), track, hot, records,
        np.ascontiguousarray(label_image, dtype=np.int32), conf,
        np.zeros((0, 3), np.float32) if normals is None else normals,
        np.ascontiguousarray(winner_normals, dtype=np.float32), cam_from_world.center.astype(np.float64),
        np.ascontiguousarray(model.rho, dtype=np.int64), int(model.tile_px), px_m, bool(ortho), float(model.slope),
        float(abs_tol_m), float(rel_tol), float(np.cos(np.deg2rad(SAME_SURFACE_DEG))),
        MAX_SLOPE, bool(incidence_weighting), -1.0 if distance_scale_m is None else float(distance_scale_m))
    return idx, labels, weights, int(valid.sum())
