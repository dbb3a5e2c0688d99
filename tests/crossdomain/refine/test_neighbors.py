import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from crossdomain.core import PointCloud
from crossdomain.core.errors import ValidationError
from crossdomain.refine import (NeighborGraph, distance_inliers, knn_graph, nearest_distance, radius_graph,
                                radius_inliers, statistical_inliers)


def _mixed_cloud(n=3000, seed=0):
    """Surfaces of very different densities, a dense clump and far outliers (exercises the rings
    and the cKDTree fallback of the grid search)."""
    rng = np.random.default_rng(seed)
    plane = np.c_[rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.normal(0, 0.01, n)]
    clump = rng.normal([5, 5, 1], 0.02, size=(n // 3, 3))
    sparse = rng.uniform([0, 0, 2], [10, 10, 5], size=(50, 3))
    far = np.array([[500.0, 0, 0], [0, 800.0, 3], [-300.0, -300.0, 100.0]])
    return np.concatenate([plane, clump, sparse, far]) + np.array([4.5e5, 5.4e6, 300.0])


@pytest.mark.parametrize("k", [1, 2, 7, 20])
def test_knn_distances_match_ckdtree(k):
    xyz = _mixed_cloud()
    g = knn_graph(xyz, k=k)
    idx, dist = g.as_dense()
    ref_d, _ = cKDTree(xyz).query(xyz, k=k)
    ref_d = ref_d.reshape(len(xyz), k)
    np.testing.assert_allclose(dist, ref_d, rtol=1e-6, atol=1e-6)
    assert (idx[:, 0] == np.arange(len(xyz))).all()
    # the stored distances are the distances of the stored indices
    recomputed = np.linalg.norm(xyz[idx] - xyz[:, None, :], axis=2)
    np.testing.assert_allclose(dist, recomputed, rtol=1e-6, atol=1e-6)
    assert g.indices.dtype == np.int32 and g.distances.dtype == np.float32 and g.indptr.dtype == np.int64


def test_knn_sets_match_ckdtree_without_ties():
    xyz = np.random.default_rng(3).random((2000, 3))
    idx, _ = knn_graph(xyz, k=12).as_dense()
    _, ref = cKDTree(xyz).query(xyz, k=12)
    assert (np.sort(idx, axis=1) == np.sort(ref, axis=1)).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 60), st.integers(1, 8), st.integers(0, 10_000), st.sampled_from([1e-3, 1.0, 1e3]))
def test_knn_property_small_clouds(n, k, seed, scale):
    k = min(k, n)
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3)) * scale
    xyz[rng.random(n) < 0.2] = xyz[0]  # duplicates
    _, dist = knn_graph(xyz, k=k).as_dense()
    ref, _ = cKDTree(xyz).query(xyz, k=k)
    np.testing.assert_allclose(dist, np.asarray(ref).reshape(n, k), rtol=1e-5, atol=1e-9 * scale)


def test_knn_duplicates_and_point_cloud_input():
    xyz = np.repeat(np.array([[0.0, 0, 0], [1, 0, 0]]), 5, axis=0)
    g = knn_graph(PointCloud(xyz), k=6)
    idx, dist = g.as_dense()
    assert (idx[:, 0] == np.arange(10)).all()
    assert dist[0].tolist() == [0, 0, 0, 0, 0, 1]
    assert set(idx[0, :5].tolist()) == {0, 1, 2, 3, 4}


def test_knn_k_equal_to_n_and_bad_k():
    xyz = np.random.default_rng(0).random((5, 3))
    idx, _ = knn_graph(xyz, k=5).as_dense()
    assert all(sorted(row) == [0, 1, 2, 3, 4] for row in idx.tolist())
    with pytest.raises(ValidationError, match="k: expected at most the number of points \\(5\\), got 6"):
        knn_graph(xyz, k=6)
    with pytest.raises(ValidationError, match="k: expected an integer > 0"):
        knn_graph(xyz, k=0)


def test_knn_rejects_nan_and_bad_shape():
    xyz = np.zeros((4, 3))
    xyz[2, 1] = np.nan
    with pytest.raises(ValidationError, match="1 of 4 points have NaN or inf coordinates \\(first at row 2\\)"):
        knn_graph(xyz, k=2)
    with pytest.raises(ValidationError, match="expected shape \\(N, 3\\)"):
        knn_graph(np.zeros((4, 2)), k=2)


