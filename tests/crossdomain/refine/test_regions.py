import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crossdomain.core import PointCloud
from crossdomain.core.errors import ValidationError
from crossdomain.refine import compute_features, knn_graph, label_regions, radius_graph, region_growing, seed_order
from crossdomain.testing.region_growing import grow_regions, symmetric_neighbors


def _reference(graph, features, *, curvature_threshold=0.01, verticality_threshold_deg=5.0, min_region_size=50,
               curvature_feature="surface_variation"):
    return grow_regions(graph.indptr, graph.indices, features["planarity"], features[curvature_feature],
                        features["verticality"], features["valid"], curvature_threshold=curvature_threshold,
                        verticality_threshold_deg=verticality_threshold_deg, min_region_size=min_region_size)


def test_two_planes_at_a_sharp_edge_are_two_regions(shapes):
    xyz, part = shapes.floor_and_wall(30)
    ids = region_growing(xyz, k=20)
    regions = [r for r in np.unique(ids) if r >= 0]
    assert len(regions) == 2
    for r in regions:
        assert len(np.unique(part[ids == r])) == 1  # each region lies on one plane
        assert (ids == r).sum() > 800
    assert (ids >= 0).mean() > 0.9


def test_gently_bent_surface_stays_one_region():
    th, y = np.meshgrid(np.linspace(0, np.pi / 2, 80), np.linspace(0, 2, 25), indexing="ij")
    xyz = np.c_[3 * np.sin(th).ravel(), y.ravel(), 3 * (1 - np.cos(th)).ravel()]  # horizontal to vertical
    f = compute_features(xyz, k=20)
    assert f["verticality"].min() < 3 and f["verticality"].max() > 87
    ids = region_growing(xyz, features=f, k=20)
    assert ids.tolist() == [0] * len(xyz)


def test_noise_becomes_small_discarded_regions(shapes):
    floor = shapes.grid_plane(30, 30, jitter=0.02)
    blob = shapes.noise_blob(400, center=(1.5, 1.5, 1.0), radius=0.5)
    xyz = np.concatenate([floor, blob])
    g = knn_graph(xyz, k=20)
    f = compute_features(xyz, graph=g)
    ids = region_growing(xyz, graph=g, features=f)
    assert ids[:900].tolist() == [0] * 900
    assert (ids[900:] == -1).all()
    sizes = np.bincount(region_growing(xyz, graph=g, features=f, min_region_size=1)[900:])
    assert 0 < sizes[sizes > 0].max() < 50 and (sizes > 0).sum() > 50  # many small patches


@pytest.mark.parametrize("scene", ["planes", "blob", "random", "radius"])
def test_matches_sequential_reference(shapes, scene):
    rng = np.random.default_rng(11)
    if scene == "planes":
        xyz, _ = shapes.floor_and_wall(20)
    elif scene == "blob":
        xyz = np.concatenate([shapes.grid_plane(20, 20, jitter=0.02), shapes.noise_blob(300, center=(1, 1, 0.8))])
    else:
        xyz = rng.normal(0, [1, 1, 0.2], (700, 3))
    g = radius_graph(xyz, radius_m=0.25) if scene == "radius" else knn_graph(xyz, k=12)
    f = compute_features(xyz, graph=g)
    for tc, tv, ms in [(0.01, 5.0, 1), (0.02, 10.0, 20), (0.05, 30.0, 5)]:
        fast = region_growing(xyz, graph=g, features=f, curvature_threshold=tc, verticality_threshold_deg=tv,
                              min_region_size=ms)
        slow = _reference(g, f, curvature_threshold=tc, verticality_threshold_deg=tv, min_region_size=ms)
        np.testing.assert_array_equal(fast, slow)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.integers(4, 10), st.floats(0.005, 0.2), st.floats(1.0, 60.0), st.integers(1, 15))
def test_matches_reference_property(seed, k, tc, tv, min_size):
    rng = np.random.default_rng(seed)
    xyz = np.concatenate([rng.normal(0, [1, 1, 0.05], (120, 3)), rng.random((60, 3)) + [0, 0, 1]])
    g = knn_graph(xyz, k=k)
    f = compute_features(xyz, graph=g)
    fast = region_growing(xyz, graph=g, features=f, curvature_threshold=tc, verticality_threshold_deg=tv,
                          min_region_size=min_size, curvature_feature="curvature")
    slow = _reference(g, f, curvature_threshold=tc, verticality_threshold_deg=tv, min_region_size=min_size,
                      curvature_feature="curvature")
    np.testing.assert_array_equal(fast, slow)


