"""Depth images: uint16 <-> metres, unprojection against the formula and Open3D, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.depth import depth_from_uint16, depth_to_uint16, unproject_depth, unproject_depth_valid

CAM = PinholeCamera(width=8, height=6, fx=10.0, fy=12.0, cx=3.7, cy=2.4)


def random_depth_mm(rng, shape=(6, 8), *, invalid_fraction=0.2):
    raw = rng.integers(300, 6000, size=shape).astype(np.uint16)
    raw[rng.random(shape) < invalid_fraction] = 0
    return raw


# uint16 <-> metres --------------------------------------------------------------------------
def test_depth_from_uint16_scales_by_the_named_unit():
    raw = np.array([[0, 1000, 2500], [1, 65535, 5000]], dtype=np.uint16)
    mm = depth_from_uint16(raw, depth_units_per_m=1000.0)
    assert mm.dtype == np.float32 and mm.shape == (2, 3)
    assert np.isnan(mm[0, 0]) and np.isnan(mm).sum() == 1
    np.testing.assert_allclose(mm[~np.isnan(mm)], [1.0, 2.5, 0.001, 65.535, 5.0], rtol=1e-7)
    tum = depth_from_uint16(raw, depth_units_per_m=5000.0)  # TUM RGB-D: depth_m * 5000
    np.testing.assert_allclose(tum[1, 2], 1.0)
    assert depth_from_uint16(raw.astype(np.int32), depth_units_per_m=1000.0)[0, 1] == 1.0


@pytest.mark.parametrize("units", [1000.0, 5000.0, 4000.0])
def test_uint16_round_trip_is_exact(units):
    raw = np.random.default_rng(0).integers(0, 65536, size=(50, 40)).astype(np.uint16)
    back = depth_to_uint16(depth_from_uint16(raw, depth_units_per_m=units), depth_units_per_m=units)
    np.testing.assert_array_equal(back, raw)


def test_depth_to_uint16_rounding_invalid_and_saturation():
    d = np.array([[0.0015, 0.0025, 1.23449, 1.23451],
                  [np.nan, -np.inf, -0.5, 0.0],
                  [1e-5, 65.535, 65.536, 1e9]])
    raw = depth_to_uint16(d, depth_units_per_m=1000.0)
    assert raw.dtype == np.uint16
    assert raw.tolist() == [[2, 2, 1234, 1235],   # half to even: 1.5 -> 2, 2.5 -> 2
                            [0, 0, 0, 0],         # no measurement
                            [1, 65535, 65535, 65535]]  # valid never becomes 0; saturated
    with pytest.raises(ValidationError, match=r"depth_m: 2 depths exceed the uint16 range \(65.535 m at 1000 units "
                                              r"per metre\), first 65.536 m at \(row 2, col 2\)"):
        depth_to_uint16(d, depth_units_per_m=1000.0, saturate=False)
    np.testing.assert_array_equal(depth_to_uint16(d[:2], depth_units_per_m=1000.0, saturate=False), raw[:2])


@pytest.mark.parametrize("call, match", [
    (lambda: depth_from_uint16(np.zeros((2, 2), np.float32), depth_units_per_m=1000.0),
     "depth_raw: expected an integer image .* got dtype float32; a float image is probably in metres"),
    (lambda: depth_from_uint16(np.zeros((2, 2, 1), np.uint16), depth_units_per_m=1000.0),
     r"depth_raw: expected shape \(H, W\), got shape \(2, 2, 1\)"),
    (lambda: depth_from_uint16(np.array([[-1, 2]]), depth_units_per_m=1000.0),
     r"depth_raw: expected values in 0..65535, got -1..2"),
    (lambda: depth_from_uint16(np.array([[70000]]), depth_units_per_m=1000.0), r"got 70000..70000"),
    (lambda: depth_from_uint16(np.zeros((2, 2), np.uint16), depth_units_per_m=0.0),
     "depth_units_per_m: expected a finite value > 0, got 0.0"),
    (lambda: depth_from_uint16(np.zeros((2, 2), np.uint16), depth_units_per_m="mm"),
     "depth_units_per_m: expected a number, got 'mm'"),
    (lambda: depth_to_uint16(np.zeros(3), depth_units_per_m=1000.0), r"depth_m: expected shape \(H, W\)"),
    (lambda: depth_to_uint16(np.zeros((2, 2)), depth_units_per_m=-1.0), "depth_units_per_m: expected a finite value > 0"),
])
def test_conversion_bad_input(call, match):
    with pytest.raises(ValidationError, match=match):
        call()


def test_the_unit_has_no_default():
    with pytest.raises(TypeError):
        depth_from_uint16(np.zeros((2, 2), np.uint16))  # type: ignore[call-arg]


# unprojection -------------------------------------------------------------------------------
def test_unproject_depth_is_the_formula_and_aligned_with_pixels():
    depth = depth_from_uint16(random_depth_mm(np.random.default_rng(1)), depth_units_per_m=1000.0)
    depth[0, 1], depth[2, 3], depth[4, 4] = np.inf, -1.0, 0.0
    points, valid = unproject_depth(depth, CAM)
    assert points.shape == (48, 3) and valid.shape == (48,) and points.dtype == np.float64
    rows, cols = np.mgrid[:6, :8]
    z = depth.astype(np.float64)
    expected = np.stack([(cols - CAM.cx) * z / CAM.fx, (rows - CAM.cy) * z / CAM.fy, z], axis=-1).reshape(-1, 3)
    want_valid = (np.isfinite(z) & (z > 0)).ravel()
    np.testing.assert_array_equal(valid, want_valid)
    np.testing.assert_allclose(points[valid], expected[want_valid], rtol=1e-15, atol=0)
    assert np.isnan(points[~valid]).all()
    assert not valid[[1, 19, 36]].any()


def test_max_depth_is_inclusive():
    depth = np.full((6, 8), 2.0, np.float32)
    depth[0, 0] = 2.5
    _, valid = unproject_depth(depth, CAM, max_depth_m=2.0)
    assert valid.sum() == 47 and not valid[0]


def test_unproject_valid_returns_pixels():
    depth = np.zeros((6, 8), np.float32)
    depth[1, 2], depth[5, 7] = 1.0, 3.0
    points, pixel_rc = unproject_depth_valid(depth, CAM)
    assert pixel_rc.dtype == np.int64 and pixel_rc.tolist() == [[1, 2], [5, 7]]
    np.testing.assert_allclose(points, [[(2 - 3.7) / 10, (1 - 2.4) / 12, 1.0], [3 * (7 - 3.7) / 10, 3 * (5 - 2.4) / 12, 3.0]])
    empty_points, empty_rc = unproject_depth_valid(np.zeros((6, 8)), CAM)
    assert empty_points.shape == (0, 3) and empty_rc.shape == (0, 2)


def test_world_points_project_back_to_their_pixels():
    cam = PinholeCamera(width=32, height=24, fx=30.0, fy=30.0, cx=15.5, cy=11.5, distortion=(-0.2, 0.05, 0.001, 0.002))
    cam_from_world = Rigid3.from_euler_zyx(0.3, -0.1, 0.2, translation=[0.5, -1.0, 4.0])
    depth = np.random.default_rng(2).uniform(0.5, 5.0, (24, 32)).astype(np.float32)
    points_in_world, pixel_rc = unproject_depth_valid(depth, cam, cam_from_world=cam_from_world)
    assert len(points_in_world) == 32 * 24
    points_in_cam = cam_from_world.apply(points_in_world)
    np.testing.assert_allclose(points_in_cam[:, 2], depth.ravel(), rtol=1e-12)
    np.testing.assert_allclose(cam.project(points_in_cam), pixel_rc[:, ::-1].astype(float), rtol=0, atol=1e-8)


def test_orthographic_depth_unprojects_to_metres_per_pixel():
    cam = OrthographicCamera(width=3, height=2, m_per_px=0.5, cx=-0.5, cy=-0.5)
    points, valid = unproject_depth(np.full((2, 3), 7.0), cam)
    assert valid.all()
    np.testing.assert_allclose(points[[0, 5]], [[0.25, 0.25, 7.0], [1.25, 0.75, 7.0]])


def open3d_points(raw_mm, camera, cam_from_world, *, depth_trunc):
    import open3d as o3d

    intrinsic = o3d.camera.PinholeCameraIntrinsic(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    pcd = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(np.ascontiguousarray(raw_mm)), intrinsic, cam_from_world.matrix(),
        depth_scale=1000.0, depth_trunc=depth_trunc, stride=1, project_valid_depth_only=False)
    return np.asarray(pcd.points)


def test_unproject_depth_agrees_with_open3d():
    rng = np.random.default_rng(3)
    cam = PinholeCamera(width=40, height=30, fx=35.0, fy=36.0, cx=19.3, cy=14.8)
    raw = random_depth_mm(rng, (30, 40))
    cam_from_world = Rigid3.from_rotvec([0.2, -0.3, 0.1], translation=[1.0, 2.0, 3.0])
    # Open3D: depth = raw / depth_scale, pixels with depth >= depth_trunc dropped; ours keeps <= max
    ref = open3d_points(raw, cam, cam_from_world, depth_trunc=4.0001)
    points, valid = unproject_depth(depth_from_uint16(raw, depth_units_per_m=1000.0), cam,
                                    cam_from_world=cam_from_world, max_depth_m=4.0001)
    assert valid.sum() > 500
    np.testing.assert_array_equal(valid, ~np.isnan(ref).any(axis=1))
    np.testing.assert_allclose(points[valid], ref[valid], rtol=0, atol=1e-6)  # Open3D computes in float32


def test_open3d_depth_trunc_is_exclusive_and_ours_inclusive():
    raw = np.full((6, 8), 2000, np.uint16)
    assert np.isnan(open3d_points(raw, CAM, Rigid3.identity(), depth_trunc=2.0)).all()
    assert unproject_depth(depth_from_uint16(raw, depth_units_per_m=1000.0), CAM, max_depth_m=2.0)[1].all()


def test_real_redwood_frame_agrees_with_open3d(real_data):
    import cv2

    folder = real_data / "open3d_rgbd_testdata"
    raw = cv2.imread(str(folder / "RGBD" / "depth" / "00000.png"), cv2.IMREAD_UNCHANGED)
    k = np.array(json.loads((folder / "camera_primesense.json").read_text())["intrinsic_matrix"]).reshape(3, 3).T
    cam = PinholeCamera.from_K(k, 640, 480)  # stored column-major
    assert raw.dtype == np.uint16 and (cam.fx, cam.cx) == (525.0, 319.5)
    ref = open3d_points(raw, cam, Rigid3.identity(), depth_trunc=3.0)
    points, valid = unproject_depth(depth_from_uint16(raw, depth_units_per_m=1000.0), cam, max_depth_m=2.9999)
    assert valid.sum() == int(((raw > 0) & (raw < 3000)).sum()) > 200_000
    np.testing.assert_array_equal(valid, ~np.isnan(ref).any(axis=1))
    np.testing.assert_allclose(points[valid], ref[valid], rtol=0, atol=1e-5)


@pytest.mark.parametrize("depth, kw, match", [
    (np.zeros((6, 8), np.uint16), {}, "depth_m: expected depth in metres .* got dtype uint16; convert raw sensor "
                                      r"units with depth_from_uint16\(depth_raw, depth_units_per_m=...\) first"),
    (np.zeros((6, 8), bool), {}, "depth_m: expected a float image in metres, got dtype bool"),
    (np.zeros((6, 8, 1)), {}, r"depth_m: expected shape \(H, W\), got shape \(6, 8, 1\)"),
    (np.zeros((8, 6)), {}, r"depth_m: shape \(8, 6\) \(6x8 pixels\) disagrees with the camera's 8x6"),
    (np.zeros((6, 8)), {"max_depth_m": 0.0}, "max_depth_m: expected a depth > 0 in metres"),
    (np.zeros((6, 8)), {"max_depth_m": np.nan}, "max_depth_m: expected a depth > 0"),
    (np.zeros((6, 8)), {"cam_from_world": np.eye(4)}, "cam_from_world: expected a Rigid3, got ndarray"),
])
def test_unproject_bad_input(depth, kw, match):
    depth = depth.copy()
    if "cam_from_world" in kw:
        depth[0, 0] = 1.0
    with pytest.raises(ValidationError, match=match):
        unproject_depth(depth, CAM, **kw)


def test_unproject_needs_a_camera():
    with pytest.raises(ValidationError, match="camera: expected a PinholeCamera or OrthographicCamera, got ndarray"):
        unproject_depth(np.zeros((6, 8)), np.eye(3))
