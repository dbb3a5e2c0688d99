"""Region growing (bridge paper, section 3.3.1) as connected components, and region labelling.

The paper grows regions from seeds in descending planarity: a neighbour joins the region when
its curvature and verticality differ from the frontier point's by less than thresholds.

Why connected components give the same regions. The join test compares the two end points of
a graph edge and is symmetric, so "q can join from p" is an undirected edge property. Over the
symmetrised neighbourhood graph (q is a neighbour of p when q is in p's kNN list *or* p in q's)
a region grown from a seed is everything reachable from it through passing edges among points
not yet in a region, and a point reachable from a later seed's region would have been reached
from the earlier one: each region is exactly one connected component of the graph with the
failing edges removed, whatever the seed order. The seed order by planarity only fixes the
region *ids*: region 0 is the component holding the most planar point, and so on. The
sequential grower in :mod:`crossdomain.testing.region_growing` is held to this equality.

With the paper's one-way kNN lists instead (p only looks at its own k neighbours), growth
follows directed edges and the partition *does* depend on seed order; the symmetric graph is
the order-free version of the same rule.

The components come from a compiled union-find over the passing pairs in spatial order:
on 1M points it took a third of the time of building a scipy CSR matrix of the passing pairs
and running ``scipy.sparse.csgraph.connected_components`` (``benchmarks/refine.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from crossdomain._threads import run_chunks

from crossdomain.core.classmap import UNLABELLED
from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive, positive_int
from crossdomain.refine import _pca
from crossdomain.refine.features import _graph_and_sorted_points
from crossdomain.refine.neighbors import NeighborGraph, _xyz, knn_graph


def seed_order(planarity: Any) -> np.ndarray:
    """(N,) int64 point rows by descending planarity (stable: equal values keep row order; NaN last).

    Examples
    --------
    >>> seed_order(np.array([0.2, np.nan, 0.9, 0.2])).tolist()
    [2, 0, 3, 1]
    """
    p = np.asarray(planarity, dtype=np.float64)
    key = np.where(np.isnan(p), np.inf, -p)
    return np.argsort(key, kind="stable")


@njit(cache=True, error_model="numpy")
def _root(parent, a):  # pragma: no cover - compiled
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, nogil=True, error_model="numpy")
def _gather_range(lo, hi, curvature, verticality, planarity, valid, order, cvp, ok):  # pragma: no cover - compiled
    for t in range(lo, hi):
        i = order[t]
        ok[t] = valid[i]
        if valid[i]:
            cvp[t, 0] = curvature[i]
            cvp[t, 1] = verticality[i]
            cvp[t, 2] = planarity[i]
        else:
            cvp[t, 0] = np.nan
            cvp[t, 1] = np.nan
            cvp[t, 2] = np.nan


def _gather(curvature, verticality, planarity, valid, order):
    """(N, 3) float64 [curvature, verticality, planarity] and (N,) valid, permuted by ``order``;
    NaN rows where the features are invalid (NaN fails every comparison)."""
    n = order.shape[0]
    cvp = np.empty((n, 3), np.float64)
    ok = np.empty(n, np.bool_)
    run_chunks(_gather_range, n, curvature, verticality, planarity, valid, order, cvp, ok, min_chunk=1 << 14)
    return cvp, ok


@njit(cache=True, error_model="numpy")
def _passes(cvp, t, r, tc, tv):  # pragma: no cover - compiled
    # float64 differences whether cvp is float32 or float64 (the same decisions for the same values)
    return (abs(np.float64(cvp[t, 0]) - np.float64(cvp[r, 0])) < tc
            and abs(np.float64(cvp[t, 1]) - np.float64(cvp[r, 1])) < tv and r != t)


#: The sorted positions are cut into this many parts for :func:`_union_passing`.
UNION_PARTS = 16


@njit(cache=True, nogil=True, error_model="numpy")
def _union_parts(plo, phi, sorted_indptr, sorted_ranks, cvp, valid, tc, tv, size, crossing,
                 parent):  # pragma: no cover - compiled
    """The union-find of parts ``plo:phi`` (positions ``p * size`` onwards), edges inside each."""
    n = sorted_indptr.shape[0] - 1
    for p in range(plo, phi):
        lo = p * size
        hi = min(n, lo + size)
        for t in range(lo, hi):
            if not valid[t]:
                continue
            a = _root(parent, t)  # t's root; after a union the smaller of the two roots
            for e in range(sorted_indptr[t], sorted_indptr[t + 1]):
                r = sorted_ranks[e]
                if _passes(cvp, t, r, tc, tv):
                    if r < lo or r >= hi:
                        crossing[t] = True
                        continue
                    b = _root(parent, np.int64(r))
                    if a != b:
                        parent[max(a, b)] = min(a, b)
                        a = min(a, b)


@njit(cache=True, error_model="numpy")
def _union_crossing(sorted_indptr, sorted_ranks, cvp, tc, tv, crossing, parent):  # pragma: no cover - compiled
    for t in range(sorted_indptr.shape[0] - 1):
        if crossing[t]:
            for e in range(sorted_indptr[t], sorted_indptr[t + 1]):
                r = sorted_ranks[e]
                if _passes(cvp, t, r, tc, tv):
                    a = _root(parent, t)
                    b = _root(parent, np.int64(r))
                    if a != b:
                        parent[max(a, b)] = min(a, b)


def _union_passing(sorted_indptr, sorted_ranks, cvp, valid, tc, tv, parent) -> None:
    """Union the two ends of every passing edge (NaN rows fail every comparison).

    The sorted positions are cut into UNION_PARTS parts, one union-find per part in parallel
    over the edges inside it (their roots stay inside, so the parts never touch the same
    entries), then the few edges between parts (near the cuts of the Z-order) serially.
    """
    n = sorted_indptr.shape[0] - 1
    size = max(1, (n + UNION_PARTS - 1) // UNION_PARTS)
    crossing = np.zeros(n, np.bool_)
    run_chunks(_union_parts, UNION_PARTS, sorted_indptr, sorted_ranks, cvp, valid, float(tc), float(tv), size,
               crossing, parent, min_chunk=max(1, (1 << 14) // size))
    _union_crossing(sorted_indptr, sorted_ranks, cvp, float(tc), float(tv), crossing, parent)


@njit(cache=True, error_model="numpy")
def _seeds(parent, cvp, valid, order):  # pragma: no cover - compiled
    """Flatten the forest; sizes, seed planarity and seed row per root."""
    n = parent.shape[0]
    # union by smaller position keeps parent[t] <= t, so one ascending pass flattens the forest
    for t in range(n):
        parent[t] = parent[parent[t]]
    size = np.zeros(n, np.int64)
    seed_p = np.full(n, -np.inf)
    seed_row = np.full(n, n, np.int64)
    for t in range(n):
        if valid[t]:
            r = parent[t]
            size[r] += 1
            p = cvp[t, 2]
            row = order[t]
            if p > seed_p[r] or (p == seed_p[r] and row < seed_row[r]):
                seed_p[r] = p
                seed_row[r] = row
    return parent, size, seed_p, seed_row


def _grow(sorted_indptr, sorted_ranks, order, cvp, valid, tc, tv, min_size):
    """Union-find over the passing pairs, then ids by seed order among components >= min_size.

    Works on spatial positions (``cvp`` = [curvature, verticality, planarity], ``valid``, the
    union-find forest and the CSR rows are sorted by ``order``), so memory reads stay
    sequential or local. A component's seed is its most planar point (ties: the lowest
    caller's row), the first of its points in the paper's seed order; components are numbered
    by their seeds in that order. Returns ids in the caller's row order. The numbering is
    NumPy's (stable sorts compiled in numba would cost seconds of compile time for nothing).
    """
    parent = np.arange(sorted_indptr.shape[0] - 1, dtype=np.int64)
    _union_passing(sorted_indptr, sorted_ranks, cvp, valid, tc, tv, parent)
    return _number(parent, cvp, valid, order, min_size)


def _number(parent, cvp, valid, order, min_size):
    """:func:`_grow`'s ids from its union-find forest ``parent`` (the graph no longer needed)."""
    n = parent.shape[0]
    parent, size, seed_p, seed_row = _seeds(parent, cvp, valid, order)
    roots = np.flatnonzero(size >= min_size)
    by_row = roots[np.argsort(seed_row[roots], kind="stable")]
    ranked = by_row[np.argsort(-seed_p[by_row], kind="stable")]
    region = np.full(n, -1, np.int32)
    region[ranked] = np.arange(ranked.shape[0], dtype=np.int32)
    out = np.full(n, -1, np.int32)
    out[order[valid]] = region[parent[valid]]
    return out


