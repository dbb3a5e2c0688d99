"""A corridor of walls, columns, slabs, beams and debris scanned by a VLP-16-like lidar.

The disaster-site paper's robot carries a Velodyne VLP-16 (16 beams, 2 degree vertical spacing
over +-15 degrees, 0.1-0.4 degree horizontal resolution, +-3 cm accuracy). Here the same sensor
is ray-cast against axis-aligned boxes along a path down a corridor, so that every point has
its ground-truth semantic class and object instance, and every scan its pose.

The corridor runs along +x, 4 m wide, 3 m high. Its walls come in segments with 1 m door
openings between them (so one side holds several wall instances), box columns stand against
the walls, beams 0.6 m wide cross under the ceiling between slabs, debris boxes lie on the
ground. Neighbouring objects of one class never touch (wall segments 1 m apart, slabs 0.6 m
apart above the beams), so every ground-truth instance is a surface of its own. The scene
repeats every 12 m, so any length can be scanned; with ``geometry_seed`` the layout is random
instead (positions, sizes and spacing of every object, the corridor's width and height).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.rigid import Rigid3

#: The paper's eight classes (section 4.1), in its order.
CORRIDOR_CLASSES = ("clutter", "ground", "wall", "beam", "girder", "slab", "column", "door")
CLUTTER, GROUND, WALL, BEAM, GIRDER, SLAB, COLUMN, DOOR = range(8)

#: VLP-16 beam elevations, degrees.
VLP16_ELEVATIONS_DEG = tuple(-15.0 + 2.0 * i for i in range(16))

_PERIOD_M = 12.0
_WIDTH_M = 4.0
_HEIGHT_M = 3.0


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of one class and instance (world frame, metres).

    Examples
    --------
    >>> box = Box((0.0, 0.0, 0.0), (1.0, 0.25, 3.0), WALL, 7)
    >>> CORRIDOR_CLASSES[box.label], box.instance, box.hi
    ('wall', 7, (1.0, 0.25, 3.0))
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    label: int
    instance: int


@dataclass(eq=False)
class ScanSequence:
    """Scans in their sensor frames with ground truth and poses.

    Attributes
    ----------
    points_in_scan : list of (N_i, 3) float64, metres.
    labels : list of (N_i,) int32 semantic classes (:data:`CORRIDOR_CLASSES`).
    instance : list of (N_i,) int32 ground-truth object ids.
    world_from_scan : list of Rigid3.
    boxes : the scene.
    class_map : ClassMap of :data:`CORRIDOR_CLASSES`.

    Examples
    --------
    >>> seq = ScanSequence([np.zeros((2, 3))], [np.array([2, 6], np.int32)], [np.array([5, 9], np.int32)],
    ...                    [Rigid3.identity()])
    >>> len(seq), seq.class_map.names[2], seq.boxes
    (1, 'wall', [])
    """

    points_in_scan: list[np.ndarray]
    labels: list[np.ndarray]
    instance: list[np.ndarray]
    world_from_scan: list[Rigid3]
    boxes: list[Box] = field(default_factory=list)
    class_map: ClassMap = field(default_factory=lambda: ClassMap(CORRIDOR_CLASSES))

    def __len__(self) -> int:
        return len(self.points_in_scan)

    def write(self, folder: str | Path, *, fmt: str = "ply") -> Path:
        """Write ``000000.ply`` ... (x y z, ``labels``, ``truth_instance``) and ``poses.txt``
        (KITTI: 12 numbers of ``world_from_scan`` row-major per line) into ``folder``.

        ``fmt="bin"`` writes KITTI ``.bin`` scans with SemanticKITTI ``.label`` files instead
        (semantic class in the low 16 bits, instance in the high 16 bits).
        """
        from crossdomain.core.pointcloud import PointCloud
        from crossdomain.io.atomic import write_atomic
        from crossdomain.io.clouds import write_cloud

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for i, (p, lab, ins) in enumerate(zip(self.points_in_scan, self.labels, self.instance)):
            if fmt == "ply":
                write_cloud(PointCloud(p, {"labels": lab, "truth_instance": ins}), folder / f"{i:06d}.ply")
            else:
                write_cloud(PointCloud(p, {"labels": lab, "instance": ins}), folder / f"{i:06d}.bin")
        text = "".join(" ".join(f"{v:.9g}" for v in t.matrix()[:3].ravel()) + "\n" for t in self.world_from_scan)
        write_atomic(folder / "poses.txt", lambda tmp: tmp.write_text(text))
        return folder


def corridor_boxes(length_m: float, *, geometry_seed: int | None = None) -> list[Box]:
    """The boxes of a corridor from x = -2 m to ``length_m``.

    ``geometry_seed`` None: the fixed layout, repeating every 12 m (only the debris differs
    between periods). An int: a random layout of that seed (:func:`random_corridor_boxes`).

    Examples
    --------
    >>> boxes = corridor_boxes(10.0)
    >>> len(boxes), boxes[0]
    (27, Box(lo=(-4.0, -4.0, -0.2), hi=(24.0, 4.0, 0.0), label=1, instance=0))
    >>> [CORRIDOR_CLASSES[b.label] for b in boxes[1:5]]
    ['wall', 'wall', 'column', 'wall']
    """
    if geometry_seed is not None:
        return random_corridor_boxes(length_m, seed=geometry_seed)
    boxes: list[Box] = []
    ids = iter(range(1, 1_000_000))
    periods = int(np.ceil((length_m + 2.0) / _PERIOD_M)) + 1
    x_end = -2.0 + periods * _PERIOD_M
    boxes.append(Box((-4.0, -4.0, -0.2), (x_end + 2.0, 4.0, 0.0), GROUND, 0))
    rng = np.random.default_rng(12)
    w, h = _WIDTH_M / 2, _HEIGHT_M
    for k in range(periods):
        x0 = -2.0 + k * _PERIOD_M
        for side in (-1, 1):
            y_in, y_out = side * w, side * (w + 0.25)
            ylo, yhi = min(y_in, y_out), max(y_in, y_out)
            # two wall segments per period, 1 m openings between them
            for a, b in ((x0, x0 + 5.0), (x0 + 6.0, x0 + 11.0)):
                boxes.append(Box((a, ylo, 0.0), (b, yhi, h), WALL, next(ids)))
            # a door leaf standing in one opening per side, recessed into the wall line
            if side == 1:
                boxes.append(Box((x0 + 5.1, ylo + 0.1, 0.0), (x0 + 5.9, yhi + 0.1, 2.1), DOOR, next(ids)))
            # a column against each wall segment
            c = x0 + 2.5 if side == 1 else x0 + 8.5
            cy = (side * (w - 0.4), side * w)
            boxes.append(Box((c, min(cy), 0.0), (c + 0.4, max(cy), h), COLUMN, next(ids)))
        # a beam across under the ceiling at the end of each period, a slab between beams
        boxes.append(Box((x0 + _PERIOD_M - 0.3, -w, h - 0.4), (x0 + _PERIOD_M + 0.3, w, h), BEAM, next(ids)))
        boxes.append(Box((x0 + 0.3, -w - 0.25, h), (x0 + _PERIOD_M - 0.3, w + 0.25, h + 0.3), SLAB, next(ids)))
        # debris on the ground
        for _ in range(4):
            cx, cy2 = x0 + rng.uniform(0.5, 11.5), rng.uniform(-1.2, 1.2)
            sx, sy, sz = rng.uniform(0.3, 0.8, 3)
            boxes.append(Box((cx - sx / 2, cy2 - sy / 2, 0.0), (cx + sx / 2, cy2 + sy / 2, sz), CLUTTER, next(ids)))
    return boxes


def _touches(a: Box, b: Box, gap_m: float) -> bool:
    return all(a.lo[i] - gap_m < b.hi[i] and b.lo[i] - gap_m < a.hi[i] for i in range(3))


def random_corridor_boxes(length_m: float, *, seed: int) -> list[Box]:
    """A corridor of random geometry from x = -2 m to ``length_m``: nothing repeats.

    Per seed: the width (3.5-5 m) and height (2.7-3.5 m); per side, wall segments of 3-7 m with
    openings of 0.9-1.6 m, a door leaf (1.9-2.3 m high) in about half the openings, a column
    (0.3-0.6 m wide, 0.25-0.5 m deep) against most segments at a random place; beams (0.4-0.8 m
    wide, 0.3-0.5 m deep) every 7-14 m with a slab between each two; about one debris box of
    0.2-0.9 m a side per 3 m, placed where it touches nothing. As in the fixed layout, objects of
    one class never touch (openings between wall segments, beams between slabs, debris apart),
    so each ground-truth instance is a surface of its own.

    Examples
    --------
    >>> a, b = random_corridor_boxes(30.0, seed=1), random_corridor_boxes(30.0, seed=2)
    >>> [x.lo for x in a if x.label == WALL][:2] != [x.lo for x in b if x.label == WALL][:2]
    True
    """
    rng = np.random.default_rng([int(seed), 29])
    ids = iter(range(1, 1_000_000))
    x_start, x_end = -2.0, float(length_m) + 2.0
    w, h = rng.uniform(3.5, 5.0) / 2, rng.uniform(2.7, 3.5)
    boxes = [Box((-4.0, -w - 2.0, -0.2), (x_end + 4.0, w + 2.0, 0.0), GROUND, 0)]
    for side in (-1, 1):
        y_in, y_out = side * w, side * (w + 0.25)
        ylo, yhi = min(y_in, y_out), max(y_in, y_out)
        a = x_start - rng.uniform(0.0, 4.0)
        while a < x_end:
            b = a + rng.uniform(3.0, 7.0)
            boxes.append(Box((a, ylo, 0.0), (b, yhi, h), WALL, next(ids)))
            if rng.random() < 0.8 and b - a > 1.2:  # a column against the segment, clear of its ends
                cw, cd = rng.uniform(0.3, 0.6), rng.uniform(0.25, 0.5)
                c = rng.uniform(a + 0.3, b - 0.3 - cw)
                cy = (side * (w - cd), side * w)
                boxes.append(Box((c, min(cy), 0.0), (c + cw, max(cy), h), COLUMN, next(ids)))
            gap = rng.uniform(0.9, 1.6)
            if rng.random() < 0.5:  # a door leaf in the opening, recessed into the wall line
                dz = rng.uniform(1.9, min(2.3, h - 0.1))
                boxes.append(Box((b + 0.1, ylo + side * 0.1, 0.0), (b + gap - 0.1, yhi + side * 0.1, dz), DOOR, next(ids)))
            a = b + gap
    x = x_start - rng.uniform(0.0, 7.0)
    while x < x_end:
        bw, bd = rng.uniform(0.4, 0.8), rng.uniform(0.3, 0.5)
        nxt = x + rng.uniform(7.0, 14.0)
        boxes.append(Box((x, -w, h - bd), (x + bw, w, h), BEAM, next(ids)))
        boxes.append(Box((x + bw, -w - 0.25, h), (nxt, w + 0.25, h + 0.3), SLAB, next(ids)))
        x = nxt
    placed: list[Box] = []
    for _ in range(int(np.ceil((x_end - x_start) / 3.0)) * 4):  # tries; about one box per 3 m is kept
        if len(placed) >= (x_end - x_start) / 3.0:
            break
        sx, sy, sz = rng.uniform(0.2, 0.9, 3)
        cx, cy = rng.uniform(x_start, x_end), rng.uniform(-w + 0.3 + sy / 2, w - 0.3 - sy / 2)
        box = Box((cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, sz), CLUTTER, -1)
        if any(_touches(box, o, 0.1) for o in boxes[1:] + placed):
            continue
        placed.append(Box(box.lo, box.hi, CLUTTER, next(ids)))
    return boxes + placed


def vlp16_directions(*, azimuth_step_deg: float = 0.2,
                     elevations_deg: tuple[float, ...] = VLP16_ELEVATIONS_DEG) -> np.ndarray:
    """(16 * A, 3) float64 unit ray directions of one revolution, sensor frame (x forward, z up).

    Examples
    --------
    >>> dirs = vlp16_directions(azimuth_step_deg=90.0)
    >>> dirs.shape, dirs[0].round(3).tolist(), bool(np.allclose(np.linalg.norm(dirs, axis=1), 1.0))
    ((64, 3), [0.966, 0.0, -0.259], True)
    """
    az = np.radians(np.arange(0.0, 360.0, azimuth_step_deg))
    el = np.radians(np.asarray(elevations_deg))
    a, e = np.meshgrid(az, el)
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def cast_rays(origin: np.ndarray, directions: np.ndarray, boxes: list[Box], *,
              max_range_m: float = 100.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest box hit along each ray: range (R,) (inf for none), label and instance (R,) (-1).

    Examples
    --------
    >>> wall = Box((2.0, -1.0, -1.0), (3.0, 1.0, 1.0), WALL, 7)
    >>> rng_m, label, inst = cast_rays(np.zeros(3), np.array([[1.0, 0, 0], [-1.0, 0, 0]]), [wall])
    >>> rng_m.tolist(), label.tolist(), inst.tolist()
    ([2.0, inf], [2, -1], [7, -1])
    """
    d = np.where(np.abs(directions) < 1e-12, 1e-12, directions)
    best = np.full(len(d), np.inf)
    label = np.full(len(d), -1, np.int32)
    inst = np.full(len(d), -1, np.int32)
    for b in boxes:
        lo, hi = np.asarray(b.lo), np.asarray(b.hi)
        if np.linalg.norm(np.clip(origin, lo, hi) - origin) > max_range_m:
            continue
        t1, t2 = (lo - origin) / d, (hi - origin) / d
        tmin = np.minimum(t1, t2).max(axis=1)
        tmax = np.maximum(t1, t2).min(axis=1)
        hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
        best[hit], label[hit], inst[hit] = tmin[hit], b.label, b.instance
    best[best > max_range_m] = np.inf
    return best, label, inst


