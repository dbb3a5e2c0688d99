"""Out-of-core tiles: a cloud streamed into an XY grid of tiles spilled to disk.

A LAS/LAZ file is read with laspy's chunk iterator (``chunk_points`` points at a time, never
the whole file) and every point goes to the tile of the ``tile_size_m`` grid its x, y fall in
(the grid starts at the header's minimum x, y). A tile is three raw files in the tile folder:
``<key>.idx`` (int64 rows of its points in the input, ascending), ``<key>.xyz`` (float64
(n, 3) world coordinates, as :func:`crossdomain.io.las.read_las` gives them) and, when the
file has normals, ``<key>.nrm`` (float32 (n, 3)). ``tiles.json``, written last and atomically,
lists the tiles with their point counts, their bounds (the AABB of their points) and, per
input chunk, where that chunk's points start in the tile, so the output can be written in the
input's point order one chunk at a time. Peak memory is one chunk plus one tile, whatever the
size of the cloud.

The same file holds the SHA-1 of all coordinates in input order (computed while streaming):
the identity of the cloud for checkpoints, equal to the one of the in-memory path.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError

FORMAT = "crossdomain.tiles/1"
#: Points read per chunk of the input (about 50 MB of coordinates and indices).
CHUNK_POINTS = 1_000_000
_NORMALS_READ = (("NormalX", "NormalY", "NormalZ"), ("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))


@dataclass(frozen=True)
class Tile:
    """One tile: grid cell ``key`` (column, row), ``count`` points, AABB ``lower``/``upper`` (m),
    and ``chunk_starts`` (n_chunks + 1,): the tile rows where each input chunk's points start.

    Examples
    --------
    >>> tile = Tile(key=(2, 0), count=3, lower=(8.0, 0.0, 0.0), upper=(9.5, 1.0, 2.0), chunk_starts=(0, 1, 3))
    >>> tile.name
    't00002_00000'
    """

    key: tuple[int, int]
    count: int
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    chunk_starts: tuple[int, ...]

    @property
    def name(self) -> str:
        return f"t{self.key[0]:05d}_{self.key[1]:05d}"


@dataclass(frozen=True)
class TileSet:
    """Tiles of one cloud in ``folder`` (module docstring); small and picklable, so every Dask task
    gets it whole (not scattered: a worker lost mid-run would take scattered data with it).

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp()) / "tiles"
    >>> tiles = tile_points(np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 2.0], [5.5, 1.0, 3.0]]), folder, tile_size_m=4.0)
    >>> again = TileSet.load(folder)
    >>> again.grid, [t.name for t in again.tiles], again.bounds()[1][:, 2].tolist(), again.xyz_sha1 == tiles.xyz_sha1
    ((2, 1), ['t00000_00000', 't00001_00000'], [1.0, 3.0], True)
    """

    folder: str
    tile_size_m: float
    origin_xy: tuple[float, float]
    grid: tuple[int, int]
    num_points: int
    chunk_points: int
    tiles: tuple[Tile, ...]
    xyz_sha1: str
    has_normals: bool
    source: dict

    @property
    def num_chunks(self) -> int:
        return max(1, -(-self.num_points // self.chunk_points))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, 3) lower and upper corners of the tiles' AABBs."""
        return (np.array([t.lower for t in self.tiles], np.float64).reshape(-1, 3),
                np.array([t.upper for t in self.tiles], np.float64).reshape(-1, 3))

    def path(self, tile: Tile, what: str) -> Path:
        return Path(self.folder) / f"{tile.name}.{what}"

    def index(self, tile: Tile, *, mmap: bool = False) -> np.ndarray:
        """(n,) int64 input rows of the tile's points, ascending."""
        if mmap:
            return np.memmap(self.path(tile, "idx"), np.int64, "r", shape=(tile.count,)) if tile.count else \
                np.zeros(0, np.int64)
        return np.fromfile(self.path(tile, "idx"), np.int64)

    def xyz(self, tile: Tile) -> np.ndarray:
        """(n, 3) float64 world coordinates of the tile's points."""
        return np.fromfile(self.path(tile, "xyz"), np.float64).reshape(-1, 3)

    def normals(self, tile: Tile) -> np.ndarray | None:
        return np.fromfile(self.path(tile, "nrm"), np.float32).reshape(-1, 3) if self.has_normals else None

    def to_dict(self) -> dict:
        return {"format": FORMAT, "tile_size_m": self.tile_size_m, "origin_xy": list(self.origin_xy),
                "grid": list(self.grid), "num_points": self.num_points, "chunk_points": self.chunk_points,
                "xyz_sha1": self.xyz_sha1, "has_normals": self.has_normals, "source": self.source,
                "tiles": [{"key": list(t.key), "count": t.count, "lower": list(t.lower), "upper": list(t.upper),
                           "chunk_starts": list(t.chunk_starts)} for t in self.tiles]}

    @classmethod
    def load(cls, folder: str | os.PathLike) -> "TileSet":
        """The tile set whose ``tiles.json`` is in ``folder`` (FileFormatError when absent or not ours)."""
        meta = Path(folder) / "tiles.json"
        try:
            d = json.loads(meta.read_text())
        except (OSError, ValueError):
            raise FileFormatError(f"{meta}: no tile set there") from None
        if d.get("format") != FORMAT:
            raise FileFormatError(f"{meta}: not a {FORMAT} file")
        tiles = tuple(Tile(tuple(t["key"]), int(t["count"]), tuple(t["lower"]), tuple(t["upper"]),
                           tuple(t["chunk_starts"])) for t in d["tiles"])
        return cls(str(Path(folder).resolve()), float(d["tile_size_m"]), tuple(d["origin_xy"]), tuple(d["grid"]),
                   int(d["num_points"]), int(d["chunk_points"]), tiles, d["xyz_sha1"], bool(d["has_normals"]),
                   d["source"])