@pytest.mark.parametrize("radius", [0.05, 0.3])
def test_radius_graph_matches_ckdtree(radius):
    xyz = np.random.default_rng(1).random((1500, 3))
    g = radius_graph(xyz, radius_m=radius)
    ref = cKDTree(xyz).query_ball_point(xyz, radius)
    assert g.degrees().tolist() == [len(r) for r in ref]
    for i in range(0, 1500, 7):
        row = g.neighbors(i)
        assert row[0] == i and sorted(row.tolist()) == sorted(ref[i])
        d = g.distances[g.indptr[i]:g.indptr[i + 1]]
        assert (np.diff(d) >= 0).all()
        np.testing.assert_allclose(d, np.linalg.norm(xyz[row] - xyz[i], axis=1), atol=1e-6)


def test_radius_graph_max_neighbors_keeps_nearest():
    xyz = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    g = radius_graph(xyz, radius_m=3.0, max_neighbors=3)
    assert g.degrees().max() == 3
    assert g.neighbors(5)[0] == 5 and set(g.neighbors(5)[1:].tolist()) == {4, 6}
    np.testing.assert_array_equal(g.distances[g.indptr[5]:g.indptr[6]], [0, 1, 1])
    with pytest.raises(ValidationError, match="radius_m: expected a finite value > 0"):
        radius_graph(xyz, radius_m=0)


def test_radius_graph_empty_and_isolated():
    g = radius_graph(np.zeros((0, 3)), radius_m=1.0)
    assert len(g) == 0 and g.n_edges == 0
    g = radius_graph(np.array([[0.0, 0, 0], [10, 0, 0]]), radius_m=1.0)
    assert g.degrees().tolist() == [1, 1]
    assert np.isinf(nearest_distance(g)).all()


def test_subgraph_drops_outside_points():
    xyz = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)]
    g = knn_graph(xyz, k=3)
    sub = g.subgraph(np.array([True, True, False, True, True, True]))
    assert len(sub) == 5
    # old row 1 = [1, 0, 2] (or [1, 2, 0]); point 2 is dropped, new ids shift down past it
    assert sub.neighbors(1).tolist() == [1, 0]
    assert sub.neighbors(2).tolist()[0] == 2 and set(sub.neighbors(2).tolist()) <= {1, 2, 3}
    assert sorted(sub.order.tolist()) == list(range(5))
    with pytest.raises(ValidationError, match="mask: expected shape \\(6,\\) bool"):
        g.subgraph(np.ones(5, bool))


def test_to_scipy_symmetric_structure():
    xyz = np.random.default_rng(0).random((50, 3))
    m = knn_graph(xyz, k=4).to_scipy()
    assert m.shape == (50, 50) and m.nnz == 50 * 3 and (m.diagonal() == 0).all()


def test_nearest_distance_and_distance_inliers():
    xyz = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.25, 0, 0], [3, 0, 0]])
    g = knn_graph(xyz, k=3)
    np.testing.assert_allclose(nearest_distance(g), [0.1, 0.1, 0.15, 2.75], rtol=1e-6)
    assert distance_inliers(g, max_distance_m=0.5).tolist() == [True, True, True, False]
    with pytest.raises(ValidationError, match="graph: expected a NeighborGraph"):
        distance_inliers(xyz, max_distance_m=0.5)


def test_statistical_inliers_match_open3d():
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(5)
    xyz = np.concatenate([rng.normal(0, 1, (800, 3)), rng.uniform(-8, 8, (40, 3))])
    for nb, ratio in [(8, 1.0), (20, 2.0)]:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        _, kept = pc.remove_statistical_outlier(nb_neighbors=nb, std_ratio=ratio)
        ours = statistical_inliers(knn_graph(xyz, k=nb), std_ratio=ratio)
        assert np.flatnonzero(ours).tolist() == sorted(kept)
        assert 0 < (~ours).sum() < 200


def test_radius_inliers_match_open3d():
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(6)
    xyz = np.concatenate([rng.uniform(0, 1, (600, 3)), rng.uniform(2, 6, (30, 3))])
    for nb, radius in [(1, 0.1), (4, 0.15)]:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        _, kept = pc.remove_radius_outlier(nb_points=nb, radius=radius)
        ours = radius_inliers(radius_graph(xyz, radius_m=radius), min_neighbors=nb)
        assert np.flatnonzero(ours).tolist() == sorted(kept)
    with pytest.raises(ValidationError, match="needs a radius graph"):
        radius_inliers(knn_graph(xyz, k=3))


