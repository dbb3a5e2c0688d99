"""Merging small segments into their largest neighbour (depth-camera paper, section 4.1)."""

from __future__ import annotations

import heapq
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive_int
from crossdomain.refine.neighbors import NeighborGraph


def segment_adjacency(segment_ids: np.ndarray, graph: NeighborGraph) -> np.ndarray:
    """(M, 2) int64 unique unordered pairs (a < b) of segments joined by a graph pair.

    Examples
    --------
    >>> from crossdomain.refine.neighbors import knn_graph
    >>> graph = knn_graph(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]), k=2)
    >>> segment_adjacency(np.array([0, 0, 1, 2]), graph).tolist()
    [[0, 1], [1, 2]]
    >>> segment_adjacency(np.array([0, 0, 1, -1]), graph).tolist()
    [[0, 1]]
    """
    rows = graph.rows()
    a = segment_ids[rows]
    b = segment_ids[graph.indices]
    keep = (a >= 0) & (b >= 0) & (a != b)
    pairs = np.stack([np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])], axis=1).astype(np.int64)
    return np.unique(pairs, axis=0) if len(pairs) else np.zeros((0, 2), np.int64)


def merge_small_segments(segment_ids: Any, graph: NeighborGraph, *, min_size: int) -> np.ndarray:
    """Merge every segment smaller than ``min_size`` points into its largest neighbouring segment.

    Small segments are taken smallest first (ties: lower id); each joins the adjacent segment
    with the most points at that moment (ties: lower id), whose id the merged points take. A
    merge adds the neighbours of the merged segment, and a segment that grows past
    ``min_size`` by merges is no longer small. A small segment with no neighbour stays as it
    is; points with id -1 are no segment and are left alone.

    Parameters
    ----------
    segment_ids : (N,) int segment ids, -1 for none.
    graph : NeighborGraph of the same points (adjacency of segments).
    min_size : segments with fewer points than this are merged.

    Returns
    -------
    (N,) int32 segment ids (a subset of the input ids; not renumbered).

    Examples
    --------
    >>> from crossdomain.refine.neighbors import knn_graph
    >>> xyz = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3.5, 0, 0], [4.2, 0, 0], [9, 0, 0]])
    >>> merge_small_segments([0, 0, 0, 1, 2, -1], knn_graph(xyz, k=3), min_size=2).tolist()
    [0, 0, 0, 0, 0, -1]
    """
    ids = np.asarray(segment_ids)
    if not isinstance(graph, NeighborGraph):
        raise ValidationError(f"graph: expected a NeighborGraph, got {type(graph).__name__}")
    if ids.shape != (len(graph),) or not np.issubdtype(ids.dtype, np.integer):
        raise ValidationError(f"segment_ids: expected ({len(graph)},) integers, got {ids.shape} {ids.dtype}")
    if ids.size and ids.min() < -1:
        raise ValidationError(f"segment_ids: expected ids >= -1, got {ids.min()}")
    min_size = positive_int(min_size, name="min_size")
    ids = ids.astype(np.int64)
    out = ids.astype(np.int32, copy=True)
    if not (ids >= 0).any():
        return out
    nseg = int(ids.max()) + 1
    size = np.bincount(ids[ids >= 0], minlength=nseg).astype(np.int64)
    adjacency: list[set[int]] = [set() for _ in range(nseg)]
    for a, b in segment_adjacency(ids, graph):
        adjacency[a].add(int(b))
        adjacency[b].add(int(a))
    parent = np.arange(nseg)

    def find(s: int) -> int:
        root = s
        while parent[root] != root:
            root = parent[root]
        while parent[s] != root:
            parent[s], s = root, parent[s]
        return root

    heap = [(int(size[s]), s) for s in range(nseg) if 0 < size[s] < min_size]
    heapq.heapify(heap)
    while heap:
        sz, s = heapq.heappop(heap)
        if find(s) != s or size[s] != sz or size[s] >= min_size:
            continue
        neighbours = {find(t) for t in adjacency[s]} - {s}
        adjacency[s] = neighbours
        if not neighbours:
            continue
        target = min(neighbours, key=lambda t: (-size[t], t))
        parent[s] = target
        size[target] += size[s]
        small, big = sorted((adjacency[s], adjacency[target]), key=len)
        big |= small  # entries may name merged segments; find() resolves them when read
        adjacency[target], adjacency[s] = big, set()
        if size[target] < min_size:
            heapq.heappush(heap, (int(size[target]), target))
    roots = np.array([find(s) for s in range(nseg)], dtype=np.int64)
    inside = ids >= 0
    out[inside] = roots[ids[inside]]
    return out
