"""Per-view label lookup: which points a photo really sees, and the label at their pixel.

The splat-radius rule
---------------------
A z-buffer that writes one pixel per point has holes wherever the projected point spacing
exceeds a pixel, and hidden points behind such holes pass the visibility test (the failure shown
in Fig. 3 of Martens, Blut, Blankenbach). When the caller gives no radius we choose it per view
from the projected density. A point whose nearest neighbour is ``s`` metres away, seen at depth
``z`` by a camera of focal length ``f``, is ``g = f s / z`` pixels from its neighbour, and a
square splat of half-width ``r`` closes gaps up to ``2 r + 1`` pixels. Over a random sample of
points (:func:`point_spacing`, computed once per cloud) that fall in the view, we take the gap
``g90`` below which 90 % of the *image area* covered by the cloud lies (each point weighted by
its footprint ``g^2``, so a sparse surface in front of a dense one is not outvoted by the dense
one's point count) and ``r = ceil((g90 - 1) / 2)``, clipped to ``max_radius_px``.

The slope allowance
-------------------
A splat carries one depth over its footprint, so on a surface seen at a grazing angle the
nearest depth within ``r`` pixels of a point is nearer than the point itself although nothing
hides it: by up to ``r * (z / f) * tan(theta)``, with ``theta`` the angle between the viewing
ray and the surface normal. With normals, each point's depth tolerance grows by that amount
(``tan(theta)`` capped at :data:`MAX_SLOPE`) — but only where the point that won the pixel lies on
the same surface, i.e. its normal is within :data:`SAME_SURFACE_DEG` of the point's own. The
grazing ground in front of the camera stays visible, while ground behind a column or wall (whose
points win the pixel with another normal) stays hidden. Without normals only
``abs_tol_m + rel_tol * z`` applies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_points


#: Largest tan(incidence) used by the slope allowance (about 84 degrees).
MAX_SLOPE = 10.0
#: Largest angle between two normals of one surface, for the slope allowance.
SAME_SURFACE_DEG = 25.0


@dataclass(frozen=True)
class ViewVotes:
    """The votes of one view, aligned with the points that it sees.

    point_index : (M,) int64 rows of the cloud seen by the view (visible, in the image).
    labels : (M,) int32 label at their pixel (-1 where the segmenter made no decision).
    weights : (M,) float64 vote weights.
    radius_px : splat radius used for the z-buffer.
    """

    point_index: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    radius_px: int


@dataclass(frozen=True)
class PointSpacing:
    """Nearest-neighbour distances of a random sample of a cloud's points.

    index : (S,) int64 rows of the sampled points; spacing_m : (S,) float64 distance to the
    nearest other point of the whole cloud.
    """

    index: np.ndarray
    spacing_m: np.ndarray

    @property
    def median_m(self) -> float:
        return float(np.median(self.spacing_m)) if self.spacing_m.size else 0.0


def point_spacing(points: Any, *, sample: int = 50000, seed: int = 0) -> PointSpacing:
    """Nearest-neighbour distance of up to ``sample`` random points (the tree holds every point).

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(50.0), np.arange(50.0)), -1).reshape(-1, 2) * 0.1
    >>> round(point_spacing(np.c_[g, np.zeros(len(g))]).median_m, 6)
    0.1
    """
    from scipy.spatial import cKDTree

    p = as_points(points, name="points")
    if len(p) < 2:
        raise ValidationError(f"points: need at least 2 points to measure spacing, got {len(p)}")
    rng = np.random.default_rng(seed)
    index = np.sort(rng.choice(len(p), size=min(sample, len(p)), replace=False))
    d, _ = cKDTree(p).query(p[index], k=2, workers=-1)
    return PointSpacing(index=index.astype(np.int64), spacing_m=d[:, 1])


def auto_radius_px(gaps_px: np.ndarray, *, max_radius_px: int = 6, area_share: float = 0.9) -> int:
    """Splat half-width that closes the projected gaps over ``area_share`` of the covered area.

    Parameters
    ----------
    gaps_px : (M,) projected nearest-neighbour distances in pixels of the sampled points in view.

    Examples
    --------
    >>> auto_radius_px(np.full(10, 1.0))                          # 1 px apart: no splat
    0
    >>> auto_radius_px(np.r_[np.full(1000, 0.2), np.full(40, 2.0)])  # sparse front, dense back
    1
    """
    g = np.sort(np.asarray(gaps_px, dtype=np.float64))
    g = g[np.isfinite(g) & (g > 0)]
    if g.size == 0:
        return 0
    area = np.cumsum(g * g)
    g_share = g[min(int(np.searchsorted(area, area_share * area[-1])), g.size - 1)]
    return int(min(max_radius_px, max(0, np.ceil((g_share - 1.0) / 2.0))))


def view_votes(camera, cam_from_world: Rigid3, points_in_world: np.ndarray, label_image: np.ndarray,
               confidence_image: np.ndarray | None = None, *, radius_px: int | None = None,
               spacing: PointSpacing | None = None, max_radius_px: int = 6, abs_tol_m: float = 0.02,
               rel_tol: float = 0.005, normals: np.ndarray | None = None, incidence_weighting: bool = False,
               distance_scale_m: float | None = None) -> ViewVotes:
    """Labels a photo gives to the points it sees.

    Parameters
    ----------
    camera : PinholeCamera (or OrthographicCamera) of the photo.
    cam_from_world : Rigid3 pose of the photo.
    points_in_world : (N, 3) float64.
    label_image : (H, W) int labels of the segmenter, -1 = no decision.
    confidence_image : (H, W) float in [0, 1]; vote weight factor when given.
    radius_px : z-buffer splat radius; None chooses it from ``spacing`` (module docstring).
    spacing : :func:`point_spacing` of the cloud, needed when ``radius_px`` is None.
    abs_tol_m, rel_tol : a point is visible when its depth is at most
        ``zbuffer_depth + abs_tol_m + rel_tol * depth`` at its own pixel.
    normals : (N, 3) unit normals: the slope allowance (module docstring) and
        ``incidence_weighting`` use them.
    incidence_weighting : multiply weights by ``|cos|`` of the angle between ray and normal.
    distance_scale_m : when given, multiply weights by ``1 / (1 + (depth / distance_scale_m)^2)``.

    Returns
    -------
    ViewVotes for the visible points inside the image.
    """
    from crossdomain.geometry import project_points, zbuffer

    camera.check_image(label_image, name="label_image")
    if confidence_image is not None:
        camera.check_image(confidence_image, name="confidence_image")
    if abs_tol_m < 0 or rel_tol < 0:
        raise ValidationError(f"abs_tol_m, rel_tol: expected values >= 0, got {abs_tol_m}, {rel_tol}")
    proj = project_points(camera, cam_from_world, points_in_world)
    rows, cols, depth, valid = proj.rows, proj.cols, proj.depth, proj.valid
    if radius_px is None:
        if spacing is None:
            raise ValidationError("spacing: required when radius_px is None (automatic splat radius)")
        focal = getattr(camera, "fx", None)
        in_view = valid[spacing.index]
        if focal is None:  # orthographic: the gap does not shrink with depth
            gaps = spacing.spacing_m[in_view] / camera.m_per_px
        else:
            gaps = focal * spacing.spacing_m[in_view] / depth[spacing.index[in_view]].astype(np.float64)
        radius_px = auto_radius_px(gaps, max_radius_px=max_radius_px)
    zb = zbuffer(camera, cam_from_world, points_in_world, radius_px=int(radius_px))
    focal = float(getattr(camera, "fx", 0.0))
    if normals is not None:
        normals = np.ascontiguousarray(normals, dtype=np.float32)
        if normals.shape != np.shape(points_in_world):
            raise ValidationError(f"normals: expected shape {np.shape(points_in_world)}, got {normals.shape}")
    elif incidence_weighting:
        raise ValidationError("normals: required for incidence_weighting (compute them with crossdomain.refine)")
    conf = np.zeros((0, 0), np.float32) if confidence_image is None else \
        np.ascontiguousarray(confidence_image, dtype=np.float32)
    idx, labels, weights = _visible_votes(
        np.ascontiguousarray(points_in_world, dtype=np.float64), rows, cols, depth, valid, zb.depth, zb.index,
        np.ascontiguousarray(label_image, dtype=np.int32), conf,
        np.zeros((0, 3), np.float32) if normals is None else normals, cam_from_world.center.astype(np.float64),
        int(radius_px), focal, float(abs_tol_m), float(rel_tol), float(np.cos(np.deg2rad(SAME_SURFACE_DEG))),
        MAX_SLOPE, bool(incidence_weighting), -1.0 if distance_scale_m is None else float(distance_scale_m))
    return ViewVotes(point_index=idx, labels=labels, weights=weights, radius_px=int(radius_px))


@numba.njit(cache=True, nogil=True)
def _visible_votes(points, rows, cols, depth, valid, zdepth, zindex, label_image, conf, normals, centre, radius,
                   focal, abs_tol, rel_tol, cos_same, max_slope, incidence_weighting, distance_scale):  # pragma: no cover
    """One pass over the points: visibility (with the slope allowance), label and weight."""
    n = rows.shape[0]
    has_normals = normals.shape[0] == n
    has_conf = conf.shape[0] > 0
    idx = np.empty(n, np.int64)
    out_labels = np.empty(n, np.int32)
    out_weights = np.empty(n, np.float64)
    m = 0
    for i in range(n):
        if not valid[i]:
            continue
        r, c = rows[i], cols[i]
        d = np.float64(depth[i])
        tol = abs_tol + rel_tol * d
        cos_inc = 1.0
        if has_normals:
            rx = points[i, 0] - centre[0]
            ry = points[i, 1] - centre[1]
            rz = points[i, 2] - centre[2]
            norm = np.sqrt(rx * rx + ry * ry + rz * rz)
            if norm > 1e-12:
                cos_inc = abs(rx * normals[i, 0] + ry * normals[i, 1] + rz * normals[i, 2]) / norm
            if radius > 0 and focal > 0:
                w = zindex[r, c]
                if w >= 0:
                    same = abs(normals[w, 0] * normals[i, 0] + normals[w, 1] * normals[i, 1]
                               + normals[w, 2] * normals[i, 2])
                    if same >= cos_same:
                        tan = max_slope
                        if cos_inc > 0:
                            tan = min(np.sqrt(max(1.0 - cos_inc * cos_inc, 0.0)) / cos_inc, max_slope)
                        tol += radius * d / focal * tan
        if d > zdepth[r, c] + tol:
            continue
        weight = 1.0
        if has_conf:
            weight *= min(max(np.float64(conf[r, c]), 0.0), 1.0)
        if incidence_weighting:
            weight *= cos_inc
        if distance_scale > 0:
            weight /= 1.0 + (d / distance_scale) ** 2
        idx[m] = i
        out_labels[m] = label_image[r, c]
        out_weights[m] = weight
        m += 1
    return idx[:m].copy(), out_labels[:m].copy(), out_weights[:m].copy()
