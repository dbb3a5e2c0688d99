import numpy as np
import pytest

from crossdomain.core import InstanceMask, PinholeCamera, Rigid3, Segmentation
from crossdomain.core.errors import ValidationError
from crossdomain.transfer.instances import instance_image, merge_instances

CAM = PinholeCamera(width=64, height=48, fx=40.0, fy=40.0, cx=31.5, cy=23.5)


class V:
    def __init__(self, name, pose):
        self.name, self.camera, self.cam_from_world = name, CAM, pose


def boxes():
    """Two objects side by side on a plane at z = 3: x in [-1, -0.3] (a) and [0.3, 1] (b)."""
    xs, ys = np.meshgrid(np.arange(-1.0, 1.0001, 0.02), np.arange(-0.5, 0.5001, 0.02))
    pts = np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, 3.0)]
    truth = np.where(pts[:, 0] <= -0.3, 0, np.where(pts[:, 0] >= 0.3, 1, -1))
    return pts, truth


def masks_for(view, pts, truth, shift_px=0):
    uv = CAM.project(view.cam_from_world.apply(pts))
    out = []
    for obj in (0, 1):
        m = np.zeros((48, 64), bool)
        sel = truth == obj
        r = np.clip(np.floor(uv[sel, 1] + 0.5).astype(int), 0, 47)
        c = np.clip(np.floor(uv[sel, 0] + 0.5).astype(int) + shift_px, 0, 63)
        m[r, c] = True
        out.append(InstanceMask(m, label=1 + obj, score=0.9))
    return Segmentation(labels=np.zeros((48, 64), np.int32), instances=out)


def test_instances_from_two_views_merge_into_two_objects():
    pts, truth = boxes()
    views = [V("a", Rigid3.identity()), V("b", Rigid3.from_rotvec([0, 0.05, 0], [0.1, 0, 0]))]
    segs = {v.name: masks_for(v, pts, truth) for v in views}
    res = merge_instances(len(pts), views, segs, pts, radius_px=0)
    assert res.instance_class.tolist() == [1, 2]
    np.testing.assert_array_equal(res.instance[truth == 0], 0)
    np.testing.assert_array_equal(res.instance[truth == 1], 1)
    gap = np.abs(pts[:, 0]) < 0.2  # a pixel away from both objects
    assert (res.instance[gap] == -1).all()


def test_same_points_of_another_class_are_not_merged_and_the_majority_decides():
    pts, truth = boxes()
    views = [V(n, Rigid3.identity()) for n in "abc"]
    segs = {v.name: masks_for(v, pts, truth) for v in views}
    for name in "bc":  # two views call object a class 5
        segs[name].instances[0] = InstanceMask(segs[name].instances[0].mask, label=5, score=0.8)
    res = merge_instances(len(pts), views, segs, pts, radius_px=0)
    assert sorted(res.instance_class.tolist()) == [2, 5]
    a = res.instance[truth == 0]
    assert (res.instance_class[a] == 5).all()


def test_instance_image_overlap_goes_to_the_higher_score_and_bad_masks():
    m1 = np.zeros((2, 3), bool); m1[:, :2] = True
    m2 = np.zeros((2, 3), bool); m2[:, 1:] = True
    seg = Segmentation(labels=np.zeros((2, 3), np.int32), instances=[InstanceMask(m1, 1, 0.4), InstanceMask(m2, 1, 0.9)])
    assert instance_image(seg, (2, 3)).tolist() == [[0, 1, 1], [0, 1, 1]]
    with pytest.raises(ValidationError, match="instance mask 0"):
        instance_image(seg, (3, 3))
    with pytest.raises(ValidationError, match="min_iou"):
        merge_instances(1, [], {}, np.zeros((1, 3)), min_iou=0)


def test_transfer_labels_adds_the_instance_field_for_instance_segmenters():
    from crossdomain.core import ClassMap, PointCloud
    from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig, transfer_labels

    pts, truth = boxes()
    views = [V("a", Rigid3.identity()), V("b", Rigid3.from_rotvec([0, 0.05, 0], [0.1, 0, 0]))]
    segs = {v.name: masks_for(v, pts, truth) for v in views}
    seg = PrecomputedSegmentations(ClassMap(("background", "a", "b")), segs)
    res = transfer_labels(PointCloud(pts), views, seg, config=TransferConfig(radius_px=0), progress=False)
    np.testing.assert_array_equal(res.cloud.fields["instance"][truth == 0], 0)
    np.testing.assert_array_equal(res.cloud.fields["instance"][truth == 1], 1)
