"""Occlusion scenes with exact visibility, for the point distributions users have.

Each scene returns an :class:`OcclusionScene`: the cloud, one or more views, a label image per
view and, per view, which points the view really sees (computed from the analytic surfaces,
not from the points). Used by the tests and ``benchmarks/visibility.py``.

- :func:`random_board_scene`: a board of uniformly random points in front of a random wall.
- :func:`lidar_car_scene`: scan lines of a lidar beside the camera, a car (box) in front of a wall.
- :func:`sfm_spheres_scene`: a sparse SfM-like model (points on two spheres, a ring of cameras)
  whose tracks are its true visibility.
- :func:`wall_on_ground_scene`: a wall standing on the ground seen at a grazing angle, with the
  surfaces' normals: the crease where the wall meets the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.rigid import Rigid3


@dataclass(frozen=True, eq=False)
class OcclusionScene:
    """points (N, 3) float64; cameras, poses and label images per view; ``visible`` (V, N) bool
    true visibility (in the image and unoccluded); ``truth`` (N,) int32 class of each point;
    ``normals`` (N, 3) float64 unit normals of the surfaces where the scene has them, else None.

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> s = OcclusionScene(np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 4.0]]), [cam], [Rigid3.identity()],
    ...                    [np.ones((3, 4), np.int32)], np.array([[True, False]]), np.array([1, 0], np.int32))
    >>> s.visible.shape, s.truth[s.visible[0]].tolist(), s.normals is None
    ((1, 2), [1], True)
    """

    points: np.ndarray
    cameras: list
    poses: list
    label_images: list
    visible: np.ndarray
    truth: np.ndarray
    normals: np.ndarray | None = None


def _in_image(camera: PinholeCamera, pose: Rigid3, points: np.ndarray) -> np.ndarray:
    p = pose.apply(points)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * p[:, 0] / p[:, 2] + camera.cx
        v = camera.fy * p[:, 1] / p[:, 2] + camera.cy
    return (p[:, 2] > 0) & (np.floor(u + 0.5) >= 0) & (np.floor(u + 0.5) < camera.width) \
        & (np.floor(v + 0.5) >= 0) & (np.floor(v + 0.5) < camera.height)


def random_board_scene(points_per_pixel: float = 2.0, *, wall_points: int = 60000,
                       wall_half_m: tuple[float, float] = (1.5, 1.5), wall_depth_m: float = 6.0,
                       seed: int = 0) -> OcclusionScene:
    """A 1 x 1 m board 3 m in front of a pinhole camera (f = 300 px, 320 x 240) sampled with
    uniformly random points (``points_per_pixel`` per pixel of its 100 x 100 px silhouette),
    in front of a wall of ``wall_points`` random points at ``wall_depth_m``. Label 1 on the
    board's exact silhouette, 0 elsewhere; truth 1 for the board, 0 for the wall.

    Examples
    --------
    >>> s = random_board_scene(1.0, wall_points=1000)
    >>> s.points.shape, int(s.truth.sum()), int(s.visible[0, 10000:].sum()) < 1000
    ((11000, 3), 10000, True)
    """
    cam = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=159.5, cy=119.5)
    rng = np.random.default_rng(seed)
    nb = int(round(points_per_pixel * 100 * 100))
    board = np.c_[rng.uniform(-0.5, 0.5, (nb, 2)), np.full(nb, 3.0)]
    wall = np.c_[rng.uniform(-wall_half_m[0], wall_half_m[0], wall_points),
                 rng.uniform(-wall_half_m[1], wall_half_m[1], wall_points), np.full(wall_points, wall_depth_m)]
    pts = np.r_[board, wall]
    truth = np.r_[np.ones(nb, np.int32), np.zeros(wall_points, np.int32)]
    # the board covers the pixels whose centre ray hits it: |x / z * 3| <= 0.5
    label = np.zeros((240, 320), np.int32)
    c = (np.arange(320) - cam.cx) / cam.fx * 3.0
    r = (np.arange(240) - cam.cy) / cam.fy * 3.0
    label[np.ix_(np.abs(r) <= 0.5, np.abs(c) <= 0.5)] = 1
    ray_hits_board = (np.abs(pts[:, 0] * 3.0 / pts[:, 2]) <= 0.5) & (np.abs(pts[:, 1] * 3.0 / pts[:, 2]) <= 0.5)
    visible = _in_image(cam, Rigid3.identity(), pts) & ((truth == 1) | ~ray_hits_board)
    return OcclusionScene(pts, [cam], [Rigid3.identity()], [label], visible[None], truth)


def _ray_box(origin: np.ndarray, direction: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Entry parameter t >= 0 of rays ``origin + t direction`` into the box, inf where they miss."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / direction
        t2 = (hi - origin) / direction
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where((tmax >= np.maximum(tmin, 0)), np.maximum(tmin, 0), np.inf)


def lidar_car_scene(*, lines: int = 32, azimuth_step_deg: float = 0.15, lidar_offset_m=(2.0, -0.4, 0.0),
                    seed: int = 0) -> OcclusionScene:
    """A lidar 2 m right of a camera (f = 500 px, 640 x 240, 1.6 m above the ground, looking
    along +z) scans ``lines`` lines from -12 to +4 degrees elevation: ground (y = 1.6), a car
    (2 x 1.5 x 4 m box, 8 to 12 m away) and a wall at 20 m. The label image paints the car's
    projected 2D box with class 1 (as KITTI masks painted from 2D boxes); truth 1 = car,
    0 = ground or wall. The lidar sees the car's right side, and wall and ground beside the car,
    that are hidden from the camera behind the car.

    Examples
    --------
    >>> s = lidar_car_scene(lines=8)
    >>> bool(s.truth.any()), bool((~s.visible[0] & (s.truth == 0)).any())
    (True, True)
    """
    cam = PinholeCamera(width=640, height=240, fx=500.0, fy=500.0, cx=319.5, cy=119.5)
    rng = np.random.default_rng(seed)
    origin = np.asarray(lidar_offset_m, dtype=np.float64)
    elev = np.deg2rad(np.linspace(-12.0, 4.0, lines))
    azim = np.deg2rad(np.arange(-40.0, 40.0, azimuth_step_deg))
    e, a = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)], -1).reshape(-1, 3)
    lo, hi = np.array([-1.0, 0.1, 8.0]), np.array([1.0, 1.6, 12.0])
    t_car = _ray_box(origin, d, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 1] > 1e-9, (1.6 - origin[1]) / d[:, 1], np.inf)
        t_wall = np.where(d[:, 2] > 1e-9, (20.0 - origin[2]) / d[:, 2], np.inf)
    t = np.minimum(np.minimum(t_car, t_ground), t_wall)
    keep = np.isfinite(t) & (t < 60)
    pts = origin + d[keep] * t[keep, None]
    pts = pts + rng.normal(0, 0.01, pts.shape)
    truth = (t_car[keep] <= np.minimum(t_ground, t_wall)[keep]).astype(np.int32)
    # camera at the origin: a point is hidden when the segment to it enters the car first
    dist = np.linalg.norm(pts, axis=1)
    hit = _ray_box(np.zeros(3), pts / dist[:, None], lo, hi)
    visible = _in_image(cam, Rigid3.identity(), pts) & (hit >= dist - 0.05)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv = cam.project(corners)
    label = np.zeros((240, 640), np.int32)
    c0, r0 = np.floor(uv.min(0) + 0.5).astype(int)
    c1, r1 = np.floor(uv.max(0) + 0.5).astype(int)
    label[max(r0, 0):r1 + 1, max(c0, 0):c1 + 1] = 1
    return OcclusionScene(pts, [cam], [Rigid3.identity()], [label], visible[None], truth)


def sfm_spheres_scene(points: int = 3000, *, views: int = 12, seed: int = 0) -> OcclusionScene:
    """A sparse SfM-like model: ``points`` random points on a unit sphere and a sphere of radius
    0.5 beside it (a fifth of the points), seen by a ring of ``views`` cameras (800 x 600,
    f = 700 px, 5 m from the centre). A point is observed by a camera (its track) when it faces
    the camera and the other sphere does not hide it. Label images are all 1; truth 1 for the
    big sphere, 0 for the small one.

    Examples
    --------
    >>> s = sfm_spheres_scene(500, views=4)
    >>> s.visible.shape, bool(0.2 < s.visible.mean() < 0.6)
    ((4, 500), True)
    """
    from crossdomain.geometry.poses import look_at

    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 0.0], [1.7, 0.0, 0.4]])
    radii = np.array([1.0, 0.5])
    which = (rng.random(points) < 0.2).astype(np.int64)
    n = rng.normal(size=(points, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pts = centres[which] + n * radii[which, None]
    cam = PinholeCamera(width=800, height=600, fx=700.0, fy=700.0, cx=399.5, cy=299.5)
    cams, poses, labels, vis = [], [], [], []
    for k in range(views):
        a = 2 * np.pi * k / views
        eye = np.array([5.0 * np.cos(a), 5.0 * np.sin(a), 1.0])
        pose = look_at(eye, np.array([0.4, 0.0, 0.1]))
        ray = eye - pts
        faces = (ray * n).sum(1) > 0
        other = 1 - which
        oc = centres[other]
        dist = np.linalg.norm(ray, axis=1)
        u = ray / dist[:, None]
        # ray-sphere intersection of p + t u with the other sphere, 0 < t < dist
        b = ((pts - oc) * u).sum(1)
        c = ((pts - oc) ** 2).sum(1) - radii[other] ** 2
        disc = b * b - c
        t = -b - np.sqrt(np.maximum(disc, 0))
        hidden = (disc > 0) & (t > 0) & (t < dist)
        cams.append(cam)
        poses.append(pose)
        labels.append(np.ones((600, 800), np.int32))
        vis.append(_in_image(cam, pose, pts) & faces & ~hidden)
    return OcclusionScene(pts, cams, poses, labels, np.array(vis), (1 - which).astype(np.int32))


def write_colmap_model(scene: OcclusionScene, folder, *, image_names=None, colors=None):
    """Write ``scene`` as a COLMAP sparse model (binary, through pycolmap): its cameras, poses
    and points, each point's track = the views that see it (``scene.visible``), with the 2D
    observations at the true projections (COLMAP's pixel convention). Returns the folder.

    ``image_names`` default to ``view000.png``, ...; ``colors`` (N, 3) uint8 to grey.

    Examples
    --------
    >>> import tempfile, pycolmap
    >>> s = sfm_spheres_scene(50, views=2)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     rec = pycolmap.Reconstruction(str(write_colmap_model(s, tmp)))
    >>> sorted(im.name for im in rec.images.values()), len(rec.points3D) == int(s.visible.any(0).sum())
    (['view000.png', 'view001.png'], True)
    """
    from pathlib import Path

    import pycolmap

    from crossdomain.geometry.convert import camera_to_colmap, rigid_to_colmap

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = list(image_names) if image_names is not None else [f"view{k:03d}.png" for k in range(len(scene.cameras))]
    rgb = np.full((len(scene.points), 3), 128, np.uint8) if colors is None else np.asarray(colors, np.uint8)
    rec = pycolmap.Reconstruction()
    observations = []
    for k, (cam, pose) in enumerate(zip(scene.cameras, scene.poses)):
        rec.add_camera_with_trivial_rig(camera_to_colmap(cam, camera_id=k + 1))
        rows = np.flatnonzero(scene.visible[k])
        uv = cam.project(pose.apply(scene.points[rows])) + 0.5
        image = pycolmap.Image(name=names[k], camera_id=k + 1, image_id=k + 1,
                               points2D=[pycolmap.Point2D(np.asarray(p, np.float64)) for p in uv])
        rec.add_image_with_trivial_frame(image, rigid_to_colmap(pose))
        observations.append(dict(zip(rows.tolist(), range(len(rows)))))
    for i in range(len(scene.points)):
        track = pycolmap.Track()
        for k, obs in enumerate(observations):
            if i in obs:
                track.add_element(k + 1, obs[i])
        if track.length():
            rec.add_point3D(scene.points[i], track, rgb[i])
    rec.write_binary(str(folder))
    return folder


def wall_on_ground_scene(ground_points: int = 60000, wall_points: int = 1500, *, seed: int = 0) -> OcclusionScene:
    """A 4 x 3 m wall (0.4 m thick, its front face sampled with ``wall_points`` random points)
    standing on the ground 10 m in front of a camera 1.7 m above the ground (f = 120 px,
    160 x 120, looking along +z; camera frame = world frame, y down), the ground sampled with
    ``ground_points`` random points from 2 to 30 m. The ground is seen at a grazing angle
    (many points per pixel far away) and meets the wall at a crease; the ground behind the wall
    is hidden. Label 1 where a pixel's centre ray hits the wall; truth 1 = wall, 0 = ground;
    ``normals`` the surfaces' (up for the ground, towards the camera for the wall).

    Examples
    --------
    >>> s = wall_on_ground_scene(6000, 300)
    >>> s.points.shape[1], int(s.truth.sum()), bool((~s.visible[0] & (s.truth == 0)).any())
    (3, 300, True)
    """
    cam = PinholeCamera(width=160, height=120, fx=120.0, fy=120.0, cx=79.5, cy=59.5)
    rng = np.random.default_rng(seed)
    ground_y, wall_z, half, top = 1.7, 10.0, 2.0, 1.7 - 3.0
    g = np.c_[rng.uniform(-8, 8, ground_points), np.full(ground_points, ground_y), rng.uniform(2, 30, ground_points)]
    g = g[~((np.abs(g[:, 0]) < half) & (g[:, 2] > wall_z) & (g[:, 2] < wall_z + 0.4))]  # under the wall
    w = np.c_[rng.uniform(-half, half, wall_points), rng.uniform(top, ground_y, wall_points),
              np.full(wall_points, wall_z)]
    pts = np.r_[g, w]
    truth = np.r_[np.zeros(len(g), np.int32), np.ones(len(w), np.int32)]
    normals = np.r_[np.tile([0.0, -1.0, 0.0], (len(g), 1)), np.tile([0.0, 0.0, -1.0], (len(w), 1))]
    # a ground point behind the wall is hidden when its ray crosses the wall's face
    with np.errstate(divide="ignore", invalid="ignore"):
        at_wall = pts[:, :2] * (wall_z / pts[:, 2:3])
    hidden = (truth == 0) & (pts[:, 2] > wall_z) & (np.abs(at_wall[:, 0]) <= half) & (at_wall[:, 1] >= top) \
        & (at_wall[:, 1] <= ground_y)
    visible = _in_image(cam, Rigid3.identity(), pts) & ~hidden
    cols = (np.arange(160) - cam.cx) / cam.fx * wall_z
    rows = (np.arange(120) - cam.cy) / cam.fy * wall_z
    label = np.zeros((120, 160), np.int32)
    label[np.ix_((rows >= top) & (rows <= ground_y), np.abs(cols) <= half)] = 1
    return OcclusionScene(pts, [cam], [Rigid3.identity()], [label], visible[None], truth, normals)
