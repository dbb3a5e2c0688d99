"""The kNN graph's exact contract where distances tie: rounded coordinates (integer grids, LAS
scales), duplicated points, UTM offsets and mixed densities, whatever the input order, the
search path or the number of threads; and a tile of the cloud gets the whole cloud's rows."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crossdomain._threads import set_kernel_threads
from crossdomain.refine import compute_features, knn_graph, region_growing

UTM = np.array([4.5e5, 5.4e6, 300.0])


def _oracle(xyz, k):
    """Brute force: the point itself, then the others by (squared distance, row), the squared
    distance summed as cKDTree does ((dx² + dy²) + dz² of float64 differences)."""
    n = len(xyz)
    idx = np.empty((n, k), np.int64)
    dist = np.empty((n, k), np.float64)
    rows = np.arange(n)
    for i in range(n):
        d = xyz - xyz[i]
        d2 = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]
        key = d2.copy()
        key[i] = -1.0
        pick = np.lexsort((rows, key))[:k]
        idx[i] = pick
        dist[i] = np.sqrt(d2[pick])
    return idx, dist.astype(np.float32)


def _rounded_survey(n=1500, step=0.01, seed=0):
    """A survey-like cloud on a LAS grid of ``step`` metres at UTM coordinates: a dense
    integer-grid floor, a sparse wall, a bush, duplicated points, shuffled."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(14), np.arange(14), np.arange(2), indexing="ij"), -1).reshape(-1, 3) * 0.03
    wall = np.c_[rng.uniform(0, 0.4, n // 5), np.full(n // 5, 0.45), rng.uniform(0, 0.6, n // 5)]
    bush = rng.normal([0.2, 0.2, 0.5], 0.05, (n // 4, 3))
    xyz = np.concatenate([g, wall, bush])
    xyz = np.concatenate([xyz, xyz[rng.choice(len(xyz), 60)]])   # duplicated points
    xyz = np.round(xyz / step) * step + UTM
    return xyz[rng.permutation(len(xyz))]


@pytest.mark.parametrize("k", [1, 5, 20])
@pytest.mark.parametrize("order", ["shuffled", "sorted"])
def test_ties_at_the_kth_distance_go_to_the_lower_input_row(k, order):
    from crossdomain.refine.neighbors import spatial_order

    xyz = _rounded_survey()
    if order == "sorted":
        xyz = xyz[spatial_order(xyz)]
    idx, dist = knn_graph(xyz, k=k).as_dense()
    want_idx, want_dist = _oracle(xyz, k)
    np.testing.assert_array_equal(dist, want_dist)
    np.testing.assert_array_equal(idx, want_idx)
    ref, _ = cKDTree(xyz).query(xyz, k=k)
    np.testing.assert_array_equal(dist, np.asarray(ref, np.float64).reshape(len(xyz), k).astype(np.float32))
    beyond = _oracle(xyz, k + 1)[1]
    assert (beyond[:, k - 1] == beyond[:, k]).sum() > 100   # many rows tie at the k-th distance


def test_integer_grid_around_zero_and_all_duplicates():
    """Coordinates on both sides of 0 (a local frame that cannot be exact) and a stack of
    coincident points: still the oracle's rows."""
    g = np.stack(np.meshgrid(np.arange(-6, 6), np.arange(-6, 6), np.arange(-1, 2), indexing="ij"), -1).reshape(-1, 3)
    xyz = np.concatenate([g * 0.1 + 0.05, np.zeros((25, 3)), g[:40] * 0.1 + 0.05])
    xyz = xyz[np.random.default_rng(1).permutation(len(xyz))]
    for k in (8, 30):
        idx, dist = knn_graph(xyz, k=k).as_dense()
        want_idx, want_dist = _oracle(xyz, k)
        np.testing.assert_array_equal(idx, want_idx)
        np.testing.assert_array_equal(dist, want_dist)


@pytest.mark.parametrize("path", ["rings", "coarser cells and tree", "finest cells"])
def test_every_search_path_breaks_ties_the_same_way(monkeypatch, path):
    from crossdomain.refine import _grid
    from crossdomain.refine import neighbors as nb

    xyz = np.concatenate([_rounded_survey(n=800, seed=4), [[UTM[0] + 40.0, UTM[1], UTM[2]],
                                                           [UTM[0] + 40.0, UTM[1] + 0.5, UTM[2]]]])
    if path == "rings":            # never descend: the large cells' blocks, then rings
        monkeypatch.setattr(nb, "KNN_DESCEND", 1e9)
        monkeypatch.setattr(nb, "KNN_FINER_LEVELS", 0)
    elif path == "finest cells":   # always descend to cells of a few points
        monkeypatch.setattr(nb, "KNN_DESCEND", 0.5)
        monkeypatch.setattr(nb, "KNN_FINER_LEVELS", 3)
    else:                          # no rings: coarser grids, then cKDTree for what they miss
        monkeypatch.setattr(_grid, "MAX_RING", 0)
    idx, dist = knn_graph(xyz, k=12).as_dense()
    want_idx, want_dist = _oracle(xyz, 12)
    np.testing.assert_array_equal(idx, want_idx)
    np.testing.assert_array_equal(dist, want_dist)


def test_a_tile_of_the_cloud_gets_the_whole_clouds_rows_and_features():
    """A box of the cloud, in input order, has another extent and local origin: the rows whose
    k-th neighbour lies well inside it are the whole cloud's, distances and features bit for bit."""
    xyz = _rounded_survey(n=3000, step=0.01, seed=2)
    k = 10
    idx, dist = knn_graph(xyz, k=k).as_dense()
    inside = np.flatnonzero((xyz[:, 0] > UTM[0] + 0.13) & (xyz[:, 1] < UTM[1] + 0.31))
    sub = xyz[inside]
    s_idx, s_dist = knn_graph(sub, k=k).as_dense()
    margin = np.minimum(sub[:, 0] - (UTM[0] + 0.13), UTM[1] + 0.31 - sub[:, 1])
    safe = dist[inside, -1] * (1 + 1e-6) < margin
    assert safe.sum() > 0.5 * len(sub)
    np.testing.assert_array_equal(inside[s_idx[safe]], idx[inside[safe]])
    np.testing.assert_array_equal(s_dist[safe], dist[inside[safe]])
    # features from the neighbours' offsets: the same bits (none of a safe row's neighbours is outside)
    whole = compute_features(xyz, graph=knn_graph(xyz, k=k))
    part = compute_features(sub, graph=knn_graph(sub, k=k))
    for name in ("surface_variation", "verticality", "planarity", "normals"):
        np.testing.assert_array_equal(part[name][safe], whole[name][inside[safe]], err_msg=name)


def test_one_and_two_threads_give_identical_graphs_features_and_regions():
    """40k points (above the kernels' single-thread chunk sizes), rounded to 1 cm."""
    rng = np.random.default_rng(7)
    n = 40_000
    ground = np.c_[rng.uniform(0, 20, n), rng.uniform(0, 20, n), rng.normal(0, 0.02, n)]
    pole = np.c_[rng.normal(5, 0.05, n // 8), rng.normal(5, 0.05, n // 8), rng.uniform(0, 4, n // 8)]
    xyz = np.round(np.concatenate([ground, pole]), 2) + UTM
    results = []
    previous = set_kernel_threads(1)
    try:
        for threads in (1, 2):
            set_kernel_threads(threads)
            g = knn_graph(xyz, k=20)
            results.append((g.indices.copy(), g.distances.copy(), compute_features(xyz, k=20),
                            region_growing(xyz, k=20)))
    finally:
        set_kernel_threads(previous)
    (i1, d1, f1, r1), (i2, d2, f2, r2) = results
    np.testing.assert_array_equal(i1, i2)
    np.testing.assert_array_equal(d1, d2)
    for name in f1:
        np.testing.assert_array_equal(f1[name], f2[name], err_msg=name)
    np.testing.assert_array_equal(r1, r2)
