"""Prompts from a partly labelled cloud, and transfer with a prompted segmenter."""

import numpy as np
import pytest

from crossdomain.core import ClassMap, PinholeCamera, Rigid3, Segmentation
from crossdomain.core.errors import ValidationError
from crossdomain.transfer.labels import TransferConfig, transfer_labels
from crossdomain.transfer.prompts import SeededSegmenter, view_prompts

CM = ClassMap(("background", "left", "right"))
CAM = PinholeCamera(width=64, height=48, fx=40.0, fy=40.0, cx=31.5, cy=23.5)


def grid(x0, x1, y0, y1, z, step):
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def scene():
    """A front plane (x < 0 is 'left', x >= 0 'right') hiding the middle of a back plane."""
    front = grid(-0.5, 0.5, -0.4, 0.4, 2.0, 0.01)
    back = grid(-1.5, 1.5, -1.0, 1.0, 4.0, 0.02)
    xyz = np.concatenate([front, back])
    truth = np.where(xyz[:, 0] < 0, 1, 2).astype(np.int64)
    return xyz, truth, len(front)


class View:
    def __init__(self, name="v", camera=CAM, cam_from_world=Rigid3.identity()):
        self.name, self.camera, self.cam_from_world = name, camera, cam_from_world


def test_seeds_are_the_labelled_points_the_view_sees_at_their_pixels():
    xyz, truth, n_front = scene()
    back = np.arange(len(xyz)) >= n_front
    x, y = np.abs(xyz[:, 0]), np.abs(xyz[:, 1])
    near_edge = back & ((np.abs(x - 1.0) < 0.25) & (y < 1.05) | (np.abs(y - 0.8) < 0.25) & (x < 1.25))  # splats reach
    rng = np.random.default_rng(0)
    labelled = rng.choice(np.flatnonzero(~near_edge), 300, replace=False)   # no seed where the occluder's edge is
    seeds = np.full(len(xyz), -1)
    seeds[labelled] = truth[labelled]
    p = view_prompts(CAM, Rigid3.identity(), xyz, seeds)
    uv = CAM.project(xyz[labelled])
    hidden = back[labelled] & (x[labelled] < 1.0) & (y[labelled] < 0.8)    # behind the front plane
    in_image = (uv[:, 0] > -0.5) & (uv[:, 0] < 63.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < 47.5)
    expected = labelled[in_image & ~hidden]
    assert len(p.point_labels) == len(expected) > 50
    got = {tuple(xy) for xy in p.points_px.tolist()}
    want = {(float(np.floor(u + 0.5)), float(np.floor(v + 0.5))) for u, v in CAM.project(xyz[expected])}
    assert got == want                                                      # pixels, OpenCV convention
    assert sorted(p.point_labels.tolist()) == sorted(truth[expected].tolist())


def test_instances_give_boxes_with_their_majority_seed_class():
    xyz, truth, n_front = scene()
    ids = np.full(len(xyz), -1)
    ids[:n_front][xyz[:n_front, 0] < 0] = 7                                 # the left half of the front plane
    seeds = np.full(len(xyz), -1)
    left = np.flatnonzero(ids == 7)
    seeds[left[:5]] = 1
    seeds[left[5:7]] = 2                                                    # a minority of wrong seeds
    p = view_prompts(CAM, Rigid3.identity(), xyz, seeds, instance_ids=ids)
    assert p.box_labels.tolist() == [1]
    uv = CAM.project(xyz[left])
    px = np.floor(uv + 0.5)
    np.testing.assert_array_equal(p.boxes_px[0], [px[:, 0].min(), px[:, 1].min(), px[:, 0].max(), px[:, 1].max()])
    unlabelled = view_prompts(CAM, Rigid3.identity(), xyz, np.where(ids == 7, -1, seeds), instance_ids=ids)
    assert len(unlabelled.box_labels) == 0                                  # no labelled point: no class, no box


class EchoPrompts:
    """A promptable segmenter that labels the pixel of each seed with its class."""

    class_map = CM

    def __init__(self):
        self.calls = 0

    def segment(self, image_rgb, prompts):
        self.calls += 1
        labels = np.full(image_rgb.shape[:2], -1, np.int32)
        for (x, y), c in zip(prompts.points_px.astype(int), prompts.point_labels):
            labels[y, x] = c
        return Segmentation(labels=labels)


def test_transfer_hands_each_view_its_prompts():
    xyz, truth, _ = scene()
    from crossdomain.core import PointCloud

    seeds = np.full(len(xyz), -1)
    labelled = np.arange(0, len(xyz), 97)
    labelled = labelled[np.abs(xyz[labelled, 0]) > 0.1]                    # no two classes in one pixel
    seeds[labelled] = truth[labelled]
    inner = EchoPrompts()
    seg = SeededSegmenter(inner, xyz, seeds, config=TransferConfig(radius_px=1))
    views = [View("a"), View("b", cam_from_world=Rigid3(np.eye(3), np.array([0.05, 0.0, 0.0])))]
    images = {v.name: np.zeros((48, 64, 3), np.uint8) for v in views}
    res = transfer_labels(PointCloud(xyz), views, seg, images=images, config=TransferConfig(radius_px=1), progress=False)
    assert inner.calls == 2
    out = res.cloud.fields["labels"]
    seen_seeds = labelled[out[labelled] >= 0]
    assert len(seen_seeds) > 50
    np.testing.assert_array_equal(out[seen_seeds], truth[seen_seeds])      # each seed's own pixel votes its class


def test_seeded_segmenter_checks_its_seeds():
    xyz, truth, _ = scene()
    with pytest.raises(ValidationError, match="seed_labels: expected"):
        SeededSegmenter(EchoPrompts(), xyz, truth[:10])
    with pytest.raises(ValidationError, match="-1 \\(not labelled\\) or a class 0..2"):
        SeededSegmenter(EchoPrompts(), xyz, np.full(len(xyz), 3))
    with pytest.raises(ValidationError, match="no labelled point"):
        SeededSegmenter(EchoPrompts(), xyz, np.full(len(xyz), -1))
    with pytest.raises(ValidationError, match="segment_view"):
        SeededSegmenter(EchoPrompts(), xyz, truth).segment(np.zeros((48, 64, 3), np.uint8))


def test_sam_transfer_on_the_bridge_is_deterministic(tmp_path):
    pytest.importorskip("transformers")
    from crossdomain.core import PointCloud
    from crossdomain.pipelines.bridge.demo import small_demo_config
    from crossdomain.segmenters import get_segmenter
    from crossdomain.synthetic.bridge import BRIDGE_CLASSES, make_bridge_scene
    from crossdomain.testing.hf_models import tiny_sam

    scene_ = make_bridge_scene(small_demo_config().scene)
    truth = scene_.cloud.fields["labels"]
    seeds = np.full(len(truth), -1)
    pick = np.random.default_rng(0).choice(len(truth), len(truth) // 50, replace=False)
    seeds[pick] = truth[pick]
    folder = tiny_sam(tmp_path / "sam")
    views = scene_.views[:2]
    images = {v.name: v.image for v in views}
    runs = []
    for _ in range(2):
        seg = SeededSegmenter(get_segmenter(f"sam:{folder}", class_map=BRIDGE_CLASSES), scene_.cloud.xyz, seeds)
        runs.append(transfer_labels(PointCloud(scene_.cloud.xyz), views, seg, images=images, progress=False).cloud.fields["labels"])
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].min() >= -1 and runs[0].max() < len(BRIDGE_CLASSES) and (runs[0] >= 0).any()
