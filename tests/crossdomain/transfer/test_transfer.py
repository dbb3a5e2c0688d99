"""Label transfer on tiny scenes with exact expectations."""

import numpy as np
import pytest

from crossdomain.core import ClassMap, PinholeCamera, PointCloud, Rigid3, Segmentation
from crossdomain.core.errors import ValidationError
from crossdomain.transfer.labels import TransferConfig, transfer_labels
from crossdomain.transfer.visibility import view_votes
from crossdomain.transfer.votes import VoteTable

CM = ClassMap(("background", "left", "right"))
CAM = PinholeCamera(width=64, height=48, fx=40.0, fy=40.0, cx=31.5, cy=23.5)


class PaintedSegmenter:
    """Returns the same painted label image for every photo (per name via a dict)."""

    class_map = CM

    def __init__(self, painted):
        self.painted = painted

    def segment(self, image_rgb):
        return Segmentation(labels=self.painted[image_rgb[0, 0, 0]])


def grid(x0, x1, y0, y1, z, step):
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def two_planes(front_step=0.01, back_step=0.02):
    front = grid(-0.5, 0.5, -0.4, 0.4, 2.0, front_step)
    back = grid(-1.5, 1.5, -1.0, 1.0, 4.0, back_step)
    return np.concatenate([front, back]), len(front)


def painted_halves():
    img = np.full((48, 64), 1, np.int32)
    img[:, 32:] = 2
    return img


def pixel_of(points):
    uv = CAM.project(points)
    return np.floor(uv[:, 1] + 0.5).astype(int), np.floor(uv[:, 0] + 0.5).astype(int)


def test_visible_points_get_their_pixel_label_and_occluded_points_stay_unlabelled():
    xyz, n_front = two_planes()
    painted = painted_halves()
    seg = PaintedSegmenter({0: painted})
    res = transfer_labels(PointCloud(xyz), [_view("a")], seg, images={"a": _photo(0)},
                          config=TransferConfig(radius_px=0), progress=False)
    labels = res.cloud.fields["labels"]
    rows, cols = pixel_of(xyz)
    inside = (rows >= 0) & (rows < 48) & (cols >= 0) & (cols < 64)
    # front plane footprint: |u - cx| <= 40 * 0.5 / 2 = 10 px, |v - cy| <= 8 px (one pixel margin)
    uv = CAM.project(xyz)
    behind_front = (np.abs(uv[:, 0] - 31.5) < 10 + 1) & (np.abs(uv[:, 1] - 23.5) < 8 + 1)
    front = np.arange(len(xyz)) < n_front
    np.testing.assert_array_equal(labels[front], painted[rows[front], cols[front]])
    clear_back = ~front & inside & ~behind_front
    np.testing.assert_array_equal(labels[clear_back], painted[rows[clear_back], cols[clear_back]])
    hidden = ~front & (np.abs(uv[:, 0] - 31.5) < 10 - 1) & (np.abs(uv[:, 1] - 23.5) < 8 - 1)
    assert hidden.sum() > 1000 and (labels[hidden] == -1).all()
    assert (labels[~inside] == -1).all()
    # without the z-buffer the hidden back-plane points would have taken the front's labels
    naive = painted[rows[hidden], cols[hidden]]
    assert (naive >= 0).all()


def test_sparse_tls_like_front_leaks_at_radius_0_and_not_with_the_automatic_radius():
    xyz, n_front = two_planes(front_step=0.1, back_step=0.02)  # front: 2 px spacing
    uv = CAM.project(xyz)
    hidden = (np.arange(len(xyz)) >= n_front) & (np.abs(uv[:, 0] - 31.5) < 9) & (np.abs(uv[:, 1] - 23.5) < 7)
    painted = painted_halves()
    leaked = {}
    for radius in (0, None):
        vv = view_votes(CAM, Rigid3.identity(), xyz, painted, radius_px=radius)
        seen = np.zeros(len(xyz), bool)
        seen[vv.point_index] = True
        leaked[radius] = int(seen[hidden].sum())
        if radius is None:
            assert vv.visibility.rule == "coverage" and vv.visibility.max_scale_px >= 2
    assert leaked[0] > 100
    assert leaked[None] == 0


def test_majority_and_agreement_threshold():
    xyz, _ = two_planes()
    one, two = np.full((48, 64), 1, np.int32), np.full((48, 64), 2, np.int32)
    seg = PaintedSegmenter({0: one, 1: one, 2: two})
    views = [_view(f"v{i}") for i in range(3)]
    images = {f"v{i}": _photo(i) for i in range(3)}
    res = transfer_labels(PointCloud(xyz), views, seg, images=images, config=TransferConfig(radius_px=0),
                          progress=False)
    seen = res.cloud.fields["views"] == 3
    assert seen.sum() > 1000
    assert (res.cloud.fields["labels"][seen] == 1).all()
    np.testing.assert_allclose(res.cloud.fields["confidence"][seen], 2 / 3, rtol=1e-6)
    strict = transfer_labels(PointCloud(xyz), views, seg, images=images,
                             config=TransferConfig(radius_px=0, min_agreement=0.7), progress=False)
    assert (strict.cloud.fields["labels"][seen] == -1).all()