def test_graph_validates_its_arrays():
    with pytest.raises(ValidationError, match="inconsistent arrays"):
        NeighborGraph(np.array([0, 2]), np.zeros(1, np.int32), np.zeros(1, np.float32), np.zeros(1, np.int64))


@pytest.mark.parametrize("make", [lambda x: knn_graph(x, k=6), lambda x: radius_graph(x, radius_m=0.12, max_neighbors=9)])
def test_sorted_csr_written_by_the_kernels_equals_the_derived_one(make):
    xyz = np.random.default_rng(8).random((700, 3))
    g = make(xyz)
    derived = NeighborGraph(g.indptr, g.indices, g.distances, g.order, k=g.k, radius_m=g.radius_m)
    np.testing.assert_array_equal(g.sorted_indptr, derived.sorted_indptr)
    np.testing.assert_array_equal(g.sorted_ranks, derived.sorted_ranks)
    t = 17
    row = g.sorted_ranks[g.sorted_indptr[t]:g.sorted_indptr[t + 1]]
    assert g.order[row].tolist() == g.neighbors(int(g.order[t])).tolist()


def test_wider_cells_and_tree_fallback_stay_exact(monkeypatch):
    """With no rings around a cell, nearly every point goes to the coarser grids, and what they
    cannot certify to cKDTree: the result must not change."""
    from crossdomain.refine import _grid
    from crossdomain.refine import neighbors as nb
    xyz = _mixed_cloud(n=1500, seed=2)
    expected = knn_graph(xyz, k=9).as_dense()[1]
    calls = []
    finish = nb._finish_with_tree
    monkeypatch.setattr(nb, "_finish_with_tree", lambda grid, rows, *a: (calls.append(len(rows)), finish(grid, rows, *a)))
    monkeypatch.setattr(_grid, "MAX_RING", 0)
    idx, dist = knn_graph(xyz, k=9).as_dense()
    assert calls and calls[0] > 0
    np.testing.assert_allclose(dist, expected, rtol=1e-6, atol=1e-6)
    assert (idx[:, 0] == np.arange(len(xyz))).all()


@pytest.mark.parametrize("finer, coarser, descend", [(0, 0, 10), (1, 1, 0.5), (3, 1, 0.5), (1, 2, 1e9), (2, 1, 10)])
def test_cell_levels_stay_exact(monkeypatch, finer, coarser, descend):
    """Whatever levels the cells come in and however eagerly dense cells are split (0.5: down
    to the finest level everywhere; 1e9: never), the graph is the exact kNN graph."""
    from crossdomain.refine import neighbors as nb
    monkeypatch.setattr(nb, "KNN_FINER_LEVELS", finer)
    monkeypatch.setattr(nb, "KNN_COARSER_LEVELS", coarser)
    monkeypatch.setattr(nb, "KNN_DESCEND", descend)
    xyz = _mixed_cloud(n=2500, seed=5)
    idx, dist = knn_graph(xyz, k=11).as_dense()
    ref, _ = cKDTree(xyz).query(xyz, k=11)
    np.testing.assert_allclose(dist, ref, rtol=1e-6, atol=1e-6)
    assert (idx[:, 0] == np.arange(len(xyz))).all()
    np.testing.assert_allclose(np.linalg.norm(xyz[idx] - xyz[:, None, :], axis=2), dist, rtol=1e-6, atol=1e-6)


def test_dense_clump_in_one_cell_stays_exact():
    """A 200 km extent forces cells of 10 cm: a 1 mm clump of 3000 points shares one cell, so
    most candidates fall in one selection bucket (the insertion fallback of _select)."""
    rng = np.random.default_rng(9)
    xyz = np.concatenate([rng.normal(0, 0.001, (3000, 3)), rng.uniform(-1e5, 1e5, (40, 3)),
                          np.zeros((30, 3))])  # and 30 duplicates of one point inside the clump
    idx, dist = knn_graph(xyz, k=20).as_dense()
    ref, _ = cKDTree(xyz).query(xyz, k=20)
    np.testing.assert_allclose(dist, ref, rtol=1e-6, atol=1e-9)
    assert (idx[:, 0] == np.arange(len(xyz))).all()


def test_k1_with_duplicates_keeps_the_point_itself():
    idx, dist = knn_graph(np.zeros((50, 3)), k=1).as_dense()
    assert idx[:, 0].tolist() == list(range(50)) and dist.max() == 0
