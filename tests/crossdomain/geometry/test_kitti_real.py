"""KITTI object frame 000008: the real calibration through Rigid3 + PinholeCamera.

The chain from the velodyne to image 2 is ``cam2_from_velo = cam2_from_rect @ rect_from_cam0 @
cam0_from_velo``: ``Tr_velo_to_cam`` (velodyne -> camera 0), ``R0_rect`` (camera 0 -> rectified
camera 0) and ``P2 = K [I | t]``, whose non-zero 4th column is camera 2's offset from the
rectified camera 0 (``t = K^-1 P2[:, 3]``, 6 cm along x).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.convert import camera_from_projection

N_POINTS = 17_238
WIDTH, HEIGHT = 1242, 375


@pytest.fixture
def kitti(real_data):
    folder = real_data / "kitti_object_000008"
    info = json.loads((folder / "000008_info.json").read_text())["data_list"][0]
    scan = np.fromfile(folder / "000008.bin", dtype=np.float32).reshape(-1, 4)  # x y z reflectance
    return folder, info, scan[:, :3].astype(np.float64)


def calibration(info):
    cam2 = info["images"]["CAM2"]
    assert (cam2["width"], cam2["height"]) == (WIDTH, HEIGHT)
    camera, cam2_from_rect = camera_from_projection(cam2["cam2img"], width=WIDTH, height=HEIGHT, name="P2")
    rect_from_cam0 = Rigid3.from_matrix(info["images"]["R0_rect"], name="R0_rect")
    cam0_from_velo = Rigid3.from_matrix(info["lidar_points"]["Tr_velo_to_cam"], name="Tr_velo_to_cam")
    return camera, cam2_from_rect, rect_from_cam0, cam0_from_velo


def test_every_point_of_the_cropped_scan_projects_into_image_2(kitti):
    import cv2

    folder, info, velo = kitti
    assert velo.shape == (N_POINTS, 3)
    camera, cam2_from_rect, rect_from_cam0, cam0_from_velo = calibration(info)
    image = cv2.imread(str(folder / "000008.png"))
    camera.check_image(image)

    cam2_from_velo = cam2_from_rect @ rect_from_cam0 @ cam0_from_velo
    points_in_cam2 = cam2_from_velo.apply(velo)
    assert (points_in_cam2[:, 2] > 0).all()
    uv = camera.project(points_in_cam2)
    assert not np.isnan(uv).any()
    # the crop (mmdetection3d) kept 0 <= u < W, 0 <= v < H: every point is inside that rectangle
    assert ((uv >= 0) & (uv < [WIDTH, HEIGHT])).all(axis=1).sum() == N_POINTS
    # with pixel centres at integers the image ends half a pixel earlier: 29 points fall in the
    # last half pixel of the right or bottom edge
    outside = ~camera.in_image(uv)
    assert outside.sum() == 29
    assert ((uv[outside] >= [WIDTH - 0.5, HEIGHT - 0.5]).any(axis=1)).all()


def test_projection_agrees_with_the_files_lidar2img(kitti):
    _, info, velo = kitti
    camera, cam2_from_rect, rect_from_cam0, cam0_from_velo = calibration(info)
    lidar2img = np.array(info["images"]["CAM2"]["lidar2img"])
    h = np.column_stack([velo, np.ones(len(velo))]) @ lidar2img.T
    expected = h[:, :2] / h[:, 2:3]
    uv = camera.project((cam2_from_rect @ rect_from_cam0 @ cam0_from_velo).apply(velo))
    # the file's matrices are float32 printed as float64; re-orthonormalising moves pixels by < 1e-4 px (4e-5 measured)
    np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-4)
    # the file's lidar2cam is R0_rect @ Tr_velo_to_cam (the rectified camera 0, not camera 2)
    assert (rect_from_cam0 @ cam0_from_velo).allclose(Rigid3.from_matrix(info["images"]["CAM2"]["lidar2cam"]), atol=1e-6)
    # dropping P2's 4th column (using K alone) moves the near points by many pixels
    wrong = camera.project((rect_from_cam0 @ cam0_from_velo).apply(velo))
    assert np.abs(wrong - expected)[:, 0].max() > 10.0


def test_camera_2_offset_and_box_centres(kitti):
    _, info, _ = kitti
    camera, cam2_from_rect, rect_from_cam0, _ = calibration(info)
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == pytest.approx((721.5377, 721.5377, 609.5593, 172.854))
    np.testing.assert_allclose(cam2_from_rect.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cam2_from_rect.translation, [0.0598, -0.000358, 0.002746], atol=5e-5)
    # the ground-truth boxes (rectified camera-0 frame, bottom centre, y down) project their
    # gravity centre to the file's center_2d through camera 2; "depth" is z in camera 2
    cars = [inst for inst in info["instances"] if inst["bbox_label_3d"] >= 0]  # DontCare boxes at -1000
    assert len(cars) == 6
    boxes = np.array([inst["bbox_3d"] for inst in cars])
    gravity = boxes[:, :3] - np.column_stack([np.zeros(len(boxes)), boxes[:, 4] / 2, np.zeros(len(boxes))])
    in_cam2 = cam2_from_rect.apply(gravity)
    np.testing.assert_allclose(camera.project(in_cam2), [inst["center_2d"] for inst in cars], rtol=0, atol=1e-3)
    np.testing.assert_allclose(in_cam2[:, 2], [inst["depth"] for inst in cars], rtol=1e-7)  # float32 in the file