def corridor_sequence(*, n_scans: int = 20, step_m: float = 0.5, sensor_height_m: float = 1.0,
                      azimuth_step_deg: float = 0.2, range_noise_m: float = 0.01, max_range_m: float = 100.0,
                      seed: int = 0, geometry_seed: int | None = None) -> ScanSequence:
    """Scan the corridor along its axis, one revolution every ``step_m``.

    Parameters
    ----------
    n_scans : number of scans; the corridor is made long enough for them.
    step_m : distance between consecutive scan positions along x.
    sensor_height_m : sensor above the ground.
    azimuth_step_deg : horizontal resolution (the VLP-16's 0.1-0.4 degrees).
    range_noise_m : standard deviation of the range error (the VLP-16: +-3 cm accuracy).
    max_range_m : rays beyond this return nothing.
    seed : noise and path wobble.
    geometry_seed : None: the fixed layout repeating every 12 m; an int: a random layout of that
        seed (:func:`random_corridor_boxes`), so that a held-out corridor shares no geometry.

    Returns
    -------
    ScanSequence with points in each scan's frame (x forward along the corridor, z up); the
    path wanders +-0.3 m sideways and +-4 degrees in heading.

    Examples
    --------
    >>> seq = corridor_sequence(n_scans=2, azimuth_step_deg=2.0)
    >>> len(seq), seq.points_in_scan[0].shape[1], sorted(set(seq.labels[0].tolist())) [:3]
    (2, 3, [0, 1, 2])
    """
    rng = np.random.default_rng(seed)
    boxes = corridor_boxes(n_scans * step_m + 15.0, geometry_seed=geometry_seed)
    dirs = vlp16_directions(azimuth_step_deg=azimuth_step_deg)
    out = ScanSequence([], [], [], [], boxes)
    for i in range(n_scans):
        x = i * step_m
        y = 0.3 * np.sin(0.37 * i)
        yaw = np.radians(4.0) * np.sin(0.23 * i + 0.5)
        world_from_scan = Rigid3.from_euler_zyx(yaw, 0.0, 0.0, translation=[x, y, sensor_height_m])
        rng_t, lab, ins = cast_rays(world_from_scan.translation, world_from_scan.apply_direction(dirs), boxes,
                                    max_range_m=max_range_m)
        hit = np.isfinite(rng_t)
        r = rng_t[hit] + rng.normal(0.0, range_noise_m, int(hit.sum())) if range_noise_m > 0 else rng_t[hit]
        out.points_in_scan.append(dirs[hit] * r[:, None])
        out.labels.append(lab[hit])
        out.instance.append(ins[hit])
        out.world_from_scan.append(world_from_scan)
    return out