def las_identity(path: str | os.PathLike) -> dict:
    """What identifies an input file without reading it: absolute path, size, modification time.

    Examples
    --------
    >>> import tempfile
    >>> scan = Path(tempfile.mkdtemp()) / "scan.las"
    >>> _ = scan.write_bytes(b"12345")
    >>> identity = las_identity(scan)
    >>> sorted(identity), identity["bytes"], identity["path"] == str(scan.resolve())
    (['bytes', 'mtime_ns', 'path'], 5, True)
    """
    st = Path(path).stat()
    return {"path": str(Path(path).resolve()), "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}


def iter_las_chunks(path: str | os.PathLike, chunk_points: int = CHUNK_POINTS, *,
                    normals: bool = False) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """(xyz (n, 3) float64, normals (n, 3) float32 or None) per chunk of a LAS/LAZ file, in order.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import write_cloud
    >>> five = write_cloud(PointCloud(np.c_[np.arange(5.0), np.ones(5), np.zeros(5)]), Path(tempfile.mkdtemp()) / "five.las")
    >>> [(xyz[:, 0].tolist(), nrm) for xyz, nrm in iter_las_chunks(five, 2, normals=True)]
    [([0.0, 1.0], None), ([2.0, 3.0], None), ([4.0], None)]
    """
    import laspy

    try:
        reader = laspy.open(str(path))
    except Exception as exc:  # laspy and lazrs raise their own types for bad bytes
        raise FileFormatError(f"{path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None
    with reader:
        names = set(reader.header.point_format.extra_dimension_names)
        triple = next((t for t in _NORMALS_READ if set(t) <= names), None) if normals else None
        held = 0
        try:
            for pts in reader.chunk_iterator(chunk_points):
                xyz = np.column_stack([np.asarray(pts.x, np.float64), np.asarray(pts.y, np.float64),
                                       np.asarray(pts.z, np.float64)])
                nrm = None if triple is None else \
                    np.column_stack([np.asarray(pts[c]) for c in triple]).astype(np.float32)
                held += len(xyz)
                yield xyz, nrm
        except (ValueError, RuntimeError, OSError) as exc:
            raise FileFormatError(f"{path}: truncated or damaged after {held:,} points ({exc})") from None
        if held != reader.header.point_count:
            raise FileFormatError(f"{path}: header says {reader.header.point_count:,} points, the file holds {held:,}")


def las_has_normals(path: str | os.PathLike) -> bool:
    """Whether a LAS/LAZ file has normals as extra dimensions (``NormalX``, ``normal_x`` or ``nx`` ...).

    Examples
    --------
    A cloud with a ``normals`` field is written with ``NormalX`` ... extra dimensions:

    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import write_cloud
    >>> folder = Path(tempfile.mkdtemp())
    >>> plain = write_cloud(PointCloud([[0.0, 0.0, 0.0]]), folder / "plain.las")
    >>> oriented = write_cloud(PointCloud([[0.0, 0.0, 0.0]], {"normals": [[0.0, 0.0, 1.0]]}), folder / "normals.las")
    >>> las_has_normals(plain), las_has_normals(oriented)
    (False, True)
    """
    import laspy

    with laspy.open(str(path)) as f:
        names = set(f.header.point_format.extra_dimension_names)
    return any(set(t) <= names for t in _NORMALS_READ)


def tile_las(path: str | os.PathLike, folder: str | os.PathLike, *, tile_size_m: float,
             chunk_points: int | None = None) -> TileSet:
    """Stream the LAS/LAZ file ``path`` into tiles of ``tile_size_m`` in ``folder`` (module docstring),
    ``chunk_points`` points at a time (default :data:`CHUNK_POINTS`).

    A folder that already holds the tiles of this file (same path, size, modification time,
    tile size and chunk size) is reused as it is.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import write_cloud
    >>> d = Path(tempfile.mkdtemp())
    >>> xyz = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    >>> _ = write_cloud(PointCloud(xyz), d / "line.las")
    >>> ts = tile_las(d / "line.las", d / "tiles", tile_size_m=4.0, chunk_points=3)
    >>> [t.count for t in ts.tiles], ts.index(ts.tiles[1]).tolist()
    ([4, 4, 2], [4, 5, 6, 7])
    """
    import laspy

    size = _tile_size(tile_size_m)
    chunk_points = CHUNK_POINTS if chunk_points is None else int(chunk_points)
    if chunk_points < 1:
        raise ValidationError(f"chunk_points: expected >= 1, got {chunk_points}")
    source = las_identity(path) | {"chunk_points": int(chunk_points), "tile_size_m": size}
    try:
        old = TileSet.load(folder)
        if old.source == source:
            return old
    except FileFormatError:
        pass
    try:
        with laspy.open(str(path)) as f:
            lo, hi = np.asarray(f.header.mins, np.float64), np.asarray(f.header.maxs, np.float64)
    except Exception as exc:  # laspy and lazrs raise their own types for bad bytes
        raise FileFormatError(f"{path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None
    chunks = iter_las_chunks(path, chunk_points, normals=True)
    return _spill(chunks, folder, size, lo[:2], hi[:2], chunk_points, source, las_has_normals(path))


def tile_points(points_in_world: np.ndarray, folder: str | os.PathLike, *, tile_size_m: float,
                normals: np.ndarray | None = None, chunk_points: int = CHUNK_POINTS) -> TileSet:
    """The tiles of an in-memory (N, 3) float64 cloud (as :func:`tile_las`; for tests and other formats).

    Examples
    --------
    Two chunks of three points; the 2 m tile at x = 2..4 gets the first chunk's last point and the
    second chunk's first one:

    >>> import tempfile
    >>> row = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)]
    >>> tiles = tile_points(row, Path(tempfile.mkdtemp()) / "row", tile_size_m=2.0, chunk_points=3)
    >>> [(t.key, t.count, t.chunk_starts) for t in tiles.tiles]
    [((0, 0), 2, (0, 2, 2)), ((1, 0), 2, (0, 1, 2)), ((2, 0), 2, (0, 0, 2))]
    >>> tiles.index(tiles.tiles[1]).tolist(), tiles.num_chunks
    ([2, 3], 2)
    """
    from crossdomain.core.validation import as_points

    xyz = as_points(points_in_world, name="points_in_world")
    size = _tile_size(tile_size_m)
    lo = xyz[:, :2].min(axis=0) if len(xyz) else np.zeros(2)
    hi = xyz[:, :2].max(axis=0) if len(xyz) else np.zeros(2)
    nrm = None if normals is None else np.asarray(normals, np.float32).reshape(-1, 3)
    chunks = ((xyz[s:s + chunk_points], None if nrm is None else nrm[s:s + chunk_points])
              for s in range(0, len(xyz), chunk_points))
    return _spill(chunks, folder, size, lo, hi, chunk_points, {"array": True, "tile_size_m": size}, nrm is not None)


def _tile_size(tile_size_m: float) -> float:
    if isinstance(tile_size_m, bool) or not isinstance(tile_size_m, (int, float)) or not tile_size_m > 0 \
            or not math.isfinite(tile_size_m):
        raise ValidationError(f"tile_size_m: expected a size > 0 in metres, got {tile_size_m!r}")
    return float(tile_size_m)


def _spill(chunks, folder, size, lo_xy, hi_xy, chunk_points, source, has_normals) -> TileSet:
    from crossdomain.io.atomic import write_atomic

    folder = Path(folder).resolve()   # absolute: tasks on other machines open it by this path
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    nx = int(math.floor(max(hi_xy[0] - lo_xy[0], 0.0) / size)) + 1
    ny = int(math.floor(max(hi_xy[1] - lo_xy[1], 0.0) / size)) + 1
    sha = hashlib.sha1()
    counts: dict[int, list[int]] = {}
    lower: dict[int, np.ndarray] = {}
    upper: dict[int, np.ndarray] = {}
    start = 0
    n_chunks = 0
    for xyz, nrm in chunks:
        sha.update(np.ascontiguousarray(xyz).tobytes())
        if not np.isfinite(xyz).all():
            raise ValidationError("points_in_world: NaN or inf coordinates")
        ix = np.clip(np.floor((xyz[:, 0] - lo_xy[0]) / size), 0, nx - 1).astype(np.int64)
        iy = np.clip(np.floor((xyz[:, 1] - lo_xy[1]) / size), 0, ny - 1).astype(np.int64)
        cell = iy * nx + ix
        order = np.argsort(cell, kind="stable")
        cell, pts_sorted = cell[order], xyz[order]
        first = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]]) if len(cell) else np.zeros(0, np.int64)
        bounds = np.r_[first, len(order)]
        if len(first):
            chunk_lo = np.minimum.reduceat(pts_sorted, first, axis=0)
            chunk_hi = np.maximum.reduceat(pts_sorted, first, axis=0)
        nrm_sorted = nrm[order].astype(np.float32) if has_normals else None
        rows_sorted = order + start
        for k, c in enumerate(cell[first].tolist()):
            a, b = bounds[k], bounds[k + 1]
            key = (c % nx, c // nx)
            name = f"t{key[0]:05d}_{key[1]:05d}"
            with open(folder / f"{name}.idx", "ab") as f:
                rows_sorted[a:b].tofile(f)
            with open(folder / f"{name}.xyz", "ab") as f:
                pts_sorted[a:b].tofile(f)
            if has_normals:
                with open(folder / f"{name}.nrm", "ab") as f:
                    nrm_sorted[a:b].tofile(f)
            counts.setdefault(c, [0] * n_chunks).append(int(b - a))
            lower[c] = np.minimum(lower[c], chunk_lo[k]) if c in lower else chunk_lo[k]
            upper[c] = np.maximum(upper[c], chunk_hi[k]) if c in upper else chunk_hi[k]
        for c in counts:
            if len(counts[c]) == n_chunks:
                counts[c].append(0)
        start += len(xyz)
        n_chunks += 1
    tiles = []
    for c in sorted(counts):
        per_chunk = counts[c] + [0] * (n_chunks - len(counts[c]))
        tiles.append(Tile((c % nx, c // nx), int(sum(per_chunk)), tuple(lower[c].tolist()), tuple(upper[c].tolist()),
                          tuple(np.r_[0, np.cumsum(per_chunk)].astype(int).tolist())))
    ts = TileSet(str(folder), size, (float(lo_xy[0]), float(lo_xy[1])), (nx, ny), start, int(chunk_points),
                 tuple(tiles), sha.hexdigest(), bool(has_normals), source)
    write_atomic(folder / "tiles.json", lambda tmp: tmp.write_text(json.dumps(ts.to_dict())))
    return ts


__all__ = ["CHUNK_POINTS", "Tile", "TileSet", "iter_las_chunks", "las_identity", "tile_las", "tile_points"]
