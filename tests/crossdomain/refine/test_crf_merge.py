import cv2
import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.refine import (crf_smooth, histogram_image, knn_graph, merge_small_segments, segment_adjacency,
                                unary_costs, write_feature_histograms)
from crossdomain.refine.crf import _weights


def _two_halves(shapes, *, flips=0.1, seed=0):
    """A plane whose left half votes class 1, right half class 2, with some points voting wrong."""
    rng = np.random.default_rng(seed)
    xyz = shapes.grid_plane(30, 20, jitter=0.01, seed=seed)
    truth = np.where(xyz[:, 0] < 1.45, 1, 2)
    votes = np.zeros((len(xyz), 3))
    votes[np.arange(len(xyz)), truth] = 3
    wrong = rng.random(len(xyz)) < flips
    votes[wrong] = 0
    votes[wrong, 3 - truth[wrong]] = 2
    return xyz, truth, votes, wrong


def _energy(labels, unary, w):
    rows, cols = w.nonzero()
    pair = 0.5 * (w.data * (labels[w.indices] != np.repeat(labels, np.diff(w.indptr)))).sum()
    return unary[np.arange(len(labels)), labels].sum() + pair


@pytest.mark.parametrize("method", ["mean_field", "icm"])
def test_crf_fixes_isolated_wrong_votes_and_keeps_the_border(shapes, method):
    xyz, truth, votes, wrong = _two_halves(shapes)
    g = knn_graph(xyz, k=12)
    labels, marginals = crf_smooth(votes, g, pairwise_weight=4.0, iterations=10, method=method)
    assert wrong.sum() > 30
    assert (np.argmax(votes, axis=1) != truth).sum() == wrong.sum()
    assert (labels != truth).sum() <= 3
    assert marginals.shape == (len(xyz), 3) and marginals.dtype == np.float32
    np.testing.assert_allclose(marginals.sum(axis=1), 1.0, rtol=1e-5)


def test_icm_never_raises_the_energy(shapes):
    xyz, _, votes, _ = _two_halves(shapes, flips=0.3, seed=1)
    g = knn_graph(xyz, k=10)
    unary = unary_costs(votes)
    w = _weights(g, 3.0, None)
    start = np.argmin(unary, axis=1)
    energies = [_energy(start, unary, w)]
    for sweeps in (1, 2, 5):
        labels, _ = crf_smooth(votes, g, pairwise_weight=3.0, iterations=sweeps, method="icm")
        energies.append(_energy(labels, unary, w))
    assert all(b <= a + 1e-9 for a, b in zip(energies, energies[1:]))
    assert energies[-1] < energies[0]


def test_zero_weight_is_the_vote_argmax_and_no_votes_is_minus_one():
    xyz = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)]
    votes = np.array([[0, 2, 1], [0, 0, 0], [5, 0, 0], [0, 1, 1], [0, 0, 0], [0, 0, 0]])
    labels, _ = crf_smooth(votes, knn_graph(xyz, k=2), pairwise_weight=0.0)
    assert labels.tolist() == [1, -1, 0, 1, -1, -1]  # tie 1 vs 2 -> 1


def test_unlabelled_points_are_filled_from_neighbours():
    xyz = np.c_[np.r_[np.arange(10.0), 100.0, 101.0, 102.0], np.zeros(13), np.zeros(13)]
    g = knn_graph(xyz, k=3)  # the three far points only see each other
    votes = np.zeros((13, 2))
    votes[0, 1] = 5
    for method in ("mean_field", "icm"):
        labels, _ = crf_smooth(votes, g, pairwise_weight=2.0, iterations=15, method=method)
        assert labels[:10].tolist() == [1] * 10, method
        assert labels[10:].tolist() == [-1, -1, -1], method  # no evidence anywhere they connect to


def test_distance_weights_and_bad_inputs():
    xyz = np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)]
    g = knn_graph(xyz, k=2)
    w = _weights(g, 1.0, 0.5).toarray()
    np.testing.assert_allclose(w[0, 1], 2 * np.exp(-1 / 0.5), rtol=1e-6)  # listed in both rows
    with pytest.raises(ValidationError, match="votes: expected finite, non-negative evidence"):
        crf_smooth(-np.ones((4, 2)), g)
    with pytest.raises(ValidationError, match="votes: expected 4 rows"):
        crf_smooth(np.ones((3, 2)), g)
    with pytest.raises(ValidationError, match="method: expected 'mean_field' or 'icm'"):
        crf_smooth(np.ones((4, 2)), g, method="graphcut")
    with pytest.raises(ValidationError, match="votes: expected shape \\(N, C\\)"):
        crf_smooth(np.ones(4), g)


