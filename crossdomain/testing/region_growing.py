"""The bridge paper's sequential region grower, written for being obviously right (test oracle).

Seeds in descending planarity; from each unassigned seed a frontier grows: a point is taken
from the frontier, and each neighbour not yet in a region joins (and enters the frontier) when
both end points have valid features and their curvature and verticality differ by less than
the thresholds. Regions smaller than ``min_region_size`` are discarded (-1). Neighbours are
the *symmetrised* lists: q is a neighbour of p when q is in p's list or p in q's.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def symmetric_neighbors(indptr: np.ndarray, indices: np.ndarray) -> list[list[int]]:
    """Per point, the sorted union of its own list and the lists that name it (self excluded)."""
    n = len(indptr) - 1
    sets: list[set[int]] = [set() for _ in range(n)]
    for i in range(n):
        for j in indices[indptr[i]:indptr[i + 1]]:
            j = int(j)
            if j != i:
                sets[i].add(j)
                sets[j].add(i)
    return [sorted(s) for s in sets]


def grow_regions(indptr: np.ndarray, indices: np.ndarray, planarity: np.ndarray, curvature: np.ndarray,
                 verticality: np.ndarray, valid: np.ndarray, *, curvature_threshold: float,
                 verticality_threshold_deg: float, min_region_size: int) -> np.ndarray:
    """(N,) int32 region ids, numbered in seed order among kept regions, -1 for none."""
    n = len(indptr) - 1
    neighbors = symmetric_neighbors(indptr, indices)
    seeds = sorted(range(n), key=lambda i: (np.isnan(planarity[i]), -planarity[i] if not np.isnan(planarity[i]) else 0, i))
    assigned = [False] * n
    region = np.full(n, -1, dtype=np.int32)
    next_id = 0
    for seed in seeds:
        if assigned[seed] or not valid[seed]:
            continue
        assigned[seed] = True
        members = [seed]
        frontier = deque([seed])
        while frontier:
            p = frontier.popleft()
            for q in neighbors[p]:
                if assigned[q] or not valid[q]:
                    continue
                if abs(float(curvature[p]) - float(curvature[q])) < curvature_threshold and \
                        abs(float(verticality[p]) - float(verticality[q])) < verticality_threshold_deg:
                    assigned[q] = True
                    members.append(q)
                    frontier.append(q)
        if len(members) >= min_region_size:
            region[members] = next_id
            next_id += 1
    return region
