"""Ray casting of the analytic shapes that synthetic scenes sample: what a camera really sees.

A scene's cloud is a sample of a few analytic surfaces (:mod:`crossdomain.synthetic.surfaces`).
Rendering its photos and ground-truth masks from those surfaces, not from the samples, gives
what a perfect 2D segmenter gives on a real photo: in each pixel, the label of the surface that
the pixel's centre ray meets first, with silhouettes exactly where the surfaces end. (Splatting
the samples instead widens every silhouette by the splat and leaves holes where the sample is
thin: masks no 2D segmenter would produce.)

Shapes are those of the samplers, with the samplers' parametrisation: a parallelogram
``origin + s * edge_u + t * edge_v`` (s, t in [0, 1]), the open side of a cylinder (no caps)
from ``base`` along ``axis``, a solid ball. Depths are the camera's z (metres), as in a z-buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.visibility import project_points

__all__ = ["Ball", "Cylinder", "Rectangle", "cast_rays", "first_hits", "visible_points"]

_EPS = 1e-9


@dataclass(frozen=True)
class Rectangle:
    """The parallelogram ``origin + s * edge_u + t * edge_v``, s, t in [0, 1] (metres).

    Examples
    --------
    A 2 x 2 m square 2 m ahead: the ray along +z meets it, the one backwards and the one off to
    the side do not.

    >>> square = Rectangle((-1.0, -1.0, 2.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0))
    >>> square.intersect(np.zeros(3), np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [3.0, 0.0, 1.0]])).tolist()
    [2.0, inf, inf]
    >>> square.corners()[3].tolist()
    [1.0, 1.0, 2.0]
    """

    origin: tuple[float, float, float]
    edge_u: tuple[float, float, float]
    edge_v: tuple[float, float, float]

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) ray parameter of the hit, inf where the ray misses (both sides count)."""
        o, eu, ev = (np.asarray(a, np.float64) for a in (self.origin, self.edge_u, self.edge_v))
        n = np.cross(eu, ev)
        denom = directions @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((o - origin) @ n) / denom
            q = origin + t[:, None] * directions - o
            gram_inv = np.linalg.inv(np.array([[eu @ eu, eu @ ev], [eu @ ev, ev @ ev]]))
            st = np.stack([q @ eu, q @ ev], axis=1) @ gram_inv
        inside = (np.abs(denom) > _EPS) & (t > _EPS) & (st >= 0).all(axis=1) & (st <= 1).all(axis=1)
        return np.where(inside, t, np.inf)

    def corners(self) -> np.ndarray:
        """(4, 3) corners: the shape lies in their convex hull."""
        o, eu, ev = (np.asarray(a, np.float64) for a in (self.origin, self.edge_u, self.edge_v))
        return np.array([o, o + eu, o + ev, o + eu + ev])