def test_merge_into_largest_neighbour():
    xyz = np.c_[np.arange(12.0), np.zeros(12), np.zeros(12)]
    g = knn_graph(xyz, k=3)  # each point sees its two neighbours on the line
    ids = np.array([0, 0, 0, 0, 1, 2, 2, 2, 2, 2, 3, -1])
    out = merge_small_segments(ids, g, min_size=2)
    # segment 1 (1 point) touches 0 (4 points) and 2 (5 points) -> 2; segment 3 touches 2 -> 2
    assert out.tolist() == [0, 0, 0, 0, 2, 2, 2, 2, 2, 2, 2, -1]
    assert segment_adjacency(ids, g).tolist() == [[0, 1], [1, 2], [2, 3]]


def test_merge_chain_and_isolated():
    xyz = np.c_[np.r_[np.arange(7.0), 50.0, 51.0, 52.0], np.zeros(10), np.zeros(10)]
    g = knn_graph(xyz, k=3)
    # segments 1, 2, 3 are small and chained to 0; 4 is small and isolated
    ids = np.array([0, 0, 0, 0, 1, 2, 3, 4, 4, 4])
    out = merge_small_segments(ids, g, min_size=4)
    assert out.tolist() == [0] * 7 + [4, 4, 4]


def test_merge_invariants_on_random_segments():
    rng = np.random.default_rng(4)
    xyz = rng.random((800, 3))
    g = knn_graph(xyz, k=8)
    ids = rng.integers(0, 300, 800)
    ids[rng.random(800) < 0.05] = -1
    out = merge_small_segments(ids, g, min_size=10)
    assert ((out == -1) == (ids == -1)).all()
    assert set(np.unique(out[out >= 0])) <= set(np.unique(ids[ids >= 0]))
    sizes = np.bincount(out[out >= 0])
    small = [s for s in np.unique(out[out >= 0]) if sizes[s] < 10]
    pairs = segment_adjacency(out, g)
    assert not any(s in pairs for s in small)  # a segment left small has no neighbour
    # merging never splits: points that shared an id still do
    for s in np.unique(ids[ids >= 0]):
        assert len(np.unique(out[ids == s])) == 1


def test_merge_bad_inputs():
    g = knn_graph(np.random.default_rng(0).random((5, 3)), k=2)
    with pytest.raises(ValidationError, match="segment_ids: expected \\(5,\\) integers"):
        merge_small_segments(np.zeros(4, int), g, min_size=2)
    with pytest.raises(ValidationError, match="min_size: expected an integer > 0"):
        merge_small_segments(np.zeros(5, int), g, min_size=0)


def test_histogram_png(tmp_path):
    rng = np.random.default_rng(0)
    feats = {"verticality": np.full(500, 90.0), "planarity": rng.random(500),
             "surface_variation": np.r_[np.zeros(400), np.full(100, np.nan)]}
    path = write_feature_histograms(feats, tmp_path / "features.png")
    image = cv2.imread(str(path))
    assert image.shape[1:] == (3 * 360, 3) and 240 < image.shape[0] < 400  # a title band over the panels
    rgb = histogram_image(feats)
    np.testing.assert_array_equal(image[..., ::-1], rgb)
    bar = np.all(rgb == [31, 119, 180], axis=2)
    cols = np.flatnonzero(bar[:, :360].any(axis=0))
    assert cols.min() > 340  # all verticality at 90 degrees: one bar at the right end
    assert bar[:, 360:720].any(axis=0).sum() > 250  # planarity spread over the whole range
    assert [p.name for p in tmp_path.iterdir()] == ["features.png"]
    with pytest.raises(ValidationError, match="expected a .png file"):
        write_feature_histograms(feats, tmp_path / "features.jpg")
    with pytest.raises(ValidationError, match="feature 'omnivariance' not in the features"):
        histogram_image(feats, names=("omnivariance",))
