"""A parametric bridge seen by a camera mounted on a laser scanner, with ground truth.

The scene follows the setting of Martens, Blut, Blankenbach (cross-domain matching for semantic
point cloud segmentation): a TLS-like cloud of a small road bridge — deck slab, two abutments,
round columns, railings — standing on ground with vegetation-like clutter, and photos taken
from the scan positions. Photos and ground-truth masks are ray cast from the analytic surfaces
the cloud samples (:mod:`crossdomain.synthetic.raycast`): each pixel shows the surface its
centre ray meets first, in the colour of that surface's nearest cloud sample (so photos and
cloud agree), and its mask holds that surface's class, which is what an ideal 2D segmenter
gives (silhouettes exactly where the surfaces end, no holes where the sample is thin).
Vegetation clumps are opaque balls. :meth:`BridgeScene.visible` is the exact visibility of
the points in a view.

Cameras stand on one side of the bridge and below the deck, so the top of the deck and the far
side of the columns are seen by no photo: label transfer leaves them unlabelled and refinement
has something to recover.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.poses import look_at
from crossdomain.synthetic import surfaces
from crossdomain.synthetic.raycast import Ball, Cylinder, Rectangle, first_hits, visible_points

#: Classes of the bridge scene. LAS codes: 17 is ASPRS "bridge deck"; 64.. are user-definable.
BRIDGE_CLASSES = ClassMap(
    ("background", "abutment", "deck", "railing", "column"),
    colors=[[110, 110, 110], [214, 39, 40], [31, 119, 180], [255, 127, 14], [44, 160, 44]],
    asprs_codes=(1, 64, 17, 65, 66),
)

BACKGROUND, ABUTMENT, DECK, RAILING, COLUMN = range(5)

# base albedo (RGB, 0..1) per material
_ASPHALT = np.array([0.33, 0.32, 0.30])
_GRASS = np.array([0.35, 0.45, 0.22])
_CONCRETE = np.array([0.72, 0.70, 0.66])
_DECK = np.array([0.62, 0.63, 0.66])
_STEEL = np.array([0.20, 0.35, 0.30])
_LEAVES = np.array([0.18, 0.42, 0.12])
_SKY_TOP = np.array([120, 160, 215], dtype=np.float64)
_SKY_BOTTOM = np.array([205, 220, 235], dtype=np.float64)


@dataclass(frozen=True)
class BridgeSceneConfig:
    """Size, sampling and cameras of the synthetic bridge (metres, pixels).

    Examples
    --------
    >>> BridgeSceneConfig(span_m=12.0).span_m, BridgeSceneConfig().image_width
    (12.0, 320)
    >>> BridgeSceneConfig(span_m=0)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: span_m: expected a value > 0, got 0
    """

    span_m: float = 24.0
    width_m: float = 7.0
    clearance_m: float = 4.5
    deck_thickness_m: float = 0.8
    column_radius_m: float = 0.45
    railing_height_m: float = 1.0
    railing_post_spacing_m: float = 2.0
    ground_extent_m: tuple[float, float] = (44.0, 30.0)
    density_per_m2: float = 120.0
    vegetation_clumps: int = 30
    vegetation_points: int = 1200
    noise_m: float = 0.003
    grass_roughness_m: float = 0.025
    image_width: int = 320
    image_height: int = 240
    focal_px: float = 230.0
    scan_positions_xy: tuple[tuple[float, float], ...] = ((-9.0, -11.0), (0.0, -12.5), (9.0, -11.0), (0.0, -3.0))
    camera_height_m: float = 1.7
    yaw_offsets_deg: tuple[float, ...] = (-28.0, 0.0, 28.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("span_m", "width_m", "clearance_m", "deck_thickness_m", "density_per_m2", "focal_px"):
            if not getattr(self, name) > 0:
                raise ValidationError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        if not self.scan_positions_xy:
            raise ValidationError("scan_positions_xy: expected at least one scan position")


@dataclass(eq=False)
class SyntheticView:
    """One photo of a synthetic scene: image (H, W, 3) uint8 RGB and its ground-truth mask (H, W) int32.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> view = SyntheticView("scan00_cam00", cam, Rigid3.identity(), np.zeros((3, 4, 3), np.uint8),
    ...                      np.full((3, 4), DECK, np.int32), scan_index=0)
    >>> view.name, view.image.shape, BRIDGE_CLASSES.names[view.mask[0, 0]]
    ('scan00_cam00', (3, 4, 3), 'deck')
    """

    name: str
    camera: PinholeCamera
    cam_from_world: Rigid3
    image: np.ndarray
    mask: np.ndarray
    scan_index: int


@dataclass(eq=False)
class BridgeScene:
    """The synthetic bridge: cloud with ``colors``, ``normals`` and ground-truth ``labels``, and its views.

    ``shapes`` are the analytic surfaces the cloud samples (:mod:`crossdomain.synthetic.raycast`),
    ``shape_surface`` (S,) and ``point_surface`` (N,) int64 the surface each shape and each point
    belongs to (the road and the grass are one ground surface); :meth:`visible` uses them.

    Examples
    --------
    A small bridge seen by one 32 x 24 px camera:

    >>> cfg = BridgeSceneConfig(span_m=8.0, width_m=3.0, ground_extent_m=(12.0, 10.0), density_per_m2=2,
    ...                         vegetation_clumps=0, image_width=32, image_height=24, focal_px=23.0,
    ...                         scan_positions_xy=((0.0, -6.0),), yaw_offsets_deg=(0.0,))
    >>> scene = make_bridge_scene(cfg)
    >>> len(scene.cloud), sorted(scene.cloud.fields), len(scene.views), scene.views[0].image.shape
    (695, ['colors', 'labels', 'normals'], 1, (24, 32, 3))
    >>> scene.point_surface.shape, scene.class_map.names[2]
    ((695,), 'deck')
    """

    cloud: PointCloud
    views: list[SyntheticView] = field(default_factory=list)
    class_map: ClassMap = BRIDGE_CLASSES
    config: BridgeSceneConfig = BridgeSceneConfig()
    shapes: list = field(default_factory=list)
    shape_surface: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    point_surface: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def visible(self, view: int, *, tol_m: float = 0.1) -> np.ndarray:
        """(N,) bool: the points view ``view`` really sees (exact ray casting of the shapes,
        :func:`~crossdomain.synthetic.raycast.visible_points`): the truth a visibility rule
        estimates."""
        v = self.views[view]
        return visible_points(v.camera, v.cam_from_world, self.cloud.xyz, self.point_surface, self.shapes,
                              self.shape_surface, tol_m=tol_m)


def _bridge_geometry(cfg: BridgeSceneConfig, rng: np.random.Generator):
    """List of (points, normals, label, material, shapes) parts: the samples of each part and the
    analytic shapes (:mod:`crossdomain.synthetic.raycast`) they lie on."""
    rho = cfg.density_per_m2
    half_l, half_w = cfg.span_m / 2, cfg.width_m / 2
    z0, t = cfg.clearance_m, cfg.deck_thickness_m
    parts = []
    # deck slab: a box; its ends rest on the abutments (no faces there)
    deck = dict(center=(0, 0, z0 + t / 2), size=(cfg.span_m, cfg.width_m, t), faces="yYzZ")
    p, n = surfaces.box(**deck, density_per_m2=rho, rng=rng)
    parts.append((p, n, DECK, "deck", _faces(**deck)))
    # abutments: walls under the deck ends, front faces towards mid-span, and side faces
    wall_t = 1.2
    for sgn in (-1, 1):
        cx = sgn * (half_l + wall_t / 2)
        wall = dict(center=(cx, 0, z0 / 2), size=(wall_t, cfg.width_m + 1.0, z0), faces=("X" if sgn < 0 else "x") + "yY")
        p, n = surfaces.box(**wall, density_per_m2=rho, rng=rng)
        parts.append((p, n, ABUTMENT, "concrete", _faces(**wall)))
    # round columns under mid-span
    for y in (-half_w / 2, half_w / 2):
        p, n = surfaces.cylinder((0, y, 0), (0, 0, z0), cfg.column_radius_m, density_per_m2=rho * 2, rng=rng)
        parts.append((p, n, COLUMN, "concrete", [Cylinder((0, y, 0), (0, 0, z0), cfg.column_radius_m)]))
    # railing on both deck edges: square posts and two round rails
    top = z0 + t
    xs = np.arange(-half_l + 0.3, half_l - 0.29, cfg.railing_post_spacing_m)
    for y in (-half_w + 0.15, half_w - 0.15):
        for x in xs:
            post = dict(center=(x, y, top + cfg.railing_height_m / 2), size=(0.08, 0.08, cfg.railing_height_m),
                        faces="xXyY")
            p, n = surfaces.box(**post, density_per_m2=rho * 6, rng=rng)
            parts.append((p, n, RAILING, "steel", _faces(**post)))
        for h in (cfg.railing_height_m, cfg.railing_height_m * 0.5):
            p, n = surfaces.cylinder((-half_l, y, top + h), (cfg.span_m, 0, 0), 0.035, density_per_m2=rho * 6, rng=rng)
            parts.append((p, n, RAILING, "steel", [Cylinder((-half_l, y, top + h), (cfg.span_m, 0, 0), 0.035)]))
    # ground: asphalt road under and along the bridge axis, grass elsewhere
    gx, gy = cfg.ground_extent_m
    ground = ((-gx / 2, -gy / 2, 0), (gx, 0, 0), (0, gy, 0))
    p, n = surfaces.rectangle(*ground, density_per_m2=rho, rng=rng)
    # (no point under the abutments; no camera sees the ground there, so the ground shape keeps it)
    under_abutment = (np.abs(p[:, 0]) > half_l) & (np.abs(p[:, 0]) < half_l + wall_t) & (np.abs(p[:, 1]) < half_w + 0.5)
    p, n = p[~under_abutment], n[~under_abutment]
    road = np.abs(p[:, 1] - 0.0) < 2.5
    parts.append((p[road], n[road], BACKGROUND, "asphalt", [Rectangle(*ground)]))
    parts.append((p[~road], n[~road], BACKGROUND, "grass", []))  # no shapes: lies on the previous part's
    # vegetation clumps on the grass, away from the bridge
    for _ in range(cfg.vegetation_clumps):
        while True:
            c = np.array([rng.uniform(-gx / 2 + 2, gx / 2 - 2), rng.uniform(-gy / 2 + 2, gy / 2 - 2), 0.0])
            if abs(c[1]) > half_w + 2.5 and abs(c[1] + 11) > 2.5:
                break
        r = rng.uniform(0.6, 1.4)
        c[2] = r * 0.8
        p, n = surfaces.blob(c, r, count=cfg.vegetation_points, rng=rng)
        parts.append((p, n, BACKGROUND, "leaves", [Ball(tuple(c), r)]))  # a clump is opaque
    return parts


def _faces(*, center, size, faces) -> list[Rectangle]:
    return [Rectangle(*(tuple(map(float, a)) for a in face)) for face in surfaces.box_faces(center, size, faces=faces)]


def _albedo(points: np.ndarray, material: str, rng: np.random.Generator) -> np.ndarray:
    """(M, 3) float albedo with a material-specific texture."""
    m = len(points)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    grain = rng.normal(0, 1, m)
    if material == "asphalt":
        base, tex = _ASPHALT, 0.06 * grain
        lane = (np.abs(np.abs(y) - 2.3) < 0.08)
        out = np.clip(base[None] + tex[:, None], 0, 1)
        out[lane] = [0.9, 0.9, 0.85]
        return out
    if material == "grass":
        return np.clip(_GRASS[None] + (0.08 * grain + 0.05 * np.sin(0.7 * x) * np.cos(0.9 * y))[:, None], 0, 1)
    if material == "leaves":
        return np.clip(_LEAVES[None] * (1 + 0.45 * grain)[:, None], 0, 1)
    if material == "steel":
        return np.clip(_STEEL[None] + 0.03 * grain[:, None], 0, 1)
    if material == "deck":
        return np.clip(_DECK[None] + (0.03 * grain + 0.04 * np.sin(1.3 * x))[:, None], 0, 1)
    # concrete: formwork boards (horizontal stripes every 0.5 m) and speckle
    stripes = 0.05 * (np.floor(z / 0.5) % 2)
    return np.clip(_CONCRETE[None] + (0.04 * grain - stripes)[:, None], 0, 1)


def _shade(albedo: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Lambert shading under a sun from the south-east, plus ambient sky light; uint8 RGB."""
    sun = np.array([0.4, -0.6, 0.7])
    sun /= np.linalg.norm(sun)
    lambert = np.clip(np.abs(normals @ sun), 0, 1)  # two-sided: thin parts have no inside
    light = 0.45 + 0.55 * lambert
    return np.clip(albedo * light[:, None] * 255, 0, 255).astype(np.uint8)