@dataclass(frozen=True)
class Cylinder:
    """The side of a cylinder of ``radius`` from ``base`` along ``axis`` (its length is the height).

    Examples
    --------
    A 2 m tall tube of radius 1 m standing 5 m ahead (``axis`` along y):

    >>> tube = Cylinder((0.0, 0.0, 5.0), (0.0, 2.0, 0.0), 1.0)
    >>> tube.intersect(np.zeros(3), np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])).tolist()
    [4.0, inf]
    """

    base: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) ray parameter of the first hit of the side, inf where none (an open tube: a ray
        that enters through an end meets the inside)."""
        b, axis = np.asarray(self.base, np.float64), np.asarray(self.axis, np.float64)
        h = float(np.linalg.norm(axis))
        a = axis / h
        w = origin - b
        d_perp = directions - np.outer(directions @ a, a)
        w_perp = w - (w @ a) * a
        qa = np.einsum("ij,ij->i", d_perp, d_perp)
        qb = 2 * d_perp @ w_perp
        qc = w_perp @ w_perp - self.radius ** 2
        disc = qb * qb - 4 * qa * qc
        hit = (disc >= 0) & (qa > _EPS)
        root = np.sqrt(np.where(hit, disc, 0.0))
        best = np.full(len(directions), np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for sign in (1.0, -1.0):  # the far root only where the near one is off the tube
                t = (-qb - sign * root) / (2 * qa)
                s = w @ a + t * (directions @ a)
                ok = hit & (t > _EPS) & (s >= 0) & (s <= h) & np.isinf(best)
                best[ok] = t[ok]
        return best

    def corners(self) -> np.ndarray:
        """(8, 3) corners of the axis-aligned box that holds the shape."""
        b, axis = np.asarray(self.base, np.float64), np.asarray(self.axis, np.float64)
        a = axis / np.linalg.norm(axis)
        spread = self.radius * np.sqrt(np.maximum(1 - a * a, 0.0))
        return _box_corners(np.minimum(b, b + axis) - spread, np.maximum(b, b + axis) + spread)


@dataclass(frozen=True)
class Ball:
    """A solid ball (its sphere is what a ray meets).

    Examples
    --------
    >>> ball = Ball((0.0, 0.0, 5.0), 1.0)
    >>> ball.intersect(np.zeros(3), np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])).tolist()
    [4.0, inf]
    >>> ball.intersect(np.array([0.0, 0.0, 5.0]), np.array([[0.0, 0.0, 1.0]])).tolist()   # from inside
    [1.0]
    """

    center: tuple[float, float, float]
    radius: float

    def intersect(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) ray parameter where the ray enters the ball, inf where it misses."""
        w = origin - np.asarray(self.center, np.float64)
        qa = np.einsum("ij,ij->i", directions, directions)
        qb = directions @ w
        qc = w @ w - self.radius ** 2
        disc = qb * qb - qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        t = (-qb - root) / qa
        t = np.where(t > _EPS, t, (-qb + root) / qa)  # from inside: where it leaves
        return np.where((disc >= 0) & (t > _EPS), t, np.inf)

    def corners(self) -> np.ndarray:
        """(8, 3) corners of the cube that holds the ball."""
        c = np.asarray(self.center, np.float64)
        return _box_corners(c - self.radius, c + self.radius)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def cast_rays(origin, directions: np.ndarray, shapes, *, candidates=None) -> tuple[np.ndarray, np.ndarray]:
    """First shape each ray meets.

    Parameters
    ----------
    origin : (3,) float64, the rays' common start (metres).
    directions : (N, 3) float64 ray directions (any length: the parameter is in their units).
    shapes : sequence of :class:`Rectangle`, :class:`Cylinder`, :class:`Ball`.
    candidates : optional function ``shape -> (M,) int64 rows of the rays that may meet it``, or
        None for all rays (a cull: rays it leaves out are taken to miss the shape).

    Returns
    -------
    t : (N,) float64 ray parameter of the nearest hit, inf where a ray meets nothing.
    shape_index : (N,) int64 index into ``shapes`` of that hit, -1 where none.

    Examples
    --------
    >>> t, which = cast_rays(np.zeros(3), np.array([[0.0, 0, 1], [0, 1, 0]]),
    ...                      [Ball((0, 0, 5), 1.0), Rectangle((-1, -1, 3), (2, 0, 0), (0, 2, 0))])
    >>> t.tolist(), which.tolist()
    ([3.0, inf], [1, -1])
    """
    origin = np.asarray(origin, np.float64)
    directions = np.asarray(directions, np.float64)
    best = np.full(len(directions), np.inf)
    which = np.full(len(directions), -1, np.int64)
    for k, shape in enumerate(shapes):
        rows = None if candidates is None else candidates(shape)
        if rows is None:
            rows = slice(None)
        elif rows.size == 0:
            continue
        t = shape.intersect(origin, directions[rows])
        nearer = t < best[rows]
        sel = np.arange(len(directions))[rows][nearer]
        best[sel] = t[nearer]
        which[sel] = k
    return best, which


def _pixel_box(shape, camera: PinholeCamera, cam_from_world: Rigid3):
    """(r0, r1, c0, c1) pixel bounds (inclusive) of the shape's projection, None where it reaches
    behind the camera (no bound), or an empty box when it projects outside the image."""
    corners_in_cam = cam_from_world.apply(shape.corners())
    if not (corners_in_cam[:, 2] > 1e-6).all():
        return None
    uv = camera.project(corners_in_cam)
    if camera.distortion is not None or not np.isfinite(uv).all():
        return None
    c0, r0 = np.floor(uv.min(axis=0)).astype(int) - 1
    c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + 1
    return max(r0, 0), min(r1, camera.height - 1), max(c0, 0), min(c1, camera.width - 1)