@pytest.mark.parametrize("feature", ["surface_variation", "curvature"])
def test_features_computed_inside_equal_the_public_features(feature):
    """region_growing without features takes a fused kernel in spatial order and a chunked
    parallel union-find; it must give the ids of the path through compute_features, on a
    shuffled cloud large enough that regions cross the chunk cuts."""
    rng = np.random.default_rng(11)
    floor = np.c_[rng.uniform(0, 20, 12_000), rng.uniform(0, 20, 12_000), rng.normal(0, 0.002, 12_000)]
    wall = np.c_[rng.uniform(0, 20, 6_000), rng.normal(20, 0.002, 6_000), rng.uniform(0, 8, 6_000)]
    clutter = rng.normal([10, 10, 3], 1.0, (2_000, 3))
    xyz = rng.permutation(np.concatenate([floor, wall, clutter]))
    g = knn_graph(xyz, k=12)
    from crossdomain.refine import _pca
    from crossdomain.refine.features import _graph_and_sorted_points
    graph, sorted_points = _graph_and_sorted_points(xyz, 12, g)
    cvp, valid = np.empty((len(xyz), 3)), np.empty(len(xyz), bool)
    _pca.growth_features_kernel(sorted_points, graph.sorted_indptr, graph.sorted_ranks, np.array([0.0, 0, 1]),
                                feature == "curvature", cvp, valid)
    f = compute_features(xyz, graph=g)
    expected = np.stack([f[feature], f["verticality"], f["planarity"]], axis=1)[g.order]
    np.testing.assert_array_equal(cvp, expected)  # the same float32 values, bit for bit
    np.testing.assert_array_equal(valid, f["valid"][g.order])
    inside = region_growing(xyz, graph=g, curvature_feature=feature)
    public = region_growing(xyz, graph=g, features=compute_features(xyz, graph=g), curvature_feature=feature)
    np.testing.assert_array_equal(inside, public)
    np.testing.assert_array_equal(region_growing(xyz, k=12, curvature_feature=feature), public)
    if feature == "surface_variation":  # the floor and the wall are found (not a vacuous equality)
        assert len(np.unique(inside[inside >= 0])) >= 2 and (inside >= 0).mean() > 0.8
    with pytest.raises(ValidationError, match="curvature_feature"):
        region_growing(xyz, graph=g, curvature_feature="linearity")


def test_region_ids_follow_seed_planarity(shapes):
    xyz, _ = shapes.floor_and_wall(20)
    g = knn_graph(xyz, k=12)
    f = compute_features(xyz, graph=g)
    ids = region_growing(xyz, graph=g, features=f, min_region_size=1)
    first = {}
    for i in seed_order(f["planarity"]):
        if ids[i] >= 0:
            first.setdefault(int(ids[i]), len(first))
    assert all(region == rank for region, rank in first.items())
    assert ids[np.nanargmax(f["planarity"])] == 0


def test_invalid_points_are_in_no_region():
    xyz = np.concatenate([np.zeros((6, 3)), np.random.default_rng(0).random((60, 3)) + 3])
    ids = region_growing(PointCloud(xyz), k=6, min_region_size=1, curvature_threshold=1.0,
                         verticality_threshold_deg=90.0)
    assert (ids[:6] == -1).all() and (ids[6:] >= 0).all()


def test_symmetric_neighbors_union():
    indptr = np.array([0, 2, 4, 6])
    indices = np.array([0, 1, 1, 2, 2, 0])
    assert symmetric_neighbors(indptr, indices) == [[1, 2], [0, 2], [0, 1]]


def test_bad_inputs():
    xyz = np.random.default_rng(0).random((30, 3))
    g = knn_graph(xyz, k=5)
    with pytest.raises(ValidationError, match="features: missing 'surface_variation'"):
        region_growing(xyz, graph=g, features={"planarity": np.zeros(30), "verticality": np.zeros(30),
                                               "valid": np.ones(30, bool)})
    with pytest.raises(ValidationError, match="graph: built for 30 points, the cloud has 10"):
        region_growing(xyz[:10], graph=g)
    with pytest.raises(ValidationError, match="curvature_threshold: expected a finite value > 0"):
        region_growing(xyz, graph=g, curvature_threshold=-1)
    with pytest.raises(ValidationError, match="min_region_size: expected an integer > 0"):
        region_growing(xyz, graph=g, min_region_size=0)


def test_label_regions_majority_and_thresholds():
    ids = np.array([0, 0, 0, 0, 0, 1, 1, 1, 2, 2, -1, -1])
    labels = np.array([2, 2, 3, -1, 0, 1, -1, -1, 3, 3, 2, -1])
    out = label_regions(ids, labels, min_labelled_points=2)
    # region 0: 2 x class 2, 1 x class 3 -> all 2; region 1: one labelled point < 2 -> unchanged;
    # region 2 -> 3; points in no region keep theirs
    assert out.tolist() == [2, 2, 2, 2, 2, 1, -1, -1, 3, 3, 2, -1]
    assert out.dtype == np.int32
    strict = label_regions(ids, labels, min_labelled_points=1, min_labelled_fraction=0.5)
    assert strict.tolist() == [2, 2, 2, 2, 2, 1, -1, -1, 3, 3, 2, -1]  # region 1: 1/3 labelled < 0.5
    loose = label_regions(ids, labels, min_labelled_points=1)
    assert loose[5:8].tolist() == [1, 1, 1]
    tie = label_regions(np.zeros(4, int), np.array([3, 3, 1, 1]), min_labelled_points=1)
    assert tie.tolist() == [1, 1, 1, 1]  # ties go to the smaller label


def test_label_regions_bad_inputs():
    with pytest.raises(ValidationError, match="expected two \\(N,\\) arrays"):
        label_regions(np.zeros(3, int), np.zeros(4, int))
    with pytest.raises(ValidationError, match="min_labelled_fraction: expected a value in \\[0, 1\\]"):
        label_regions(np.zeros(3, int), np.zeros(3, int), min_labelled_fraction=2)
    with pytest.raises(ValidationError, match="labels: expected values >= -1"):
        label_regions(np.zeros(3, int), np.array([0, -2, 1]))
