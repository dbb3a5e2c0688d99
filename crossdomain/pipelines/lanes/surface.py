"""The road surface as one continuous piece, and each voxel's height above it.

The tiles' RANSAC planes (:func:`.stages.road_surface`) keep everything within their band
(0.1 m): the foot of a kerb, a grass verge 0.1 m up, the lowest rail of a guardrail, a whole
tile of verge whose own plane meets the road's within the band. Real paint is flush with the
asphalt (a few millimetres), and the asphalt is continuous. :func:`continuous_surface` cuts the
road voxels into 1 m cells, takes each cell's surface height (the median of its voxels' heights
above their tile plane, added to that plane at the cell's centroid), links cells up to
``link_m`` apart whose surface heights agree within ``max_step_m`` once the slope of their
planes is allowed for (so a kerb, a verge or a car roof is a step, and a sloped road is not),
keeps the largest linked piece and, in it, the voxels within ``max_height_m`` of their cell's
surface. A cell whose voxels spread over more than ``2 max_height_m`` in height (10th to 90th
percentile: the side of a car, a kerb's face) links nothing, so no chain of small steps climbs a
vertical face. ``link_m`` spans the gaps between the rings of a spinning lidar on the ground (1.3-2.5 m
at 10-25 m for a 32- or 64-beam sensor), which would otherwise split the surface ring by ring.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.validation import as_points, positive


def continuous_surface(points: Any, planes: Any, plane_of: Any, *, cell_m: float = 1.0, link_m: float = 3.0,
                       max_step_m: float = 0.05, max_height_m: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
    """The road voxels on the largest continuous surface, and their height above it.

    Parameters
    ----------
    points : (N, 3) float64 road voxels (inliers of their tile planes), metres, z up.
    planes : (T, 4) float64 tile planes ``(n_x, n_y, n_z, d)``, ``n_z > 0``.
    plane_of : (N,) int64 the plane of each point.
    cell_m : side of the cells whose median height is the local surface.
    link_m : cells whose centroids lie this close are compared.
    max_step_m : largest step between two linked cells' surfaces (after their planes' slope).
    max_height_m : largest height of a voxel above (or below) its cell's surface.

    Returns
    -------
    on_surface : (N,) bool.
    height_m : (N,) float64 height above the local surface (every point; meaningful where the
        cell is on the surface).

    Examples
    --------
    >>> xy = np.stack(np.meshgrid(np.arange(0, 10, 0.25), np.arange(0, 6, 0.25)), -1).reshape(-1, 2)
    >>> z = np.where(xy[:, 1] > 4.6, 0.12, 0.0)                    # a kerb 0.12 m up at y = 4.6 m
    >>> on, h = continuous_surface(np.column_stack([xy, z]), np.array([[0, 0, 1.0, 0]]), np.zeros(len(xy), int))
    >>> bool(on[xy[:, 1] < 4].all()), bool(on[xy[:, 1] > 5].any())
    (True, False)
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    points = as_points(points, name="points")
    planes = np.asarray(planes, np.float64).reshape(-1, 4)
    plane_of = np.asarray(plane_of, np.int64)
    cell = positive(cell_m, name="cell_m")
    link = positive(link_m, name="link_m")
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, bool), np.zeros(0)
    pl = planes[plane_of]
    residual = (np.einsum("ij,ij->i", points, pl[:, :3]) + pl[:, 3]) / pl[:, 2]  # above the tile plane, along z
    ij = np.floor((points[:, :2] - points[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = _by_cell_then_value(key, residual)
    sk = key[order]
    starts = np.flatnonzero(np.concatenate([[True], sk[1:] != sk[:-1]]))
    counts = np.diff(np.append(starts, n))
    mid = order[starts + (counts - 1) // 2]              # each cell's median voxel
    cell_of = np.empty(n, np.int64)
    cell_of[order] = np.repeat(np.arange(len(starts)), counts)
    centroid = np.stack([np.bincount(cell_of, points[:, k], len(starts)) for k in (0, 1)], axis=1) / counts[:, None]
    cp = pl[mid]
    gradient = -cp[:, :2] / cp[:, 2:3]                   # dz/dx, dz/dy of each cell's plane
    level = residual[mid] - (cp[:, 3] + np.einsum("ij,ij->i", centroid, cp[:, :2])) / cp[:, 2]  # surface z at the centroid
    # a cell whose voxels spread over more than twice max_height_m holds a vertical face (a car's
    # side, a kerb): it links nothing, so no chain of small steps climbs it
    lo_r = residual[order[starts + (counts - 1) // 10]]
    hi_r = residual[order[starts + (9 * (counts - 1)) // 10]]
    flat = (hi_r - lo_r) <= 2 * max_height_m
    pairs = cKDTree(centroid).query_pairs(link, output_type="ndarray")
    if len(pairs):
        pairs = pairs[flat[pairs[:, 0]] & flat[pairs[:, 1]]]
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        slope = (gradient[a] + gradient[b]) / 2
        step = level[b] - level[a] - np.einsum("ij,ij->i", slope, centroid[b] - centroid[a])
        pairs = pairs[np.abs(step) <= max_step_m]
    m = len(starts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m)) if len(pairs) else \
        coo_matrix((m, m))
    _, piece = connected_components(graph, directed=False)
    largest = int(np.argmax(np.bincount(piece, weights=counts)))
    height = residual - residual[mid][cell_of]
    on = (piece[cell_of] == largest) & (np.abs(height) <= max_height_m)
    return on, height


def local_level(xy: Any, values: Any, *, cell_m: float = 1.0, radius_m: float = 3.0) -> np.ndarray:
    """(N,) the local asphalt level of each road voxel: the median, over the cells of ``cell_m``
    whose centroids lie within ``radius_m`` of its cell's (itself included), of their median
    ``values`` (a bright kerb or verge cell beside the road does not lift it).

    Paint is brighter than the asphalt *beside it*; a spinning lidar's intensity falls with range
    and rises on the rings nearest to it, so one level for a whole scan makes the near rings
    bright arcs and misses faint paint far out. Paint covers a few percent of any cell
    neighbourhood, so the cells' medians are asphalt.

    Examples
    --------
    >>> xy = np.column_stack([np.arange(0, 20, 0.1), np.zeros(200)])
    >>> level = local_level(xy, np.where(xy[:, 0] < 10, 0.2, 0.4))         # a darker half
    >>> float(level[0]), float(level[-1])
    (0.2, 0.4)
    """
    from scipy.spatial import cKDTree

    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    values = np.asarray(values, np.float64)
    n = len(xy)
    if n == 0:
        return np.zeros(0)
    ij = np.floor((xy - xy.min(axis=0)) / positive(cell_m, name="cell_m")).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = _by_cell_then_value(key, values)
    sk = key[order]
    starts = np.flatnonzero(np.concatenate([[True], sk[1:] != sk[:-1]]))
    counts = np.diff(np.append(starts, n)).astype(np.float64)
    lo, hi = order[starts + (np.diff(np.append(starts, n)) - 1) // 2], order[starts + np.diff(np.append(starts, n)) // 2]
    median = (values[lo] + values[hi]) / 2
    cell_of = np.empty(n, np.int64)
    cell_of[order] = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, n)))
    centroid = np.stack([np.bincount(cell_of, xy[:, k], len(starts)) for k in (0, 1)], axis=1) / counts[:, None]
    pairs = cKDTree(centroid).query_pairs(positive(radius_m, name="radius_m"), output_type="ndarray")
    m = len(starts)
    a = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(m)]) if len(pairs) else np.arange(m)
    b = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(m)]) if len(pairs) else np.arange(m)
    row_order = np.lexsort((median[b], a))          # each cell's neighbours by their median
    rows = a[row_order]
    first = np.searchsorted(rows, np.arange(m))
    size = np.diff(np.append(first, len(rows)))
    level = (median[b[row_order][first + (size - 1) // 2]] + median[b[row_order][first + size // 2]]) / 2
    return level[cell_of]


def _by_cell_then_value(key: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The order of ``np.lexsort((values, key))`` (by cell, then value) from one float argsort of
    ``2 key + values scaled into [0, 1)``: 7x faster on 170k road voxels; values closer than about
    1e-9 of their range may swap, which moves no median that matters here."""
    lo, hi = float(values.min()), float(values.max())
    scaled = (values - lo) * (0.999 / (hi - lo)) if hi > lo else np.zeros(len(values))
    return np.argsort(key * 2.0 + scaled)