def region_growing(xyz: Any, *, graph: NeighborGraph | None = None, features: dict | None = None, k: int = 20,
                   curvature_threshold: float = 0.01, verticality_threshold_deg: float = 5.0,
                   min_region_size: int = 50, curvature_feature: str = "surface_variation") -> np.ndarray:
    """Region ids (N,) int32 by curvature/verticality-constrained growth over the kNN graph.

    Parameters
    ----------
    xyz : (N, 3) float64 array or PointCloud, metres.
    graph : precomputed :class:`NeighborGraph` (built with ``k`` when None).
    features : output of :func:`compute_features` for these points (computed when None); needs
        ``planarity``, ``verticality``, ``valid`` and ``curvature_feature``.
    k : kNN size when neither graph nor features are given.
    curvature_threshold : largest difference of ``curvature_feature`` along a joining edge
        (strict <), unitless.
    verticality_threshold_deg : largest verticality difference along a joining edge (strict <).
    min_region_size : regions with fewer points get id -1 (the paper discards them).
    curvature_feature : the feature used as "curvature": ``"surface_variation"`` (l3 / S, the
        default, what the paper's text describes) or ``"curvature"`` (l1 / S, its equation 3).

    Returns
    -------
    (N,) int32 region ids 0..R-1 numbered by their most planar point (region 0 holds the most
    planar point of the cloud), -1 for points in no region (regions below the minimum size and
    points with invalid features).

    Examples
    --------
    >>> floor = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0), [0.0]), -1).reshape(-1, 3)
    >>> wall = np.stack(np.meshgrid(np.arange(6.0), [6.0], np.arange(1.0, 7.0)), -1).reshape(-1, 3)
    >>> ids = region_growing(np.concatenate([floor, wall]), k=8, min_region_size=10)
    >>> sorted(np.unique(ids).tolist())
    [-1, 0, 1]
    """
    points = _xyz(xyz)
    tc = positive(curvature_threshold, name="curvature_threshold")
    tv = positive(verticality_threshold_deg, name="verticality_threshold_deg")
    min_size = positive_int(min_region_size, name="min_region_size")
    if features is None:
        if curvature_feature not in ("surface_variation", "curvature"):
            raise ValidationError(f"curvature_feature: expected 'surface_variation' or 'curvature', got "
                                  f"{curvature_feature!r}")
        # the three features in the graph's spatial order: no permutation to the caller's order and back
        graph, points_sorted = _graph_and_sorted_points(points, k, graph)
        cvp = np.empty((len(points), 3), dtype=np.float32)  # float32 values (as compute_features'), 12 bytes a point
        valid = np.empty(len(points), dtype=np.bool_)
        _pca.growth_features_kernel(points_sorted, graph.sorted_indptr, graph.sorted_ranks, np.array([0.0, 0.0, 1.0]),
                                    curvature_feature == "curvature", cvp, valid)
        del points_sorted  # 24 bytes a point; and a graph built here goes before the numbering
        parent = np.arange(len(points), dtype=np.int64)
        _union_passing(graph.sorted_indptr, graph.sorted_ranks, cvp, valid, tc, tv, parent)
        order = graph.order
        del graph
        return _number(parent, cvp, valid, order, min_size)
    if graph is None:
        graph = knn_graph(points, k=k)
    if len(graph) != len(points):
        raise ValidationError(f"graph: built for {len(graph):,} points, the cloud has {len(points):,}")
    for name in ("planarity", "verticality", "valid", curvature_feature):
        if name not in features:
            raise ValidationError(f"features: missing {name!r}; expected the output of compute_features")
        if np.shape(features[name])[0] != len(points):
            raise ValidationError(f"features[{name!r}]: expected {len(points):,} rows, got {np.shape(features[name])}")
    cvp, valid = _gather(np.asarray(features[curvature_feature]), np.asarray(features["verticality"]),
                         np.asarray(features["planarity"]), np.asarray(features["valid"], dtype=bool), graph.order)
    return _grow(graph.sorted_indptr, graph.sorted_ranks, graph.order, cvp, valid, tc, tv, min_size)