def first_hits(camera: PinholeCamera, cam_from_world: Rigid3, shapes) -> tuple[np.ndarray, np.ndarray]:
    """Depth image and shape index of the first shape on each pixel's centre ray.

    Parameters
    ----------
    camera : PinholeCamera (its distortion, if any, is undone for the rays).
    cam_from_world : Rigid3, world -> camera.
    shapes : sequence of shapes in world coordinates (metres).

    Returns
    -------
    depth : (H, W) float64 camera z of the hit (metres), inf where the ray meets nothing.
    shape_index : (H, W) int64 index into ``shapes``, -1 where nothing is hit.

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> depth, which = first_hits(cam, Rigid3.identity(), [Rectangle((-1, -1, 2), (1, 0, 0), (0, 2, 0))])
    >>> which.tolist()
    [[-1, 0, -1, -1], [-1, 0, -1, -1], [-1, 0, -1, -1]]
    >>> float(depth[1, 1])
    2.0
    """
    h, w = camera.height, camera.width
    rows, cols = np.mgrid[0:h, 0:w]
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float64)
    rays_in_cam = camera.unproject(pixels, np.ones(len(pixels)))  # z = 1: the ray parameter is the depth
    world_from_cam = cam_from_world.inverse()
    grid = np.arange(h * w).reshape(h, w)

    def candidates(shape):
        box = _pixel_box(shape, camera, cam_from_world)
        return None if box is None else grid[box[0]:box[1] + 1, box[2]:box[3] + 1].ravel()

    t, which = cast_rays(world_from_cam.translation, world_from_cam.apply_direction(rays_in_cam), shapes,
                         candidates=candidates)
    return t.reshape(h, w), which.reshape(h, w)


def visible_points(camera: PinholeCamera, cam_from_world: Rigid3, points_in_world: np.ndarray,
                   point_surface: np.ndarray, shapes, shape_surface: np.ndarray, *, tol_m: float = 0.1) -> np.ndarray:
    """Exact visibility of samples of the shapes: the ground truth a z-buffer rule estimates.

    A point is visible when it projects into the image and the first shape on the ray from the
    camera centre to it belongs to the point's own surface and is met at most ``tol_m`` before
    the point (the samples lie within their noise of the shapes: ``tol_m`` absorbs it).

    Parameters
    ----------
    camera, cam_from_world : the view.
    points_in_world : (N, 3) float64 samples (metres).
    point_surface : (N,) int surface id of each sample.
    shapes : sequence of shapes; shape_surface : (S,) int surface id of each shape.
    tol_m : depth tolerance along the ray (metres).

    Returns
    -------
    (N,) bool.

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=4, fx=2.0, fy=2.0, cx=1.5, cy=1.5)
    >>> shapes = [Rectangle((-1, -1, 2), (2, 0, 0), (0, 2, 0)), Rectangle((-9, -9, 5), (18, 0, 0), (0, 18, 0))]
    >>> pts = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 5.0], [4.0, 0.0, 5.0]])
    >>> visible_points(cam, Rigid3.identity(), pts, np.array([0, 1, 1]), shapes, np.array([0, 1])).tolist()
    [True, False, True]
    """
    points_in_world = np.asarray(points_in_world, np.float64)
    proj = project_points(camera, cam_from_world, points_in_world)
    rows = np.flatnonzero(proj.valid)
    eye = cam_from_world.center
    rays = points_in_world[rows] - eye
    pr, pc = proj.rows[rows], proj.cols[rows]

    def candidates(shape):
        box = _pixel_box(shape, camera, cam_from_world)
        return None if box is None else np.flatnonzero((pr >= box[0]) & (pr <= box[1]) & (pc >= box[2]) & (pc <= box[3]))

    t, which = cast_rays(eye, rays, shapes, candidates=candidates)
    dist = np.linalg.norm(rays, axis=1)
    own = (which >= 0) & (np.asarray(shape_surface)[np.maximum(which, 0)] == np.asarray(point_surface)[rows])
    out = np.zeros(len(points_in_world), bool)
    out[rows] = own & ((1 - t) * dist <= tol_m)
    return out
