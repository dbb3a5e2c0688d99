"""A synthetic RGB-D room with ground truth: floor, walls, a table and boxes seen by a depth camera.

The room is the inside of an axis-aligned box (floor at z = 0, z up, metres); the table (top and
four legs) and the boxes are solid axis-aligned boxes. Frames are rendered by casting one ray per
pixel through the camera (:meth:`PinholeCamera.unproject` of the pixel centres) against those
boxes, so depth is exact at any resolution: a z-buffer of sampled surfaces would need a sample per
pixel at the nearest range (17 M points for a 1 Mpx frame) and leaves splat terraces in depth.
The scene cloud of several frames is fused with :meth:`RoomScene.fused_cloud`, and renders of a
cloud from other viewpoints go through :mod:`crossdomain.geometry.render`.

Depth follows the sensor convention of :mod:`crossdomain.io.rgbd` (float32 metres, 0 = invalid:
beyond ``max_range_m``). Optional sensor effects: Kinect-like axial noise ``sigma(z) = 0.0012 +
0.0019 (z - 0.4)^2`` metres (Nguyen, Izadi, Lovell 2012) times ``depth_noise_scale``, and
"flying pixels" (a fraction of valid pixels whose depth is scaled by a random factor in
[0.6, 1.4]); their ground truth stays the surface they belong to.

Classes (:data:`ROOM_CLASSES`): background (ceiling), floor, wall, table, box; every object has
its own instance id (:attr:`RoomScene.instance_names`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.poses import look_at
from crossdomain.io.rgbd import RGBDFrame

ROOM_CLASSES = ClassMap(
    ("background", "floor", "wall", "table", "box"),
    colors=[[90, 90, 90], [140, 86, 75], [31, 119, 180], [44, 160, 44], [255, 127, 14]],
)
BACKGROUND, FLOOR, WALL, TABLE, BOX = range(5)

_WOOD = np.array([0.55, 0.38, 0.22])
_PAINT = np.array([0.80, 0.82, 0.86])
_CEILING = np.array([0.93, 0.93, 0.92])
_TABLE = np.array([0.20, 0.42, 0.30])
_BOX_COLORS = np.array([[0.85, 0.45, 0.12], [0.85, 0.45, 0.12], [0.65, 0.15, 0.55], [0.80, 0.75, 0.15],
                        [0.15, 0.45, 0.80]])


@dataclass(frozen=True)
class RoomConfig:
    """Geometry, camera and sensor effects of the synthetic room (metres, pixels).

    The default boxes: box 0 on the floor in front of box 1, which stands farther back on the
    floor and is partly hidden by it (same colour: they touch in the image and differ in depth
    only), and box 2 on the table.

    Examples
    --------
    >>> cfg = RoomConfig(image_width=8, image_height=6, focal_px=6.0)
    >>> cfg.camera().K.tolist()
    [[6.0, 0.0, 3.5], [0.0, 6.0, 2.5], [0.0, 0.0, 1.0]]
    >>> RoomConfig(focal_px=0)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: focal_px: expected a value > 0, got 0
    """

    room_size_m: tuple[float, float, float] = (5.0, 4.5, 2.6)
    table_center_xy_m: tuple[float, float] = (3.3, 3.2)
    table_size_m: tuple[float, float] = (1.4, 0.8)
    table_height_m: float = 0.75
    table_top_thickness_m: float = 0.04
    table_leg_width_m: float = 0.05
    boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
        ((2.0, 2.0, 0.35), (0.5, 0.5, 0.7)),
        ((1.95, 3.3, 0.35), (0.6, 0.45, 0.7)),
        ((3.1, 3.15, 0.91), (0.3, 0.3, 0.24)),
    )
    image_width: int = 160
    image_height: int = 120
    focal_px: float = 130.0
    eyes_m: tuple[tuple[float, float, float], ...] = ((2.4, 0.35, 1.4),)
    targets_m: tuple[tuple[float, float, float], ...] = ((2.4, 3.0, 0.5),)
    max_range_m: float = 8.0
    depth_noise_scale: float = 0.0
    flying_pixel_fraction: float = 0.0
    color_noise: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.room_size_m) != 3 or min(self.room_size_m) <= 0:
            raise ValidationError(f"room_size_m: expected three sizes > 0, got {self.room_size_m}")
        if len(self.eyes_m) != len(self.targets_m) or not self.eyes_m:
            raise ValidationError(f"eyes_m, targets_m: expected as many targets as eyes (at least one), got "
                                  f"{len(self.eyes_m)} and {len(self.targets_m)}")
        for name in ("focal_px", "max_range_m", "table_height_m"):
            if not getattr(self, name) > 0:
                raise ValidationError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        if self.depth_noise_scale < 0 or not 0 <= self.flying_pixel_fraction <= 1 or self.color_noise < 0:
            raise ValidationError("depth_noise_scale, color_noise: expected >= 0; flying_pixel_fraction: in [0, 1]")

    def camera(self) -> PinholeCamera:
        """The depth camera: ``focal_px`` focal length, principal point at the image centre."""
        return PinholeCamera(width=self.image_width, height=self.image_height, fx=self.focal_px, fy=self.focal_px,
                             cx=(self.image_width - 1) / 2, cy=(self.image_height - 1) / 2)


@dataclass(frozen=True)
class _Solid:
    lo: np.ndarray
    hi: np.ndarray
    label: int
    instance: int
    albedo: np.ndarray


@dataclass(eq=False)
class RoomView:
    """One rendered RGB-D frame of the room with its ground truth.

    Attributes
    ----------
    name : frame name (``frame_000``, ...).
    frame : RGBDFrame, colour (H, W, 3) uint8 RGB and depth (H, W) float32 metres (0 = invalid).
    cam_from_world : Rigid3 pose of the camera.
    labels : (H, W) int32 class of :data:`ROOM_CLASSES` per pixel, -1 where depth is invalid.
    instances : (H, W) int32 object id per pixel (see :attr:`RoomScene.instance_names`), -1
        where depth is invalid.

    Examples
    --------
    >>> cfg = RoomConfig(image_width=8, image_height=6, focal_px=6.0)
    >>> view = render_room(cfg, cfg.camera(), look_at((2.5, 0.5, 1.3), (2.5, 4.0, 1.3)), name="frame_000")
    >>> view.name, view.labels.shape, view.frame.color.dtype
    ('frame_000', (6, 8), dtype('uint8'))
    >>> view.cloud()
    PointCloud(48 points; row: int32, col: int32, colors: uint8[3], labels: int32, instance: int32)
    """

    name: str
    frame: RGBDFrame
    cam_from_world: Rigid3
    labels: np.ndarray
    instances: np.ndarray

    def cloud(self) -> PointCloud:
        """The frame's valid pixels in the camera frame (``RGBDFrame.to_cloud``) with the ground
        truth as ``labels`` and ``instance`` fields."""
        cloud = self.frame.to_cloud()
        rows, cols = cloud.fields["row"], cloud.fields["col"]
        cloud.set_field("labels", self.labels[rows, cols])
        cloud.set_field("instance", self.instances[rows, cols])
        return cloud


@dataclass(eq=False)
class RoomScene:
    """The rendered frames of the room, its class map and the name of every instance id.

    Examples
    --------
    >>> scene = make_room_scene(RoomConfig(image_width=8, image_height=6, focal_px=6.0))
    >>> len(scene.views), scene.instance_names[:3], scene.class_map.names[3]
    (1, ('floor', 'ceiling', 'wall_x0'), 'table')
    >>> scene.fused_cloud()
    PointCloud(48 points; row: int32, col: int32, colors: uint8[3], labels: int32, instance: int32, view: int32)
    """

    views: list[RoomView]
    instance_names: tuple[str, ...]
    class_map: ClassMap = ROOM_CLASSES
    config: RoomConfig = field(default_factory=RoomConfig)

    def fused_cloud(self) -> PointCloud:
        """Every view's cloud moved into the world frame and stacked (``labels``, ``instance``,
        ``colors``, and ``view`` (N,) int32, the index of the frame each point comes from)."""
        clouds = []
        for i, view in enumerate(self.views):
            c = view.cloud()
            world = view.cam_from_world.inverse().apply(c.xyz)
            fields = {k: v for k, v in c.fields.items()}
            fields["view"] = np.full(len(c), i, np.int32)
            clouds.append(PointCloud(world, fields))
        return PointCloud.concatenate(clouds)


def room_solids(config: RoomConfig) -> tuple[list[_Solid], tuple[str, ...]]:
    """The solid boxes of the room (table top, legs, boxes) and the names of all instance ids.

    Instance ids: 0 floor, 1 ceiling, 2..5 walls (x = 0, x = max, y = 0, y = max), 6 table (top
    and legs are one object), then one per box.

    Examples
    --------
    >>> solids, names = room_solids(RoomConfig())
    >>> len(solids), names[6:]       # table top + 4 legs + 3 boxes; the instances from 6 on
    (8, ('table', 'box_0', 'box_1', 'box_2'))
    >>> ROOM_CLASSES.names[solids[0].label], solids[-1].instance
    ('table', 9)
    """
    names = ["floor", "ceiling", "wall_x0", "wall_x1", "wall_y0", "wall_y1", "table"]
    solids = []
    cx, cy = config.table_center_xy_m
    sx, sy = config.table_size_m
    top = config.table_height_m
    th = config.table_top_thickness_m
    solids.append(_Solid(np.array([cx - sx / 2, cy - sy / 2, top - th]), np.array([cx + sx / 2, cy + sy / 2, top]),
                         TABLE, 6, _TABLE))
    w = config.table_leg_width_m
    for lx in (cx - sx / 2 + 0.05, cx + sx / 2 - 0.05 - w):
        for ly in (cy - sy / 2 + 0.05, cy + sy / 2 - 0.05 - w):
            solids.append(_Solid(np.array([lx, ly, 0.0]), np.array([lx + w, ly + w, top - th]), TABLE, 6, _TABLE))
    for k, (center, size) in enumerate(config.boxes):
        c, s = np.asarray(center, dtype=np.float64), np.asarray(size, dtype=np.float64)
        if c.shape != (3,) or s.shape != (3,) or (s <= 0).any():
            raise ValidationError(f"boxes[{k}]: expected ((x, y, z) centre, (sx, sy, sz) sizes > 0), got {(center, size)}")
        solids.append(_Solid(c - s / 2, c + s / 2, BOX, 7 + k, _BOX_COLORS[k % len(_BOX_COLORS)]))
        names.append(f"box_{k}")
    return solids, tuple(names)


def _hash_noise(points: np.ndarray, cell_m: float) -> np.ndarray:
    """(N,) deterministic noise in [-1, 1] per cubic cell of ``cell_m`` (texture that does not
    depend on the image resolution)."""
    c = np.floor(points / cell_m).astype(np.int64)
    h = (c[:, 0] * 73856093) ^ (c[:, 1] * 19349663) ^ (c[:, 2] * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h & 0xFFFF) / 32767.5 - 1.0).astype(np.float64)


def _albedo(points: np.ndarray, normals: np.ndarray, labels: np.ndarray, base: np.ndarray) -> np.ndarray:
    """(N, 3) albedo in [0, 1]: base colour with wood planks on the floor and speckle elsewhere."""
    noise = _hash_noise(points, 0.02)
    out = base * (1.0 + 0.08 * noise)[:, None]
    floor = labels == FLOOR
    if floor.any():
        plank = np.floor(points[floor, 0] / 0.18)
        out[floor] *= (0.88 + 0.12 * ((plank % 3) / 2.0))[:, None]
    return np.clip(out, 0.0, 1.0)


def _shade(albedo: np.ndarray, normals: np.ndarray) -> np.ndarray:
    light = np.array([0.3, -0.5, 0.81])
    light /= np.linalg.norm(light)
    lambert = np.clip(np.abs(normals @ light), 0.0, 1.0)
    return albedo * (0.55 + 0.45 * lambert)[:, None]


def render_room(config: RoomConfig, camera: PinholeCamera, cam_from_world: Rigid3, *, name: str = "frame",
                rng: np.random.Generator | None = None) -> RoomView:
    """Ray-cast one RGB-D frame of the room (see the module docstring).

    Parameters
    ----------
    config : the room.
    camera : PinholeCamera of the frame (distortion allowed: rays come from ``unproject``).
    cam_from_world : Rigid3, world -> camera; the camera must be inside the room.
    name : the view's name.
    rng : noise source (``default_rng(config.seed)`` when None).

    Returns
    -------
    RoomView

    Examples
    --------
    >>> cfg = RoomConfig(image_width=8, image_height=6, focal_px=6.0)
    >>> view = render_room(cfg, cfg.camera(), look_at((2.5, 0.5, 1.3), (2.5, 4.0, 1.3)))
    >>> view.frame.depth.shape, bool((view.frame.depth > 0).all()), sorted(set(view.labels.ravel().tolist()))
    ((6, 8), True, [0, 1, 2, 3, 4])
    """
    rng = np.random.default_rng(config.seed) if rng is None else rng
    room = np.asarray(config.room_size_m, dtype=np.float64)
    world_from_cam = cam_from_world.inverse()
    eye = world_from_cam.translation
    if (eye <= 0).any() or (eye >= room).any():
        raise ValidationError(f"cam_from_world: the camera centre {eye.round(3).tolist()} is outside the room "
                              f"[0, {room.tolist()}]")
    h, w = camera.height, camera.width
    rows, cols = np.mgrid[0:h, 0:w]
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float64)
    rays_cam = camera.unproject(pixels, np.ones(h * w))           # z = 1: the ray parameter is depth
    rays = rays_cam @ world_from_cam.rotation.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / rays
        # the room: the ray leaves the inside of [0, room] at the smallest positive exit
        t_walls = np.where(rays > 0, (room - eye) * inv, np.where(rays < 0, -eye * inv, np.inf))
    axis = np.argmin(t_walls, axis=1)
    t = t_walls[np.arange(h * w), axis]
    sign = np.sign(rays[np.arange(h * w), axis])
    labels = np.where(axis == 2, np.where(sign < 0, FLOOR, BACKGROUND), WALL).astype(np.int32)
    instances = np.select([axis == 2, axis == 0], [np.where(sign < 0, 0, 1), np.where(sign < 0, 2, 3)],
                          np.where(sign < 0, 4, 5)).astype(np.int32)
    normals = np.zeros((h * w, 3))
    normals[np.arange(h * w), axis] = -sign
    base = np.where((labels == FLOOR)[:, None], _WOOD, np.where((labels == WALL)[:, None], _PAINT, _CEILING))
    solids, names = room_solids(config)
    for s in solids:
        with np.errstate(invalid="ignore"):
            t1, t2 = (s.lo - eye) * inv, (s.hi - eye) * inv
        # rays parallel to a slab: always inside it (-inf, inf) or never (inf, inf: no entry)
        inside = (eye >= s.lo) & (eye <= s.hi)
        t1 = np.where(rays == 0, np.where(inside, -np.inf, np.inf), t1)
        t2 = np.where(rays == 0, np.inf, t2)
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        entry_axis = np.argmax(near, axis=1)
        t_in = near[np.arange(h * w), entry_axis]
        hit = (t_in <= far.min(axis=1)) & (t_in > 0) & (t_in < t)
        if not hit.any():
            continue
        t[hit] = t_in[hit]
        labels[hit], instances[hit] = s.label, s.instance
        normals[hit] = 0.0
        normals[hit, entry_axis[hit]] = -np.sign(rays[hit, entry_axis[hit]])
        base[hit] = s.albedo
    points = eye + t[:, None] * rays
    rgb = _shade(_albedo(points, normals, labels, base), normals) * 255.0
    if config.color_noise > 0:
        rgb = rgb + rng.normal(0.0, config.color_noise, rgb.shape)
    color = np.clip(np.rint(rgb), 0, 255).astype(np.uint8).reshape(h, w, 3)
    depth = t.copy()
    if config.depth_noise_scale > 0:
        sigma = 0.0012 + 0.0019 * (depth - 0.4) ** 2
        depth = depth + config.depth_noise_scale * sigma * rng.standard_normal(depth.shape)
    if config.flying_pixel_fraction > 0:
        flying = rng.random(depth.shape) < config.flying_pixel_fraction
        depth[flying] *= rng.uniform(0.6, 1.4, int(flying.sum()))
    valid = (depth > 0) & (t <= config.max_range_m)
    depth = np.where(valid, depth, 0.0).astype(np.float32).reshape(h, w)
    labels = np.where(valid, labels, -1).reshape(h, w).astype(np.int32)
    instances = np.where(valid, instances, -1).reshape(h, w).astype(np.int32)
    frame = RGBDFrame(color=color, depth=depth, camera=camera)
    return RoomView(name=name, frame=frame, cam_from_world=cam_from_world, labels=labels, instances=instances)


def make_room_scene(config: RoomConfig | None = None) -> RoomScene:
    """Render one frame per eye / target pair of the config.

    Examples
    --------
    >>> scene = make_room_scene()
    >>> view = scene.views[0]
    >>> view.frame.color.shape, sorted(set(view.labels.ravel().tolist()))
    ((120, 160, 3), [1, 2, 3, 4])
    >>> [scene.instance_names[i] for i in sorted(set(view.instances.ravel().tolist()))]
    ['floor', 'wall_x0', 'wall_x1', 'wall_y1', 'table', 'box_0', 'box_1', 'box_2']
    """
    cfg = RoomConfig() if config is None else config
    rng = np.random.default_rng(cfg.seed)
    camera = cfg.camera()
    _, names = room_solids(cfg)
    views = [render_room(cfg, camera, look_at(eye, target), name=f"frame_{i:03d}", rng=rng)
             for i, (eye, target) in enumerate(zip(cfg.eyes_m, cfg.targets_m))]
    return RoomScene(views=views, instance_names=names, class_map=ROOM_CLASSES, config=cfg)


#: Dataset layouts :func:`write_room_frames` writes (and ``crossdomain prelabel-rgbd`` reads).
LAYOUTS = {
    "plain": "color/NAME.png + depth/NAME.png (millimetres) + camera.json",
    "tum": "rgb/T.png + depth/T'.png (depth x 5000), rgb.txt / depth.txt lists, T' = T + 0.01 s",
    "sunrgbd": "NAME/image/NAME.png + NAME/depth/NAME.png (SUN encoding) + NAME/intrinsics.txt",
    "nyu": "r-T-N.ppm + d-T'-N.pgm (raw Kinect disparity, little-endian), T' = T + 0.01 s",
}


def write_room_frames(scene: RoomScene, folder: str | os.PathLike, *, format: str = "plain",
                      start_time_s: float = 1305031102.0, frame_period_s: float = 1 / 30) -> list[str]:
    """Write the scene's frames in a dataset's folder layout (:data:`LAYOUTS`); returns the frame names.

    NYU raw frames are written with the depth as the colour camera sees it (the synthetic
    camera is registered), so they read back with ``registered=False`` but aligned colours.

    Examples
    --------
    >>> import tempfile
    >>> scene = make_room_scene(RoomConfig(image_width=8, image_height=6, focal_px=6.0))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     names = write_room_frames(scene, tmp)
    ...     files = sorted(p.relative_to(tmp).as_posix() for p in Path(tmp).rglob("*") if p.is_file())
    >>> names, files
    (['frame_000'], ['camera.json', 'color/frame_000.png', 'depth/frame_000.png'])
    """
    from crossdomain.io.cameras import write_camera
    from crossdomain.io.rgbd import FORMATS, write_rgbd

    if format not in FORMATS:
        raise ValidationError(f"format {format!r}: expected one of {list(FORMATS)}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    names = []
    rgb_lines, depth_lines = ["# color images"], ["# depth maps"]
    for i, view in enumerate(scene.views):
        stamp = start_time_s + i * frame_period_s
        if format == "plain":
            (root / "color").mkdir(exist_ok=True)
            (root / "depth").mkdir(exist_ok=True)
            write_rgbd(view.frame, root / "color" / f"{view.name}.png", root / "depth" / f"{view.name}.png")
            write_camera(root / "camera.json", view.frame.camera)
            names.append(view.name)
        elif format == "tum":
            (root / "rgb").mkdir(exist_ok=True)
            (root / "depth").mkdir(exist_ok=True)
            c, d = f"rgb/{stamp:.6f}.png", f"depth/{stamp + 0.01:.6f}.png"
            write_rgbd(view.frame, root / c, root / d, format="tum")
            rgb_lines.append(f"{stamp:.6f} {c}")
            depth_lines.append(f"{stamp + 0.01:.6f} {d}")
            names.append(f"{stamp:.6f}")
        elif format == "sunrgbd":
            frame_dir = root / view.name
            (frame_dir / "image").mkdir(parents=True, exist_ok=True)
            (frame_dir / "depth").mkdir(exist_ok=True)
            write_rgbd(view.frame, frame_dir / "image" / f"{view.name}.png", frame_dir / "depth" / f"{view.name}.png",
                       format="sunrgbd")
            np.savetxt(frame_dir / "intrinsics.txt", view.frame.camera.K, fmt="%.6f")
            names.append(view.name)
        else:
            c, d = f"r-{stamp:.6f}-{i}.ppm", f"d-{stamp + 0.01:.6f}-{i}.pgm"
            write_rgbd(view.frame, root / c, root / d, format="nyu")
            names.append(Path(c).stem)
    if format == "tum":
        (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
        (root / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    return names
