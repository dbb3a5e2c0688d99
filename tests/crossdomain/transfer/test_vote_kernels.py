"""The vote kernel's output contract: rows in order, each with its own pixel's label and its own
weight, whatever order the cloud's rows come in.

With normals the kernel decides most points in a first pass and defers the others (grazing
surfaces, points with a nearer depth around) to a second, then merges the two lists. The
wall-on-ground scene has both kinds in numbers: a ground seen at a grazing angle and a crease.
"""

import numpy as np
import pytest

from crossdomain.geometry import project_points
from crossdomain.synthetic.occlusion import wall_on_ground_scene
from crossdomain.transfer import view_votes


@pytest.fixture(scope="module")
def scene():
    return wall_on_ground_scene(20000, 1500, seed=3)


def _column_labels(camera):
    """A label image whose label is the pixel's column: a vote's label says where it was read."""
    return np.broadcast_to(np.arange(camera.width, dtype=np.int32), (camera.height, camera.width)).copy()


def test_rows_in_order_with_their_own_label_and_weight(scene):
    cam, pose = scene.cameras[0], scene.poses[0]
    conf = np.linspace(0.2, 1.0, cam.width * cam.height, dtype=np.float32).reshape(cam.height, cam.width)
    vv = view_votes(cam, pose, scene.points, _column_labels(cam), conf, normals=scene.normals,
                    incidence_weighting=True, distance_scale_m=7.0)
    # both passes contribute: 8,976 of the 10,410 visible points are the grazing ground's, deferred
    assert vv.point_index.size > 5000
    assert np.all(np.diff(vv.point_index) > 0)
    proj = project_points(cam, pose, scene.points[vv.point_index])
    assert np.array_equal(vv.labels, proj.cols)
    ray = scene.points[vv.point_index] - pose.center
    cos_inc = np.abs((ray * scene.normals[vv.point_index]).sum(1)) / np.linalg.norm(ray, axis=1)
    d = proj.depth.astype(np.float64)
    expected = conf[proj.rows, proj.cols] * cos_inc / (1.0 + (d / 7.0) ** 2)
    np.testing.assert_allclose(vv.weights, expected, rtol=1e-6)


def test_the_votes_do_not_depend_on_the_order_of_the_rows(scene):
    cam, pose = scene.cameras[0], scene.poses[0]
    labels = _column_labels(cam)
    vv = view_votes(cam, pose, scene.points, labels, normals=scene.normals)
    perm = np.random.default_rng(0).permutation(len(scene.points))
    pv = view_votes(cam, pose, scene.points[perm], labels, normals=scene.normals[perm])
    assert np.all(np.diff(pv.point_index) > 0)
    back = perm[pv.point_index]
    order = np.argsort(back)
    assert np.array_equal(back[order], vv.point_index)
    assert np.array_equal(pv.labels[order], vv.labels)
    assert np.array_equal(pv.weights[order], vv.weights)


@pytest.mark.parametrize("seed", range(6))
def test_merge_back_in_place_equals_a_sorted_union(seed):
    """The second pass's segments (some empty, some at the ends) merged into the first pass's
    list in place: the union in row order, each row with its own label and weight."""
    from crossdomain.transfer._vote_kernels import _merge_back

    rng = np.random.default_rng(seed)
    n = 200
    rows = rng.permutation(1000)[:n]
    first = np.sort(rows[: rng.integers(0, n)])
    second = np.sort(rows[first.size:])
    cuts = np.sort(rng.integers(0, second.size + 1, 3))
    parts = np.split(second, cuts)   # 4 segments in row order, any of them empty
    gap = 5                          # each segment sits at the start of its own chunk
    idx2 = np.full(sum(p.size for p in parts) + gap * len(parts), -7, np.int64)
    segments, lo = [], 0
    for p in parts:
        idx2[lo:lo + p.size] = p
        segments.append((lo, p.size))
        lo += p.size + gap
    labels, weights = np.empty(n, np.int32), np.empty(n)
    idx = np.full(n, -9, np.int64)
    idx[:first.size] = first
    labels[:first.size], weights[:first.size] = first * 2, first * 0.5
    total = _merge_back(idx, labels, weights, first.size, idx2, idx2.astype(np.int32) * 2, idx2 * 0.5,
                        np.array(segments, np.int64).reshape(-1, 2))
    assert total == n and np.array_equal(idx[:total], np.sort(rows))
    assert np.array_equal(labels[:total], np.sort(rows) * 2) and np.array_equal(weights[:total], np.sort(rows) * 0.5)