def label_regions(region_ids: Any, labels: Any, *, min_labelled_points: int = 10,
                  min_labelled_fraction: float = 0.0) -> np.ndarray:
    """Give each region the majority class label of its points (bridge paper, section 3.3.1).

    A region is relabelled when at least ``min_labelled_points`` of its points, and at least
    ``min_labelled_fraction`` of them, carry a class label (>= 1; background 0 and unlabelled
    -1 are no evidence). All its points then take the most frequent class (ties: the smaller
    label). Points of other regions and points in no region (-1) keep their own labels.

    Parameters
    ----------
    region_ids : (N,) int region ids, -1 for none.
    labels : (N,) int labels (-1 unlabelled, 0 background, 1.. classes).

    Returns
    -------
    (N,) int32 labels.

    Examples
    --------
    >>> label_regions([0, 0, 0, 0, 1, 1, -1], [2, 2, 3, -1, -1, 0, 3], min_labelled_points=2)
    array([ 2,  2,  2,  2, -1,  0,  3], dtype=int32)
    """
    ids = np.asarray(region_ids)
    lab = np.asarray(labels)
    if ids.ndim != 1 or lab.shape != ids.shape:
        raise ValidationError(f"region_ids, labels: expected two (N,) arrays, got {ids.shape} and {lab.shape}")
    if not (np.issubdtype(ids.dtype, np.integer) and np.issubdtype(lab.dtype, np.integer)):
        raise ValidationError(f"region_ids, labels: expected integer arrays, got {ids.dtype} and {lab.dtype}")
    if lab.size and lab.min() < UNLABELLED:
        raise ValidationError(f"labels: expected values >= -1, got {lab.min()}")
    min_pts = positive_int(min_labelled_points, name="min_labelled_points", allow_zero=True)
    frac = float(min_labelled_fraction)
    if not 0.0 <= frac <= 1.0:
        raise ValidationError(f"min_labelled_fraction: expected a value in [0, 1], got {min_labelled_fraction!r}")
    out = lab.astype(np.int32, copy=True)
    inside = ids >= 0
    if not inside.any():
        return out
    nreg = int(ids.max()) + 1
    ncls = int(max(lab.max(), 0)) + 1
    size = np.bincount(ids[inside], minlength=nreg)
    cls = inside & (lab >= 1)
    table = np.bincount(ids[cls].astype(np.int64) * ncls + lab[cls], minlength=nreg * ncls).reshape(nreg, ncls)
    n_labelled = table.sum(axis=1)
    winner = np.argmax(table, axis=1)
    take = (n_labelled >= max(min_pts, 1)) & (n_labelled >= frac * size)
    relabel = inside & take[np.where(inside, ids, 0)]
    out[relabel] = winner[ids[relabel]]
    return out