def test_vote_accumulation_is_associative_and_resumable(tmp_path):
    rng = np.random.default_rng(1)
    xyz, _ = two_planes()
    painted = {i: rng.integers(-1, 3, (48, 64)).astype(np.int32) for i in range(6)}
    seg = PaintedSegmenter(painted)
    poses = [Rigid3.from_rotvec(rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3)) for _ in range(6)]
    views = [_view(f"v{i}", pose) for i, pose in enumerate(poses)]
    images = {f"v{i}": _photo(i) for i in range(6)}
    cfg = TransferConfig(radius_px=1, weighting="uniform")
    full = transfer_labels(PointCloud(xyz), views, seg, images=images, config=cfg, progress=False)
    order = rng.permutation(6)
    a = transfer_labels(PointCloud(xyz), [views[i] for i in order[:3]], seg, images=images, config=cfg, progress=False)
    b = transfer_labels(PointCloud(xyz), [views[i] for i in order[3:]], seg, images=images, config=cfg, progress=False)
    merged = a.table + b.table
    np.testing.assert_array_equal(merged.votes, full.table.votes)
    np.testing.assert_array_equal(merged.views, full.table.views)
    a.table.save(tmp_path / "votes.npz")
    # resuming with every view: the saved ones are skipped, the rest added
    resumed = transfer_labels(PointCloud(xyz), views, seg, images=images, config=cfg,
                              table=VoteTable.load(tmp_path / "votes.npz"), progress=False)
    assert sorted(r.name for r in resumed.views) == sorted(views[i].name for i in order[3:])
    np.testing.assert_array_equal(resumed.table.votes, full.table.votes)
    np.testing.assert_array_equal(resumed.cloud.fields["labels"], full.cloud.fields["labels"])


def test_bad_views_and_segmenters():
    xyz, _ = two_planes()
    bad = PaintedSegmenter({0: np.full((48, 64), 7, np.int32)})
    with pytest.raises(ValidationError, match="outside its class map"):
        transfer_labels(PointCloud(xyz), [_view("a")], bad, images={"a": _photo(0)}, progress=False)
    seg = PaintedSegmenter({0: painted_halves()})
    with pytest.raises(ValidationError, match="disagrees with the camera"):
        transfer_labels(PointCloud(xyz), [_view("a")], seg, images={"a": np.zeros((10, 10, 3), np.uint8)},
                        progress=False)
    away = _view("away", Rigid3.from_rotvec([0, np.pi, 0]))
    with pytest.warns(UserWarning, match="sees no point"):
        transfer_labels(PointCloud(xyz), [away], seg, images={"away": _photo(0)}, progress=False)
    with pytest.raises(ValidationError, match="weighting"):
        TransferConfig(weighting="loud")


class _View:
    def __init__(self, name, cam_from_world):
        self.name, self.camera, self.cam_from_world = name, CAM, cam_from_world


def _view(name, pose=None):
    return _View(name, Rigid3.identity() if pose is None else pose)


def _photo(key):
    img = np.zeros((48, 64, 3), np.uint8)
    img[0, 0, 0] = key
    return img


def test_vote_weights_confidence_incidence_and_distance():
    xyz = np.array([[0.0, 0.0, 2.0], [0.3, 0.0, 4.0]])
    normals = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    labels = np.ones((48, 64), np.int32)
    conf = np.full((48, 64), 0.5, np.float32)
    vv = view_votes(CAM, Rigid3.identity(), xyz, labels, conf, radius_px=0, normals=normals,
                    incidence_weighting=True, distance_scale_m=2.0)
    assert vv.point_index.tolist() == [0, 1]
    cos1 = 4.0 / np.hypot(0.3, 4.0)
    np.testing.assert_allclose(vv.weights, [0.5 * 1.0 / 2.0, 0.5 * cos1 / (1 + 4.0)], rtol=1e-6)
    with pytest.raises(ValidationError, match="normals"):
        view_votes(CAM, Rigid3.identity(), xyz, labels, radius_px=0, incidence_weighting=True)
    with pytest.raises(ValidationError, match="observed: required"):
        view_votes(CAM, Rigid3.identity(), xyz, labels, visibility="tracks")
    with pytest.raises(ValidationError, match="visibility: expected one of"):
        view_votes(CAM, Rigid3.identity(), xyz, labels, visibility="rays")
