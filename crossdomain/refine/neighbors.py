"""Neighbourhood graphs (CSR kNN and radius graphs) and outlier removal on them.

One graph is built once and shared by the normals, the features, outlier removal and region
growing (the bridge paper pre-computes "all neighbourhoods ... forming a neighbourhood graph").
Rows list the point itself first (distance 0), then its neighbours by increasing distance.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.validation import as_points, positive, positive_int
from crossdomain.refine import _grid
from crossdomain.refine import _knn as _knn_kernels


class NeighborGraph:
    """Per-point neighbour lists in CSR form: ``indices[indptr[i]:indptr[i + 1]]``.

    A graph is built from either numbering and derives the other on first use:
    :func:`knn_graph` writes only the sorted one (what the features and region growing read),
    so ``indices`` and ``distances`` cost a permutation the first time they are read.

    Attributes
    ----------
    indptr : (N + 1,) int64 row offsets.
    indices : (nnz,) int32 neighbour rows; each row starts with the point itself.
    distances : (nnz,) float32 Euclidean distances in metres, ascending within a row.
    order : (N,) int64 spatial (Z-order) permutation of the rows; kernels visit points in this
        order so that neighbours are hot in cache. Any permutation is correct.
    sorted_indptr : (N + 1,) int64 row offsets of the same graph renumbered by ``order``:
        row t lists the neighbours of point ``order[t]`` as positions in ``order``. Kernels
        walk these sequentially over arrays permuted by ``order``, whatever the input order.
    sorted_ranks : (nnz,) int32 neighbours of the renumbered graph, as positions in ``order``.
    sorted_distances : (nnz,) float32 distances of the renumbered graph.
    k : neighbours per row (the point included) for a kNN graph, else None.
    radius_m : search radius for a radius graph, else None.

    Examples
    --------
    >>> g = knn_graph(np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]]), k=2)
    >>> g.indices.tolist(), g.distances.tolist()
    ([0, 1, 1, 0, 2, 1], [0.0, 1.0, 0.0, 1.0, 0.0, 2.0])
    >>> g.neighbors(2).tolist(), len(g)
    ([2, 1], 3)
    """

    __slots__ = ("indptr", "order", "k", "radius_m", "sorted_indptr", "_indices", "_distances", "_sorted_ranks",
                 "_sorted_distances")

    def __init__(self, indptr: np.ndarray, indices: np.ndarray | None, distances: np.ndarray | None,
                 order: np.ndarray, k: int | None = None, radius_m: float | None = None,
                 sorted_indptr: np.ndarray | None = None, sorted_ranks: np.ndarray | None = None,
                 sorted_distances: np.ndarray | None = None):
        n = indptr.shape[0] - 1
        nnz = int(indptr[-1]) if n >= 0 else -1
        caller = indices is not None and distances is not None
        spatial = sorted_indptr is not None and sorted_ranks is not None and sorted_distances is not None
        shapes_ok = indptr.ndim == 1 and n >= 0 and order.shape == (n,) and (caller or spatial) and (
            not caller or (indices.shape == distances.shape == (nnz,))) and (
            sorted_ranks is None or sorted_ranks.shape == (nnz,)) and (
            sorted_distances is None or sorted_distances.shape == (nnz,)) and (
            sorted_indptr is None or sorted_indptr.shape == indptr.shape)
        if not shapes_ok:
            raise ValidationError(
                f"NeighborGraph: inconsistent arrays (indptr {indptr.shape}, indices "
                f"{None if indices is None else indices.shape}, distances "
                f"{None if distances is None else distances.shape}, order {order.shape})")
        for name, value in (("indptr", indptr), ("order", order), ("k", k), ("radius_m", radius_m),
                            ("sorted_indptr", sorted_indptr), ("_indices", indices), ("_distances", distances),
                            ("_sorted_ranks", sorted_ranks), ("_sorted_distances", sorted_distances)):
            object.__setattr__(self, name, value)
        if self.sorted_indptr is None:
            deg = np.diff(indptr)[order]
            sorted_indptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(deg, out=sorted_indptr[1:])
            object.__setattr__(self, "sorted_indptr", sorted_indptr)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"NeighborGraph is immutable: cannot set {name!r}")

    def _caller_edges(self) -> np.ndarray:
        """(nnz,) int64: position in the caller's CSR of each edge of the sorted CSR."""
        deg = np.diff(self.sorted_indptr)
        starts = np.repeat(self.indptr[:-1][self.order] - self.sorted_indptr[:-1], deg)
        return np.arange(self.sorted_indptr[-1], dtype=np.int64) + starts

    @property
    def indices(self) -> np.ndarray:
        if self._indices is None:
            self._derive_caller()
        return self._indices

    @property
    def distances(self) -> np.ndarray:
        if self._distances is None:
            self._derive_caller()
        return self._distances

    @property
    def sorted_ranks(self) -> np.ndarray:
        if self._sorted_ranks is None:
            rank = np.empty(len(self), dtype=np.int32)
            rank[self.order] = np.arange(len(self), dtype=np.int32)
            object.__setattr__(self, "_sorted_ranks", rank[self._indices[self._caller_edges()]])
        return self._sorted_ranks

    @property
    def sorted_distances(self) -> np.ndarray:
        if self._sorted_distances is None:
            object.__setattr__(self, "_sorted_distances", self._distances[self._caller_edges()])
        return self._sorted_distances

    def _derive_caller(self) -> None:
        n, nnz = len(self), self.n_edges
        indices = np.empty(nnz, dtype=np.int32)
        distances = np.empty(nnz, dtype=np.float32)
        if self.k is not None and nnz == n * self.k:
            _knn_kernels.unsort_rows(self._sorted_ranks.reshape(n, self.k), self._sorted_distances.reshape(n, self.k),
                              self.order, indices.reshape(n, self.k), distances.reshape(n, self.k))
        else:
            edges = self._caller_edges()
            indices[edges] = self.order[self._sorted_ranks]
            distances[edges] = self._sorted_distances
        object.__setattr__(self, "_indices", indices)
        object.__setattr__(self, "_distances", distances)

    def __len__(self) -> int:
        return int(self.indptr.shape[0] - 1)

    @property
    def n_edges(self) -> int:
        """Number of stored (row, neighbour) pairs, self pairs included."""
        return int(self.indptr[-1])

    def degrees(self) -> np.ndarray:
        """(N,) int64 row lengths (the point itself included)."""
        return np.diff(self.indptr)

    def neighbors(self, i: int) -> np.ndarray:
        """Neighbour rows of point ``i`` (itself first)."""
        return self.indices[self.indptr[i]:self.indptr[i + 1]]

    def rows(self) -> np.ndarray:
        """(nnz,) int64 row of each stored pair (the CSR row index expanded)."""
        return np.repeat(np.arange(len(self), dtype=np.int64), self.degrees())

    def as_dense(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, k) views of ``indices`` and ``distances`` for a kNN graph."""
        if self.k is None or self.n_edges != len(self) * self.k:
            raise ValidationError("graph: as_dense() needs a kNN graph with k neighbours in every row")
        return self.indices.reshape(-1, self.k), self.distances.reshape(-1, self.k)

    def to_scipy(self, *, drop_self: bool = True):
        """scipy.sparse.csr_matrix (N, N) of distances; self pairs dropped by default.

        A zero distance between two distinct duplicated points is stored as an explicit zero.
        """
        from scipy.sparse import csr_matrix
        rows = self.rows()
        keep = rows != self.indices if drop_self else slice(None)
        return csr_matrix((self.distances[keep], (rows[keep], self.indices[keep])), shape=(len(self), len(self)))

    def subgraph(self, mask: Any) -> "NeighborGraph":
        """The graph of the points where ``mask`` (N,) bool is True, rows renumbered.

        Neighbours outside the mask are dropped, so rows may get shorter than ``k``; this is
        the cheap alternative to a new search after outlier removal.
        """
        mask = np.asarray(mask)
        if mask.shape != (len(self),) or mask.dtype != bool:
            raise ValidationError(f"mask: expected shape ({len(self)},) bool, got {mask.shape} {mask.dtype}")
        new_id = np.full(len(self), -1, dtype=np.int64)
        new_id[mask] = np.arange(int(mask.sum()))
        rows = self.rows()
        keep = mask[rows] & mask[self.indices]
        indptr = np.zeros(int(mask.sum()) + 1, dtype=np.int64)
        np.cumsum(np.bincount(new_id[rows[keep]], minlength=len(indptr) - 1), out=indptr[1:])
        order = new_id[self.order[mask[self.order]]]
        return NeighborGraph(indptr, new_id[self.indices[keep]].astype(np.int32), self.distances[keep], order,
                             k=None, radius_m=self.radius_m)


class SpatialGraph(NamedTuple):
    """The neighbour lists of a graph in its spatial numbering only (what the compiled
    kernels read; see :class:`NeighborGraph`), for internal searches that need no more.

    Examples
    --------
    >>> g = knn_graph(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]), k=2)
    >>> s = SpatialGraph(g.order, g.sorted_indptr, g.sorted_ranks)
    >>> len(s), s.sorted_indptr.tolist(), s.sorted_ranks.tolist()
    (4, [0, 2, 4, 6, 8], [0, 1, 1, 0, 2, 1, 3, 2])
    """

    order: np.ndarray
    sorted_indptr: np.ndarray
    sorted_ranks: np.ndarray

    def __len__(self) -> int:
        return int(self.order.shape[0])


def _xyz(points: Any, name: str = "xyz") -> np.ndarray:
    if isinstance(points, PointCloud):
        return points.xyz
    return as_points(points, name=name)


class _Grid:
    """Z-sorted points with their cells (shared by the kNN and radius search).

    Cells are those of the local frame ``xyz - origin``; ``points`` are in that frame when
    ``local``, else in the caller's (what the kNN search takes its distances in, so that a
    subset of the points gets the same distances bit for bit). ``tol`` (metres) bounds the
    local frame's rounding against the caller's, cell assignment included.
    """

    def __init__(self, xyz: np.ndarray, h: float, hashed: bool = True, local: bool = True):
        origin, upper = _grid.bounds(xyz) if len(xyz) else (np.zeros(3), np.zeros(3))
        extent = float((upper - origin).max())
        limit = 2 ** _grid.MORTON_BITS - 2 * (_grid.MAX_RING + 2)
        self.h = max(h, extent / limit, np.finfo(np.float64).tiny)
        self.origin = origin
        self.tol = 32.0 * np.finfo(np.float64).eps * max(extent, self.h)
        self.order, self.codes = _grid.radix_argsort(_grid.cell_codes(xyz, origin, self.h))
        self.points = _grid.take_local(xyz, self.order, origin if local else np.zeros(3))
        if hashed:
            self.start, self.keys, self.table, self.bits = _grid.build_cells(self.codes)


def spatial_order(xyz: Any) -> np.ndarray:
    """(N,) int64 permutation that sorts the points along a Z-order (Morton) curve.

    A cloud sorted once, ``cloud = cloud[spatial_order(cloud)]``, keeps neighbours close in
    memory for code that walks the caller's rows. This module's kernels already work in this
    order internally, so for them it changes little (1M points: ``compute_features`` on a
    given graph 0.22 s instead of 0.27 s, ``benchmarks/refine.py --order sorted``).

    Examples
    --------
    >>> spatial_order(np.array([[1.0, 1, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0]])).tolist()
    [1, 2, 3, 0]
    """
    points = _xyz(xyz)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    origin, upper = _grid.bounds(points)
    extent = float((upper - origin).max())
    h = extent / (2 ** _grid.MORTON_BITS - 1) if extent > 0 else 1.0
    return _grid.radix_argsort(_grid.cell_codes(points, origin, h))[0]


#: The kNN cells come in levels of side h / 2, h and 2 h around the estimated h
#: (:func:`_cell_size_for_knn`); a cell is split while its 3x3x3 block holds more than
#: ``KNN_DESCEND * k`` points, so dense and sparse parts of a scan both get fitting cells.
KNN_FINER_LEVELS = 1
KNN_COARSER_LEVELS = 1
KNN_DESCEND = 10


def _cell_size_for_knn(xyz: np.ndarray, k: int) -> float:
    """A cell side of 1.25 median k-NN radius, measured exactly on a sample of the points.

    Up to 200k points: the k-th distance of 2000 random points. Beyond, a random 1 % of the
    points cannot tell (its spacing is 10x the one sought, and extrapolating by a fitted
    dimension came out 20 % short at 10M points of surfaces and clutter), so whole cubes are
    sampled instead: about 100k points in randomly chosen cubes of side 12 guessed radii,
    queried from their inner halves, where the full-density neighbourhood is complete.
    """
    from scipy.spatial import cKDTree
    n = xyz.shape[0]
    rng = np.random.default_rng(0)
    k = min(k, n)
    if n <= 200_000:
        return 1.25 * _median_kth(cKDTree(xyz), xyz[rng.choice(n, min(n, 2000), replace=False)], k)
    guess = _extrapolated_kth(xyz, k, rng)
    origin = _grid.bounds(xyz)[0]
    side = 12.0 * guess
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    sub = xyz[_grid.cube_sample(xyz, origin, rotation, side, 100_000 / n)]
    frac = (((sub - origin) @ rotation.T) / side) % 1.0
    inner = sub[(np.abs(frac - 0.5) < 0.25).all(axis=1)]
    if len(sub) < k or len(inner) < 200:
        return 1.25 * guess
    r = _median_kth(cKDTree(sub), inner[rng.choice(len(inner), min(len(inner), 2000), replace=False)], k)
    return 1.25 * (r if r < 0.25 * side else guess)


def _median_kth(tree: Any, queries: np.ndarray, k: int) -> float:
    d, _ = tree.query(queries, k=k)
    r = float(np.median(np.asarray(d).reshape(len(queries), k)[:, -1]))
    return r if np.isfinite(r) and r > 0 else 1.0


def _extrapolated_kth(xyz: np.ndarray, k: int, rng: np.random.Generator) -> float:
    """Median k-NN radius guessed from a random 100k subsample (r scales as count^(1/d))."""
    from scipy.spatial import cKDTree
    n = xyz.shape[0]
    m = 100_000
    sub = xyz[rng.choice(n, m, replace=False)]
    d, _ = cKDTree(sub - sub.min(axis=0)).query(sub[rng.choice(m, 2000, replace=False)] - sub.min(axis=0), k=17)
    r4, r16 = float(np.median(d[:, 4])), float(np.median(d[:, 16]))
    dim = np.clip(np.log(4.0) / np.log(r16 / r4), 1.0, 3.0) if r4 > 0 and r16 > r4 else 2.0
    r = r4 * (k * m / n / 4.0) ** (1.0 / dim)
    return r if np.isfinite(r) and r > 0 else 1.0


def knn_graph(xyz: Any, *, k: int = 20) -> NeighborGraph:
    """Exact k-nearest-neighbour graph (the point itself counts as its first neighbour).

    Parameters
    ----------
    xyz : (N, 3) float64 array or PointCloud, metres.
    k : neighbours per point, itself included (as pgeof and Open3D's ``KDTreeSearchParamKNN``);
        1 <= k <= N.

    Returns
    -------
    NeighborGraph with ``k`` entries per row: the point itself, then the others by ascending
    (distance, input row): at equal distance the lower row comes first, so the rows and their
    order depend only on the coordinates and their row order, not on the cloud's extent or
    on points far away (a tile of the cloud gets the same rows). Distances are those of
    ``scipy.spatial.cKDTree`` on the same coordinates (float64 differences of the caller's
    coordinates, stored as float32).

    Raises
    ------
    ValidationError
        ``k`` not in 1..N, or NaN / inf coordinates.

    Examples
    --------
    >>> g = knn_graph(np.array([[0.0, 0, 0], [0, 0, 1], [0, 0, 3], [0, 0, 7]]), k=3)
    >>> g.as_dense()[0].tolist()
    [[0, 1, 2], [1, 0, 2], [2, 1, 0], [3, 2, 1]]
    """
    return _knn(_xyz(xyz), k)[0]


def _knn(xyz: np.ndarray, k: int, *, distances: bool = True) -> tuple[Any, np.ndarray]:
    """:func:`knn_graph` and the (N, 3) points in its spatial order (the caller's frame).

    With ``distances=False`` (kernels that only read the neighbour lists) no distance is
    stored and a :class:`SpatialGraph` comes back instead (10M points: 800 MB less).
    """
    n = xyz.shape[0]
    k = positive_int(k, name="k")
    if k > n:
        raise ValidationError(f"k: expected at most the number of points ({n:,}), got {k}")
    grid = _Grid(xyz, _cell_size_for_knn(xyz, k) / 2 ** KNN_FINER_LEVELS, hashed=False, local=False)
    nlev = KNN_FINER_LEVELS + KNN_COARSER_LEVELS + 1
    levels = [_grid.cell_slices(grid.codes, lv) for lv in range(nlev)]
    children = [np.zeros(0, np.int32)] + [
        _knn_kernels.child_table(np.searchsorted(levels[lv - 1][0], levels[lv][0]), levels[lv - 1][1]) for lv in range(1, nlev)]
    so = np.cumsum([0] + [len(start) for start, _ in levels])
    co = np.cumsum([0] + [len(c) for c in children])
    top_keys = levels[-1][1]
    top_table, top_bits = _grid.hash_cells(top_keys)
    start_all, child_all = np.concatenate([start for start, _ in levels]), np.concatenate(children)
    del levels, children
    grid.codes = None  # 8 bytes a point less while the kernel runs; the rare far points recompute them
    ranks = np.empty((n, k), dtype=np.int32)  # row t: point order[t]
    dist = np.empty((n if distances else 0, k), dtype=np.float32)
    pending = np.empty(n, dtype=np.bool_)
    _knn_kernels.knn_kernel(grid.points, grid.origin, grid.tol, grid.order, grid.h, start_all, so, child_all, co,
                            top_keys, top_table, top_bits, k, _grid.MAX_RING, KNN_DESCEND, ranks, dist, pending)
    del start_all, child_all
    todo = np.flatnonzero(pending)
    shift = nlev - 1
    codes = _grid.cell_codes(grid.points, grid.origin, grid.h) if todo.size else None  # sorted already
    while todo.size and shift + 3 <= 18:
        # far from everything: search again on cells 8x, 64x, ... wider (same sort order)
        shift += 3
        start, keys, table, bits = _grid.build_cells(codes, shift)
        still = np.empty(todo.size, dtype=np.bool_)
        _knn_kernels.knn_points_kernel(grid.points, grid.origin, grid.tol, grid.order, todo, start, keys, table, bits,
                                       1.0 / grid.h, grid.h, shift, k, _grid.MAX_RING, ranks, dist, still)
        todo = todo[still]
    if todo.size:
        _finish_with_tree(grid, todo, k, ranks, dist)
    indptr = np.arange(0, n * k + 1, k, dtype=np.int64)
    if not distances:
        return SpatialGraph(grid.order, indptr, ranks.reshape(-1)), grid.points
    graph = NeighborGraph(indptr, None, None, grid.order, k=k, sorted_indptr=indptr,
                          sorted_ranks=ranks.reshape(-1), sorted_distances=dist.reshape(-1))
    return graph, grid.points


def _finish_with_tree(grid: _Grid, sorted_rows: np.ndarray, k: int, ranks: np.ndarray,
                      distances: np.ndarray) -> None:
    """Exact kNN by cKDTree for the few points the grid rings did not certify (far outliers),
    with the kernels' order: itself, then (distance, input row); the tree is asked for more
    neighbours until all those as far as the k-th are in."""
    from scipy.spatial import cKDTree
    tree = cKDTree(grid.points)
    n = len(grid.points)
    for t in sorted_rows:
        p = grid.points[t]
        m = k
        while True:
            _, j = tree.query(p, k=m)
            j = np.atleast_1d(j)
            diff = grid.points[j] - p
            d2 = (diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2]  # as the kernels
            d2[j == t] = -1.0
            kth = np.partition(d2, k - 1)[k - 1]
            if m >= n or d2.max() > kth:
                break
            m = min(n, 2 * m)
        pick = np.lexsort((grid.order[j], d2))[:k]
        ranks[t] = j[pick]
        if len(distances):
            distances[t] = np.sqrt(np.maximum(d2[pick], 0.0))


def radius_graph(xyz: Any, *, radius_m: float, max_neighbors: int | None = None) -> NeighborGraph:
    """All neighbours within ``radius_m`` (inclusive) of every point, the point itself first.

    Parameters
    ----------
    xyz : (N, 3) float64 array or PointCloud, metres.
    radius_m : search radius in metres (> 0).
    max_neighbors : keep at most this many per row (the nearest, the point included); None
        keeps all.

    Returns
    -------
    NeighborGraph with rows of varying length, ascending distance.

    Examples
    --------
    >>> g = radius_graph(np.array([[0.0, 0, 0], [0.5, 0, 0], [2, 0, 0]]), radius_m=1.0)
    >>> g.degrees().tolist(), g.neighbors(0).tolist(), g.neighbors(2).tolist()
    ([2, 2, 1], [0, 1], [2])
    """
    xyz = _xyz(xyz)
    r = positive(radius_m, name="radius_m")
    if max_neighbors is not None:
        max_neighbors = positive_int(max_neighbors, name="max_neighbors")
    n = xyz.shape[0]
    if n == 0:
        return NeighborGraph(np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0, np.float32),
                             np.zeros(0, np.int64), radius_m=r)
    grid = _Grid(xyz, r)  # cells at least as wide as the radius: 27 cover it
    offsets = _grid.block_offsets(1)
    r2 = r * r
    counts_sorted = np.empty(n, dtype=np.int64)
    _grid.radius_count_kernel(grid.points, grid.start, grid.keys, grid.table, grid.bits, grid.h, r2, offsets,
                              counts_sorted)
    counts = np.empty(n, dtype=np.int64)
    counts[grid.order] = counts_sorted
    if max_neighbors is not None:
        counts = np.minimum(counts, max_neighbors)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(indptr[-1], dtype=np.int32)
    sorted_indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts[grid.order], out=sorted_indptr[1:])
    ranks = np.empty(indptr[-1], dtype=np.int32)
    distances = np.empty(indptr[-1], dtype=np.float32)
    _grid.radius_fill_kernel(grid.points, grid.order, grid.start, grid.keys, grid.table, grid.bits, grid.h, r2,
                             offsets, counts_sorted, indptr, sorted_indptr, indices, ranks, distances)
    sorted_distances = np.empty(indptr[-1], dtype=np.float32)
    graph = NeighborGraph(indptr, indices, distances, grid.order, radius_m=r, sorted_indptr=sorted_indptr,
                          sorted_ranks=ranks, sorted_distances=sorted_distances)
    sorted_distances[:] = distances[graph._caller_edges()]
    return graph


# --- outlier removal ----------------------------------------------------------------------------

def _check_graph(graph: Any) -> NeighborGraph:
    if not isinstance(graph, NeighborGraph):
        raise ValidationError(f"graph: expected a NeighborGraph (knn_graph / radius_graph), got {type(graph).__name__}")
    return graph


def nearest_distance(graph: NeighborGraph) -> np.ndarray:
    """(N,) float32 distance from each point to its nearest other point; +inf where none.

    Examples
    --------
    >>> nearest_distance(knn_graph(np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]]), k=2)).tolist()
    [1.0, 1.0, 2.0]
    """
    graph = _check_graph(graph)
    deg = graph.degrees()
    out = np.full(len(graph), np.inf, dtype=np.float32)
    has = deg > 1
    out[has] = graph.distances[graph.indptr[:-1][has] + 1]
    return out


def distance_inliers(graph: NeighborGraph, *, max_distance_m: float) -> np.ndarray:
    """(N,) bool, False where the nearest other point is farther than ``max_distance_m``.

    The bridge paper's check: "the minimal distance of a point to its neighbours exceeds a
    pre-defined threshold".

    Examples
    --------
    >>> g = knn_graph(np.array([[0.0, 0, 0], [0.1, 0, 0], [5, 0, 0]]), k=2)
    >>> distance_inliers(g, max_distance_m=0.5).tolist()
    [True, True, False]
    """
    limit = positive(max_distance_m, name="max_distance_m")
    return nearest_distance(graph) <= limit


def statistical_inliers(graph: NeighborGraph, *, std_ratio: float = 2.0) -> np.ndarray:
    """(N,) bool statistical outlier removal (PCL / Open3D ``remove_statistical_outlier``).

    A point is kept when the mean distance to its neighbours (the point itself not counted) is
    below ``mean + std_ratio * std`` of that mean over all points (sample std). With a kNN
    graph of ``k = nb_neighbors`` it keeps the same points as Open3D's
    ``remove_statistical_outlier(nb_neighbors, std_ratio)``, whose KNN also holds the point
    itself, except that Open3D also drops points whose neighbours all coincide with them.

    Examples
    --------
    >>> xyz = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [9, 9, 0]])
    >>> statistical_inliers(knn_graph(xyz, k=3), std_ratio=1.0).tolist()
    [True, True, True, True, False]
    """
    graph = _check_graph(graph)
    ratio = positive(std_ratio, name="std_ratio", allow_zero=True)
    deg = graph.degrees() - 1
    sums = np.add.reduceat(graph.distances.astype(np.float64), graph.indptr[:-1]) if graph.n_edges else np.zeros(len(graph))
    sums[deg < 0] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / deg
    ok = deg > 0
    if not ok.any():
        return np.zeros(len(graph), dtype=bool)
    mu = mean[ok].mean()
    sigma = mean[ok].std(ddof=1) if ok.sum() > 1 else 0.0
    return ok & (mean < mu + ratio * sigma)


def radius_inliers(graph: NeighborGraph, *, min_neighbors: int = 2) -> np.ndarray:
    """(N,) bool, True where a radius graph row has at least ``min_neighbors`` other points.

    Open3D's ``remove_radius_outlier(nb_points, radius)`` keeps the same points for
    ``nb_points = min_neighbors`` (it counts the point itself and asks for more than ``nb_points``).

    Examples
    --------
    >>> g = radius_graph(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [4, 0, 0]]), radius_m=0.15)
    >>> radius_inliers(g, min_neighbors=1).tolist()
    [True, True, True, False]
    """
    graph = _check_graph(graph)
    if graph.radius_m is None:
        raise ValidationError("graph: radius_inliers needs a radius graph (radius_graph), got a kNN graph")
    m = positive_int(min_neighbors, name="min_neighbors", allow_zero=True)
    return graph.degrees() - 1 >= m


def radius_counts(xyz: Any, *, radius_m: float) -> np.ndarray:
    """(N,) int64 number of points within ``radius_m`` (inclusive) of each point, itself included.

    The counting half of :func:`radius_graph` (same grid, no rows kept): what radius outlier
    removal needs, without the memory of the neighbour lists.

    Examples
    --------
    >>> radius_counts(np.array([[0.0, 0, 0], [0.5, 0, 0], [2, 0, 0]]), radius_m=1.0).tolist()
    [2, 2, 1]
    """
    xyz = _xyz(xyz)
    r = positive(radius_m, name="radius_m")
    n = xyz.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    grid = _Grid(xyz, r)
    counts_sorted = np.empty(n, dtype=np.int64)
    _grid.radius_count_kernel(grid.points, grid.start, grid.keys, grid.table, grid.bits, grid.h, r * r,
                              _grid.block_offsets(1), counts_sorted)
    counts = np.empty(n, dtype=np.int64)
    counts[grid.order] = counts_sorted
    return counts
