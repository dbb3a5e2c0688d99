"""Compiled kernels of :mod:`crossdomain.pipelines.depthcam.cluster` (plain arrays in and out).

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
def window_knn_mean(image, flat_offsets, pad, k, out):  # pragma: no cover - compiled
    """out[r, c] = mean distance from the point of pixel (r, c) to its k nearest points among
    the pixels at ``flat_offsets`` around it (row-major offsets into the padded image, nearest
    pixels first); NaN with fewer than k valid pixels there.

    ``image`` (H + 2 pad, W + 2 pad, 3) float32 holds the points, z = 0 where there is none.
    Distances are compared squared and rooted for the k kept only.
    """
    hp, wp, _ = image.shape
    flat = image.reshape(hp * wp, 3)
    n_off = flat_offsets.shape[0]
    for r in prange(pad, hp - pad):
        best = np.empty(k, np.float32)
        for c in range(pad, wp - pad):
            i = r * wp + c
            z = flat[i, 2]
            if not z > 0:
                continue
            x, y = flat[i, 0], flat[i, 1]
            m = 0
            worst = np.float32(np.inf)
            for o in range(n_off):
                j = i + flat_offsets[o]
                zj = flat[j, 2]
                if not zj > 0:
                    continue
                dx, dy, dz = flat[j, 0] - x, flat[j, 1] - y, zj - z
                d = dx * dx + dy * dy + dz * dz
                if m < k:
                    p = m
                    m += 1
                elif d < worst:
                    p = k - 1
                else:
                    continue
                while p > 0 and best[p - 1] > d:
                    best[p] = best[p - 1]
                    p -= 1
                best[p] = d
                if m == k:
                    worst = best[k - 1]
            if m < k:
                out[r - pad, c - pad] = np.nan
            else:
                s = 0.0
                for q in range(k):
                    s += np.sqrt(np.float64(best[q]))
                out[r - pad, c - pad] = s / k


@njit(cache=True)
def _insert(table_key, table_id, key, vid):  # pragma: no cover - compiled
    mask = table_key.shape[0] - 1
    h = key * np.int64(-7046029254386353131)
    slot = (h ^ (h >> 29)) & mask
    while table_id[slot] >= 0:
        if table_key[slot] == key:
            return table_id[slot]
        slot = (slot + 1) & mask
    table_key[slot] = key
    table_id[slot] = vid
    return vid


@njit(cache=True)
def voxel_ids(xyz, size_m, ids):  # pragma: no cover - compiled
    """ids[i] = voxel of point i (cube ``floor((p - min) / size_m)`` of the bounding box's
    corner), numbered in order of first appearance (open-addressing hash of the packed cell,
    doubled when half full); returns the number of voxels, -1 when an axis needs 2^21 voxels
    or more."""
    n = xyz.shape[0]
    origin = np.empty(3)
    top = np.empty(3)
    for a in range(3):
        origin[a] = xyz[0, a]
        top[a] = xyz[0, a]
    for i in range(n):
        for a in range(3):
            v = xyz[i, a]
            if v < origin[a]:
                origin[a] = v
            elif v > top[a]:
                top[a] = v
    for a in range(3):
        if (top[a] - origin[a]) / size_m >= 2.0 ** 21 - 1:
            return -1
    inv = 1.0 / size_m
    size = 1024
    while size < n // 4:
        size *= 2
    table_key = np.empty(size, np.int64)
    table_id = np.full(size, -1, np.int64)
    count = 0
    last_key, last_id = np.int64(-1), np.int64(-1)
    for i in range(n):
        a = min(np.int64((xyz[i, 0] - origin[0]) * inv), np.int64(2 ** 21 - 1))
        b = min(np.int64((xyz[i, 1] - origin[1]) * inv), np.int64(2 ** 21 - 1))
        c = min(np.int64((xyz[i, 2] - origin[2]) * inv), np.int64(2 ** 21 - 1))
        key = (a << 42) | (b << 21) | c
        if key == last_key:  # consecutive points (pixels of a row) share voxels
            ids[i] = last_id
            continue
        vid = _insert(table_key, table_id, key, count)
        if vid == count:
            count += 1
            if 2 * count > table_key.shape[0]:
                old_key, old_id = table_key, table_id
                table_key = np.empty(2 * old_key.shape[0], np.int64)
                table_id = np.full(2 * old_key.shape[0], -1, np.int64)
                for t in range(old_key.shape[0]):
                    if old_id[t] >= 0:
                        _insert(table_key, table_id, old_key[t], old_id[t])
        ids[i] = vid
        last_key, last_id = key, vid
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
