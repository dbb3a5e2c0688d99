"""A synthetic aerial survey of any size: a LAS/LAZ cloud written in chunks, a strip of photos
whose masks are made procedurally per view (no image on disk), for the scale benchmark and the
out-of-core tests.

The ground is ``z = 2 sin(x / 37) + 1.5 cos(y / 23)`` over ``extent_m`` (x, y from 0), sampled
uniformly at random with 1 cm of noise, and a row of piers (vertical walls 8 m high, 1 m thick,
every 50 m along x) stands on it: 80 % of the points are ground, 20 % piers. Points come in
random order within each chunk, as an unsorted scan would. The photos look down at 45 degrees
from 60 m above the ground along a line across the survey, so a photo sees a part of it and
the piers hide ground behind them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.transfer.labels import PrecomputedSegmentations

SURVEY_CLASSES = ("background", "ground", "pier", "marking")


def _ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 2.0 * np.sin(x / 37.0) + 1.5 * np.cos(y / 23.0)


def survey_chunk(first: int, n: int, *, extent_m: tuple[float, float], seed: int) -> np.ndarray:
    """(n, 3) float64 points ``first .. first + n - 1`` of the survey (the same whatever the chunking
    when chunks start at multiples of their size).

    Examples
    --------
    >>> chunk = survey_chunk(1000, 500, extent_m=(100.0, 40.0), seed=0)
    >>> chunk.shape, bool(np.array_equal(chunk, survey_chunk(1000, 500, extent_m=(100.0, 40.0), seed=0)))
    ((500, 3), True)
    >>> height = chunk[:, 2] - _ground(chunk[:, 0], chunk[:, 1])     # piers stand up to 8 m above the ground
    >>> bool((height > -0.1).all() and (height < 8.1).all()), bool(0.1 < (height > 0.1).mean() < 0.3)
    (True, True)
    """
    rng = np.random.default_rng([seed, first])
    pier = rng.random(n) < 0.2
    xy = rng.uniform((0.0, 0.0), extent_m, (n, 2))
    x, y = xy[:, 0], xy[:, 1]
    px = np.round(x[pier] / 50.0) * 50.0 + rng.uniform(-0.5, 0.5, int(pier.sum()))
    x[pier] = np.clip(px, 0.0, extent_m[0])
    z = _ground(x, y) + rng.normal(0.0, 0.01, n)
    z[pier] += rng.uniform(0.0, 8.0, int(pier.sum()))
    return np.column_stack([x, y, z])


def write_survey(path: str | os.PathLike, *, points: int, extent_m: tuple[float, float] = (1000.0, 400.0),
                 seed: int = 0, chunk_points: int = 1_000_000) -> Path:
    """Write the survey cloud of ``points`` points to ``path`` (LAZ when it ends in ``.laz``), chunk by chunk.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io import read_cloud
    >>> p = write_survey(Path(tempfile.mkdtemp()) / "s.laz", points=1000, chunk_points=300)
    >>> len(read_cloud(p))
    1000
    """
    import laspy

    from crossdomain.io.atomic import write_atomic

    path = Path(path)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.full(3, 0.001)
    header.offsets = np.array([0.0, 0.0, -10.0])

    def write(tmp: Path) -> None:
        with laspy.open(str(tmp), mode="w", header=header, do_compress=path.suffix.lower() == ".laz") as w:
            for first in range(0, points, chunk_points):
                n = min(chunk_points, points - first)
                xyz = survey_chunk(first, n, extent_m=extent_m, seed=seed)
                rec = laspy.ScaleAwarePointRecord.zeros(n, header=header)
                rec.x, rec.y, rec.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
                rec.intensity = np.full(n, 1000, np.uint16)
                w.write_points(rec)
    return write_atomic(path, write)


def survey_views(n_views: int, *, megapixels: float = 24.0, extent_m: tuple[float, float] = (1000.0, 400.0)) -> list:
    """``n_views`` RigViews (names ``view0000.png`` ...) of 3:2 photos of ``megapixels`` each, 45
    degrees down from 60 m, evenly spaced along x on the survey's southern edge, looking north.

    Examples
    --------
    >>> views = survey_views(3, megapixels=0.06)
    >>> [v.name for v in views], views[0].camera.width, views[0].camera.height
    (['view0000.png', 'view0001.png', 'view0002.png'], 300, 200)
    >>> np.round(views[1].cam_from_world.center, 6).tolist()
    [500.0, -10.0, 60.0]
    """
    from crossdomain.core.camera import PinholeCamera
    from crossdomain.geometry.poses import look_at
    from crossdomain.io.cameras import RigView

    width = int(round(np.sqrt(megapixels * 1e6 * 1.5)))
    height = int(round(width / 1.5))
    f = 0.9 * width   # about 58 degrees across
    cam = PinholeCamera(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2)
    xs = np.linspace(0.05, 0.95, n_views) * extent_m[0]
    views = []
    for i, x in enumerate(xs):
        eye = np.array([x, -10.0, 60.0])
        views.append(RigView(f"view{i:04d}.png", cam, look_at(eye, [x, 60.0, 0.0])))
    return views


class _ProceduralMasks(Mapping):
    """View name -> (H, W) int32 labels made on demand: vertical bands of the survey's classes
    whose width and phase depend on the view's number."""

    def __init__(self, shapes: dict[str, tuple[int, int]]):
        self.shapes = shapes

    def __getitem__(self, name: str) -> np.ndarray:
        h, w = self.shapes[name]
        k = int(name[4:8]) if name[4:8].isdigit() else 0
        band = 64 + 16 * (k % 5)
        cols = ((np.arange(w) + 37 * k) // band) % len(SURVEY_CLASSES)
        rows = (np.arange(h) // (4 * band)) % 2
        return np.ascontiguousarray((cols[None, :] + rows[:, None]) % len(SURVEY_CLASSES), dtype=np.int32)

    def __contains__(self, name) -> bool:   # Mapping's would make the mask to answer
        return name in self.shapes

    def __iter__(self):
        return iter(self.shapes)

    def __len__(self) -> int:
        return len(self.shapes)


@dataclass(eq=False)
class ProceduralSegmentations(PrecomputedSegmentations):
    """Segmentations of :func:`survey_views` made per view when asked for (no disk, no photo);
    picklable, so worker processes make their own.

    Examples
    --------
    >>> segs = ProceduralSegmentations(survey_views(2, megapixels=0.06))
    >>> labels = segs.for_view("view0001.png").label_image()
    >>> labels.shape, np.unique(labels).tolist(), segs.class_map.names[2]
    ((200, 300), [0, 1, 2, 3], 'pier')
    """

    def __init__(self, views):
        super().__init__(ClassMap(SURVEY_CLASSES),
                         _ProceduralMasks({v.name: (v.camera.height, v.camera.width) for v in views}))


__all__ = ["ProceduralSegmentations", "SURVEY_CLASSES", "survey_views", "write_survey"]