class _Photographer:
    """Renders a view by ray casting the parts' shapes: each pixel takes the label of the shape its
    centre ray meets first and the colour of the cloud's sample of that part nearest to the hit
    (so photos and cloud agree), sky where it meets nothing."""

    def __init__(self, parts, xyz: np.ndarray, colors: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        self.shapes, shape_surface, shape_label, point_surface = [], [], [], []
        surface = -1
        for p, _, label, _, shapes in parts:
            surface += bool(shapes)  # a part without shapes lies on the previous part's
            self.shapes += shapes
            shape_surface += [surface] * len(shapes)
            shape_label += [label] * len(shapes)
            point_surface.append(np.full(len(p), surface))
        self.shape_surface = np.array(shape_surface, np.int64)
        self.shape_label = np.array(shape_label, np.int32)
        self.point_surface = np.concatenate(point_surface)
        # one tree over (x, y, z, surface * far): the nearest sample is always one of the hit surface
        self._far = 1e4 * (1.0 + np.abs(xyz).max())
        self._tree = cKDTree(np.column_stack([xyz, self.point_surface * self._far]))
        self._colors = colors

    def render(self, camera: PinholeCamera, cam_from_world: Rigid3):
        """(image (H, W, 3) uint8, mask (H, W) int32) of one view."""
        depth, which = first_hits(camera, cam_from_world, self.shapes)
        hit = which >= 0
        rows, cols = np.nonzero(hit)
        rays = camera.unproject(np.column_stack([cols, rows]).astype(np.float64), depth[hit])
        points = cam_from_world.inverse().apply(rays)
        _, nearest = self._tree.query(np.column_stack([points, self.shape_surface[which[hit]] * self._far]))
        image = _sky(camera.height, camera.width).copy()
        image[hit] = self._colors[nearest]
        mask = np.zeros((camera.height, camera.width), np.int32)
        mask[hit] = self.shape_label[which[hit]]
        return image, mask


def _sky(height: int, width: int) -> np.ndarray:
    a = np.linspace(0, 1, height)[:, None, None]
    row = _SKY_TOP * (1 - a) + _SKY_BOTTOM * a
    return np.broadcast_to(row, (height, width, 3)).astype(np.uint8)


def make_bridge_scene(config: BridgeSceneConfig | None = None) -> BridgeScene:
    """Sample the bridge cloud and render its photos and ground-truth masks.

    Returns
    -------
    BridgeScene whose cloud has ``colors`` (N, 3) uint8, ``normals`` (N, 3) float32, ``labels``
    (N,) int32 ground truth (classes of :data:`BRIDGE_CLASSES`), and one view per scan position and
    yaw offset.

    Examples
    --------
    >>> scene = make_bridge_scene(BridgeSceneConfig(density_per_m2=5, vegetation_clumps=1,
    ...                                             scan_positions_xy=((0.0, -12.0),), yaw_offsets_deg=(0.0,)))
    >>> sorted(set(scene.cloud.fields["labels"].tolist()))
    [0, 1, 2, 3, 4]
    >>> scene.views[0].image.shape, scene.views[0].mask.dtype
    ((240, 320, 3), dtype('int32'))
    """
    cfg = BridgeSceneConfig() if config is None else config
    rng = np.random.default_rng(cfg.seed)
    parts = _bridge_geometry(cfg, rng)
    xyz = np.concatenate([p for p, *_ in parts])
    normals = np.concatenate([n for _, n, *_ in parts])
    labels = np.concatenate([np.full(len(p), lab, np.int32) for p, _, lab, *_ in parts])
    albedo = np.concatenate([_albedo(p, mat, rng) for p, _, _, mat, _ in parts])
    colors = _shade(albedo, normals)
    # grass is no plane: displace it along its normal (it makes the ground as rough as in a real
    # scan, which is what the paper's quantile filters count on), then range noise everywhere
    rough = np.concatenate([np.full(len(p), cfg.grass_roughness_m if mat == "grass" else 0.0) for p, _, _, mat, _ in parts])
    xyz = xyz + normals * (rough * rng.standard_normal(len(xyz)))[:, None]
    if cfg.noise_m > 0:
        xyz = xyz + rng.normal(0, cfg.noise_m, xyz.shape)
    cloud = PointCloud(xyz, {"colors": colors, "normals": normals, "labels": labels})

    camera = PinholeCamera(width=cfg.image_width, height=cfg.image_height, fx=cfg.focal_px, fy=cfg.focal_px,
                           cx=(cfg.image_width - 1) / 2, cy=(cfg.image_height - 1) / 2)
    photo = _Photographer(parts, xyz, colors)
    views = []
    target_z = cfg.clearance_m * 0.6
    for s, (sx, sy) in enumerate(cfg.scan_positions_xy):
        eye = np.array([sx, sy, cfg.camera_height_m])
        toward = np.array([sx * 0.35, 0.0, target_z]) - eye
        if np.hypot(toward[0], toward[1]) < 1e-6:
            toward = np.array([1.0, 0.0, 0.0])
        base_yaw = np.arctan2(toward[1], toward[0])
        pitch = np.arctan2(toward[2], np.hypot(toward[0], toward[1]))
        for k, off in enumerate(cfg.yaw_offsets_deg):
            yaw = base_yaw + np.deg2rad(off)
            direction = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
            cam_from_world = look_at(eye, eye + direction)
            image, mask = photo.render(camera, cam_from_world)
            image = np.clip(image.astype(np.int16) + rng.normal(0, 3.0, image.shape).round().astype(np.int16),
                            0, 255).astype(np.uint8)
            views.append(SyntheticView(f"scan{s:02d}_cam{k:02d}", camera, cam_from_world, image, mask, s))
    return BridgeScene(cloud=cloud, views=views, class_map=BRIDGE_CLASSES, config=cfg, shapes=photo.shapes,
                       shape_surface=photo.shape_surface, point_surface=photo.point_surface)
