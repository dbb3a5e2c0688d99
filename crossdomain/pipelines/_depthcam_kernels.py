"""Compiled kernels of :mod:`crossdomain.pipelines.depthcam` (plain arrays in and out).

- ``window_knn_mean``: mean distance to the k nearest points among a pixel window of an
  organised cloud (the neighbour search of statistical outlier removal on depth images, the way
  PCL's ``OrganizedNeighbor`` searches a projected window instead of a tree);
- ``grow``: seeded growth on a CSR graph, a multi-source Dijkstra whose fronts carry their seed's
  label and may only enter a node whose depth is within the threshold of that seed's depth, with
  new seeds planted (best score first) in whatever no front reached, until every node has a label.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def window_knn_mean(grid, xyz, offsets, k, out):  # pragma: no cover - compiled
    """out[i] = mean distance from point i to its k nearest points among the pixels at
    ``offsets`` (dr, dc) around its own (sorted by pixel distance); NaN with fewer than k."""
    h, w = grid.shape
    n_off = offsets.shape[0]
    for r in prange(h):
        best = np.empty(k)
        for c in range(w):
            i = grid[r, c]
            if i < 0:
                continue
            m = 0
            x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
            for o in range(n_off):
                rr = r + offsets[o, 0]
                cc = c + offsets[o, 1]
                if rr < 0 or rr >= h or cc < 0 or cc >= w:
                    continue
                j = grid[rr, cc]
                if j < 0:
                    continue
                dx = xyz[j, 0] - x
                dy = xyz[j, 1] - y
                dz = xyz[j, 2] - z
                d = dx * dx + dy * dy + dz * dz      # squared until the k best are known
                if m < k:
                    p = m
                    m += 1
                elif d < best[k - 1]:
                    p = k - 1
                else:
                    continue
                while p > 0 and best[p - 1] > d:
                    best[p] = best[p - 1]
                    p -= 1
                best[p] = d
            if m < k:
                out[i] = np.nan
            else:
                s = 0.0
                for q in range(k):
                    s += np.sqrt(best[q])
                out[i] = s / k


@njit(cache=True)
def voxel_ids(xyz, origin, size_m, ids):  # pragma: no cover - compiled
    """ids[i] = voxel of point i (cube ``floor((p - origin) / size_m)``), numbered in order of
    first appearance (open-addressing hash); returns the number of voxels."""
    n = xyz.shape[0]
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    table_key = np.empty((size, 3), np.int64)
    table_id = np.full(size, -1, np.int64)
    count = 0
    la, lb, lc, lid = np.int64(-1), np.int64(-1), np.int64(-1), np.int64(-1)
    for i in range(n):
        a = np.int64(np.floor((xyz[i, 0] - origin[0]) / size_m))
        b = np.int64(np.floor((xyz[i, 1] - origin[1]) / size_m))
        c = np.int64(np.floor((xyz[i, 2] - origin[2]) / size_m))
        if a == la and b == lb and c == lc:  # consecutive points (pixels of a row) share voxels
            ids[i] = lid
            continue
        h = (a * 73856093) ^ (b * 19349663) ^ (c * 83492791)
        slot = (h ^ (h >> 17)) & mask
        while True:
            t = table_id[slot]
            if t < 0:
                table_id[slot] = count
                table_key[slot, 0], table_key[slot, 1], table_key[slot, 2] = a, b, c
                ids[i] = count
                count += 1
                break
            if table_key[slot, 0] == a and table_key[slot, 1] == b and table_key[slot, 2] == c:
                ids[i] = t
                break
            slot = (slot + 1) & mask
        la, lb, lc, lid = a, b, c, ids[i]
    return count


@njit(cache=True)
def voxel_means(rows, ids, n_voxels, xyz, depth, colors):  # pragma: no cover - compiled
    """Per voxel: mean xyz (V, 3), mean depth (V,), mean colour / 255 (V, 3) (zeros when
    ``colors`` has no rows) and the point count (V,), over the points ``rows`` with voxel ``ids``."""
    centroids = np.zeros((n_voxels, 3))
    vdepth = np.zeros(n_voxels)
    vcolor = np.zeros((n_voxels, 3))
    counts = np.zeros(n_voxels)
    has_colors = colors.shape[0] > 0
    for t in range(rows.shape[0]):
        i = rows[t]
        v = ids[t]
        counts[v] += 1.0
        vdepth[v] += depth[i]
        for a in range(3):
            centroids[v, a] += xyz[i, a]
            if has_colors:
                vcolor[v, a] += colors[i, a]
    for v in range(n_voxels):
        vdepth[v] /= counts[v]
        for a in range(3):
            centroids[v, a] /= counts[v]
            vcolor[v, a] /= 255.0 * counts[v]
    return centroids, vdepth, vcolor, counts


@njit(cache=True, parallel=True)
def edge_costs(indptr, indices, distances, colors, normals, log_density, voxel_size, max_step,
               color_weight, density_weight, normal_weight, cost, contrast):  # pragma: no cover - compiled
    """Growth cost of every CSR pair (module docstring of ``depthcam``, step 5; inf for self
    pairs and pairs longer than ``max_step``) and each row's mean colour distance to its
    neighbours divided by sqrt 3."""
    n = indptr.shape[0] - 1
    n_ch = colors.shape[1]
    for v in prange(n):
        total = 0.0
        m = 0
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            dc = 0.0
            for a in range(n_ch):
                dc += (colors[v, a] - colors[u, a]) ** 2
            dc = np.sqrt(dc)
            if u == v:
                cost[e] = np.inf
                continue
            total += dc
            m += 1
            if distances[e] > max_step:
                cost[e] = np.inf
                continue
            dot = normals[v, 0] * normals[u, 0] + normals[v, 1] * normals[u, 1] + normals[v, 2] * normals[u, 2]
            cost[e] = distances[e] / voxel_size * (1.0 + density_weight * abs(log_density[v] - log_density[u])
                                                   + color_weight * dc + normal_weight * (1.0 - abs(dot)))
        contrast[v] = total / max(m, 1) / np.sqrt(3.0)


@njit(cache=True)
def _push(heap_cost, heap_node, heap_label, size, cost, node, label):  # pragma: no cover - compiled
    i = size
    heap_cost[i] = cost
    heap_node[i] = node
    heap_label[i] = label
    while i > 0:
        parent = (i - 1) >> 1
        if heap_cost[parent] <= heap_cost[i]:
            break
        heap_cost[parent], heap_cost[i] = heap_cost[i], heap_cost[parent]
        heap_node[parent], heap_node[i] = heap_node[i], heap_node[parent]
        heap_label[parent], heap_label[i] = heap_label[i], heap_label[parent]
        i = parent
    return size + 1


@njit(cache=True)
def _pop(heap_cost, heap_node, heap_label, size):  # pragma: no cover - compiled
    cost, node, label = heap_cost[0], heap_node[0], heap_label[0]
    size -= 1
    heap_cost[0], heap_node[0], heap_label[0] = heap_cost[size], heap_node[size], heap_label[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and heap_cost[left + 1] < heap_cost[left]:
            child = left + 1
        if heap_cost[i] <= heap_cost[child]:
            break
        heap_cost[child], heap_cost[i] = heap_cost[i], heap_cost[child]
        heap_node[child], heap_node[i] = heap_node[i], heap_node[child]
        heap_label[child], heap_label[i] = heap_label[i], heap_label[child]
        i = child
    return cost, node, label, size


@njit(cache=True)
def grow(indptr, indices, edge_cost, depth, colors, seeds, candidates, depth_threshold,
         color_threshold):  # pragma: no cover - compiled
    """Labels (V,) int64 and the seed node of every label (L,) int64.

    A front may enter node u only while ``|depth[u] - depth[seed]| < depth_threshold`` and
    ``|colors[u] - colors[seed]| < color_threshold`` (Euclidean, per row of ``colors``).

    ``seeds`` start the growth together; then, while a node is unlabelled, the first unlabelled
    node of ``candidates`` (all nodes, best seed score first) becomes a new seed and grows into
    the unlabelled nodes. ``edge_cost`` (nnz,) is the cost of the CSR pair; inf blocks it.
    """
    n = depth.shape[0]
    labels = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    seed_of = np.empty(n, np.int64)
    n_labels = 0
    cap = indices.shape[0] + n + 1
    heap_cost = np.empty(cap)
    heap_node = np.empty(cap, np.int64)
    heap_label = np.empty(cap, np.int64)
    size = 0
    for s in seeds:
        if dist[s] == 0.0:
            continue
        dist[s] = 0.0
        seed_of[n_labels] = s
        size = _push(heap_cost, heap_node, heap_label, size, 0.0, s, n_labels)
        n_labels += 1
    next_candidate = 0
    while True:
        while size > 0:
            cost, v, lab, size = _pop(heap_cost, heap_node, heap_label, size)
            if labels[v] >= 0 or cost > dist[v]:
                continue
            labels[v] = lab
            sd = seed_of[lab]
            ref = depth[sd]
            for e in range(indptr[v], indptr[v + 1]):
                u = indices[e]
                if labels[u] >= 0:
                    continue
                if abs(depth[u] - ref) >= depth_threshold:
                    continue
                dc = 0.0
                for a in range(colors.shape[1]):
                    dc += (colors[u, a] - colors[sd, a]) ** 2
                if dc >= color_threshold * color_threshold:
                    continue
                c = cost + edge_cost[e]
                if c < dist[u]:
                    dist[u] = c
                    size = _push(heap_cost, heap_node, heap_label, size, c, u, lab)
        while next_candidate < candidates.shape[0] and labels[candidates[next_candidate]] >= 0:
            next_candidate += 1
        if next_candidate >= candidates.shape[0]:
            break
        s = candidates[next_candidate]
        dist[s] = 0.0
        seed_of[n_labels] = s
        size = _push(heap_cost, heap_node, heap_label, size, 0.0, s, n_labels)
        n_labels += 1
    return labels, seed_of[:n_labels].copy()
