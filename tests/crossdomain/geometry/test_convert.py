"""Converters against pycolmap, Open3D, OpenGL conventions, projection matrices, .log files."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.convert import (COLMAP_MODELS, LogFrame, camera_from_colmap, camera_from_colmap_params,
                                          camera_from_open3d, camera_from_projection, camera_to_colmap,
                                          camera_to_colmap_params, camera_to_open3d, format_trajectory_log,
                                          from_opengl_pose, parse_trajectory_log, read_trajectory_log,
                                          rigid_from_colmap, rigid_from_open3d_extrinsic, rigid_to_colmap,
                                          rigid_to_open3d_extrinsic, to_opengl_pose)

pycolmap = pytest.importorskip("pycolmap")

COLMAP_PARAMS = {
    "SIMPLE_PINHOLE": [500.0, 320.0, 240.0],
    "PINHOLE": [500.0, 510.0, 321.3, 239.1],
    "SIMPLE_RADIAL": [500.0, 320.0, 240.0, -0.08],
    "RADIAL": [500.0, 320.0, 240.0, -0.08, 0.01],
    "OPENCV": [500.0, 510.0, 321.3, 239.1, -0.1, 0.02, 0.001, -0.002],
    "FULL_OPENCV": [500.0, 510.0, 321.3, 239.1, -0.1, 0.02, 0.001, -0.002, 0.003, 0.05, -0.01, 0.002],
}


def points_in_view(n, rng):
    xy = rng.uniform(-0.6, 0.6, (n, 2))
    z = rng.uniform(0.5, 30.0, n)
    return np.column_stack([xy * z[:, None], z])


# COLMAP cameras -----------------------------------------------------------------------------
@pytest.mark.parametrize("model", list(COLMAP_PARAMS))
def test_colmap_camera_projects_like_pycolmap_shifted_by_half_a_pixel(model):
    cc = pycolmap.Camera(model=model, width=640, height=480, params=COLMAP_PARAMS[model])
    cam = camera_from_colmap(cc)
    p = points_in_view(300, np.random.default_rng(0))
    theirs = cc.img_from_cam(p)
    np.testing.assert_allclose(cam.project(p), theirs - 0.5, rtol=0, atol=1e-9)
    # and back: pycolmap's normalised coordinates from its pixels equal ours from ours
    np.testing.assert_allclose(cam.undistort(np.column_stack([(theirs[:, 0] - 0.5 - cam.cx) / cam.fx,
                                                              (theirs[:, 1] - 0.5 - cam.cy) / cam.fy])),
                               cc.cam_from_img(theirs), rtol=0, atol=1e-9)


@pytest.mark.parametrize("model", list(COLMAP_PARAMS))
def test_colmap_round_trip_keeps_model_and_params(model):
    cc = pycolmap.Camera(model=model, width=640, height=480, params=COLMAP_PARAMS[model])
    back = camera_to_colmap(camera_from_colmap(cc), model=model, camera_id=7)
    assert back.model.name == model and back.camera_id == 7 and (back.width, back.height) == (640, 480)
    np.testing.assert_allclose(back.params, COLMAP_PARAMS[model], rtol=0, atol=1e-12)


@pytest.mark.parametrize("distortion, model", [
    (None, "PINHOLE"), ((0.1, 0.0, 0.0, 0.0), "OPENCV"), ((0.1, 0.01, 0.001, 0.002, 0.0), "OPENCV"),
    ((0.1, 0.01, 0.001, 0.002, 0.003), "FULL_OPENCV"), ((0.1, 0, 0, 0, 0, 0.2, 0, 0), "FULL_OPENCV"),
])
def test_to_colmap_picks_the_smallest_model_that_holds_the_camera(distortion, model):
    cam = PinholeCamera(width=64, height=48, fx=50.0, fy=52.0, cx=31.5, cy=23.5, distortion=distortion)
    name, width, height, params = camera_to_colmap_params(cam)
    assert (name, width, height) == (model, 64, 48)
    assert params[:4].tolist() == [50.0, 52.0, 32.0, 24.0]
    p = points_in_view(50, np.random.default_rng(1))
    np.testing.assert_allclose(cam.project(p), camera_to_colmap(cam).img_from_cam(p) - 0.5, rtol=0, atol=1e-9)


@pytest.mark.parametrize("camera, model, match", [
    (PinholeCamera(width=4, height=4, fx=2.0, fy=3.0, cx=1.5, cy=1.5), "SIMPLE_PINHOLE",
     "model: COLMAP SIMPLE_PINHOLE has one focal length, the camera has fx=2.0 and fy=3.0"),
    (PinholeCamera(width=4, height=4, fx=2.0, fy=2.0, cx=1.5, cy=1.5, distortion=(0.1, 0.0, 0.01, 0.0)),
     "RADIAL", r"model: COLMAP RADIAL cannot hold distortion \[0.1, 0.0, 0.01, 0.0\] \(it has k1, k2\)"),
    (PinholeCamera(width=4, height=4, fx=2.0, fy=2.0, cx=1.5, cy=1.5, distortion=(0.1, 0.0, 0.0, 0.0, 0.2)),
     "OPENCV", "model: COLMAP OPENCV cannot hold distortion"),
    (PinholeCamera(width=4, height=4, fx=2.0, fy=2.0, cx=1.5, cy=1.5, distortion=(0.1, 0.0, 0.0, 0.0)),
     "PINHOLE", r"\(it has no coefficients\)"),
])
def test_to_colmap_refuses_a_model_that_cannot_hold_the_camera(camera, model, match):
    with pytest.raises(ValidationError, match=match):
        camera_to_colmap_params(camera, model=model)


@pytest.mark.parametrize("model", ["OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "FOV", "THIN_PRISM_FISHEYE"])
def test_unsupported_colmap_models_are_named(model):
    cc = pycolmap.Camera.create_from_model_name(1, model, 500.0, 640, 480)
    with pytest.raises(UnsupportedFormatError, match=f"COLMAP camera model '{model}': not supported"):
        camera_from_colmap(cc)
    with pytest.raises(UnsupportedFormatError, match=f"'{model}'"):
        camera_to_colmap_params(PinholeCamera(width=4, height=4, fx=2.0, fy=2.0, cx=1.5, cy=1.5), model=model)
    assert model not in COLMAP_MODELS


def test_colmap_params_bad_input():
    with pytest.raises(ValidationError, match=r"params: COLMAP model PINHOLE expects 4 parameters \(fx, fy, cx, cy\), got 3"):
        camera_from_colmap_params("PINHOLE", 640, 480, [500.0, 320.0, 240.0])
    with pytest.raises(ValidationError, match="fx: expected a finite value > 0, got -500.0"):
        camera_from_colmap_params("SIMPLE_PINHOLE", 640, 480, [-500.0, 320.0, 240.0])
    with pytest.raises(ValidationError, match="camera: expected a pycolmap.Camera, got dict without .model"):
        camera_from_colmap({"width": 3})
    with pytest.raises(ValidationError, match="model: expected a COLMAP model name"):
        camera_from_colmap_params(3, 640, 480, [1.0, 1.0, 1.0])


# COLMAP poses -------------------------------------------------------------------------------
def test_colmap_rigid3d_is_cam_from_world_with_xyzw_quaternion():
    q_xyzw = np.array([0.1, -0.2, 0.3, 0.9])
    q_xyzw /= np.linalg.norm(q_xyzw)
    t = np.array([1.0, -2.0, 3.0])
    theirs = pycolmap.Rigid3d(pycolmap.Rotation3d(q_xyzw), t)
    np.testing.assert_allclose(theirs.rotation.quat, q_xyzw)  # pycolmap's order is x, y, z, w
    ours = rigid_from_colmap(theirs)
    assert ours.allclose(Rigid3.from_quaternion(np.roll(q_xyzw, 1), translation=t), atol=1e-15)
    assert not ours.allclose(Rigid3.from_quaternion(q_xyzw, translation=t), atol=1e-3)
    p = np.random.default_rng(2).normal(size=(10, 3))
    np.testing.assert_allclose(ours.apply(p), theirs * p, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ours.center, theirs.inverse().translation, atol=1e-14)
    back = rigid_to_colmap(ours)
    np.testing.assert_allclose(back.matrix(), theirs.matrix(), atol=1e-15)


def test_colmap_image_projection_through_our_pose_and_camera():
    cc = pycolmap.Camera(model="OPENCV", width=640, height=480, params=COLMAP_PARAMS["OPENCV"])
    cam_from_world = Rigid3.from_euler_zyx(0.1, 0.2, -0.1, translation=[0.3, -0.2, 1.0])
    world = cam_from_world.inverse().apply(points_in_view(40, np.random.default_rng(3)))
    theirs = cc.img_from_cam(rigid_to_colmap(cam_from_world) * world)
    ours = camera_from_colmap(cc).project(cam_from_world.apply(world))
    np.testing.assert_allclose(ours, theirs - 0.5, rtol=0, atol=1e-9)


def test_rigid_converters_need_their_types():
    with pytest.raises(ValidationError, match="rigid3d: expected a pycolmap.Rigid3d, got ndarray"):
        rigid_from_colmap(np.eye(4))
    with pytest.raises(ValidationError, match="rigid: expected a Rigid3, got ndarray"):
        rigid_to_colmap(np.eye(4))


# Open3D -------------------------------------------------------------------------------------
def test_open3d_intrinsic_round_trip_and_no_distortion():
    cam = PinholeCamera(width=64, height=48, fx=50.0, fy=52.0, cx=31.25, cy=23.75)
    o3d_intrinsic = camera_to_open3d(cam)
    assert o3d_intrinsic.get_principal_point() == (31.25, 23.75) and o3d_intrinsic.width == 64
    assert camera_from_open3d(o3d_intrinsic) == cam
    with pytest.raises(ValidationError, match="camera: Open3D's PinholeCameraIntrinsic has no distortion"):
        camera_to_open3d(PinholeCamera(width=64, height=48, fx=50.0, fy=52.0, cx=31.5, cy=23.5,
                                       distortion=(0.1, 0, 0, 0)))
    with pytest.raises(ValidationError, match="intrinsic: expected an open3d.camera.PinholeCameraIntrinsic"):
        camera_from_open3d(np.eye(3))


def test_open3d_extrinsic_is_cam_from_world():
    import open3d as o3d

    cam = PinholeCamera(width=16, height=12, fx=10.0, fy=10.0, cx=7.5, cy=5.5)
    cam_from_world = Rigid3.from_rotvec([0.3, 0.1, -0.2], translation=[0.5, 0.0, 2.0])
    extrinsic = rigid_to_open3d_extrinsic(cam_from_world)
    assert rigid_from_open3d_extrinsic(extrinsic).allclose(cam_from_world, atol=1e-15)
    # Open3D unprojects a depth image with this extrinsic into world points that our pose maps back
    depth = np.full((12, 16), 3.0, np.float32)
    pcd = o3d.geometry.PointCloud.create_from_depth_image(o3d.geometry.Image(depth), camera_to_open3d(cam), extrinsic,
                                                          depth_scale=1.0)
    uv = cam.project(cam_from_world.apply(np.asarray(pcd.points)))
    v, u = np.mgrid[:12, :16]
    np.testing.assert_allclose(uv, np.column_stack([u.ravel(), v.ravel()]), rtol=0, atol=1e-4)
    with pytest.raises(ValidationError, match="extrinsic: last row"):
        rigid_from_open3d_extrinsic(np.ones((4, 4)))


# OpenGL / NeRF ------------------------------------------------------------------------------
def test_opengl_camera_looking_at_the_origin():
    # camera at (0, -5, 0) looking along +y (north), world z up: OpenGL axes x = east, y = up, z = south
    world_from_glcam = np.array([[1, 0, 0, 0], [0, 0, -1, -5], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
    cam_from_world = from_opengl_pose(world_from_glcam)
    cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    world = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    in_cam = cam_from_world.apply(world)
    np.testing.assert_allclose(in_cam[:, 2], 5.0)  # all 5 m ahead
    uv = cam.project(in_cam)
    np.testing.assert_allclose(uv[0], [31.5, 23.5])  # the origin at the principal point
    assert uv[1, 1] < uv[0, 1]  # world up is image up (smaller v)
    assert uv[2, 0] > uv[0, 0]  # east is image right
    np.testing.assert_allclose(cam_from_world.center, [0.0, -5.0, 0.0], atol=1e-15)


def test_opengl_round_trip():
    world_from_glcam = Rigid3.from_euler_zyx(0.5, -0.2, 1.0, translation=[1.0, 2.0, 3.0])
    cam_from_world = from_opengl_pose(world_from_glcam)
    np.testing.assert_allclose(to_opengl_pose(cam_from_world), world_from_glcam.matrix(), atol=1e-15)
    np.testing.assert_allclose(from_opengl_pose(world_from_glcam.matrix()[:3]).matrix(), cam_from_world.matrix())
    # the OpenGL camera looks along its -z, ours along +z: the same world direction
    look_gl = world_from_glcam.apply_direction([[0.0, 0.0, -1.0]])
    look_cv = cam_from_world.inverse().apply_direction([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(look_gl, look_cv, atol=1e-15)
    with pytest.raises(ValidationError, match="world_from_glcam rotation: not orthonormal"):
        from_opengl_pose(np.diag([2.0, 2.0, 2.0, 1.0]))  # NeRF scenes scaled into the matrix
    with pytest.raises(ValidationError, match="cam_from_world: expected a Rigid3"):
        to_opengl_pose(np.eye(4))


# projection matrices ------------------------------------------------------------------------
def test_projection_decomposition_recovers_camera_and_pose():
    k = np.array([[700.0, 0.0, 600.0], [0.0, 710.0, 180.0], [0.0, 0.0, 1.0]])
    cam_from_ref = Rigid3.from_rotvec([0.05, -0.1, 0.02], translation=[0.54, -0.01, 0.02])
    p = k @ cam_from_ref.matrix()[:3]
    for scale in (1.0, -3.0):  # P is defined up to scale, sign included
        cam, got = camera_from_projection(scale * p, width=1242, height=375)
        np.testing.assert_allclose(cam.K, k, rtol=1e-12)
        assert got.allclose(cam_from_ref, atol=1e-12)
    ref_points = np.random.default_rng(4).uniform([-5, -2, 5], [5, 2, 40], (20, 3))
    h = np.column_stack([ref_points, np.ones(20)]) @ p.T
    np.testing.assert_allclose(cam.project(got.apply(ref_points)), h[:, :2] / h[:, 2:], rtol=0, atol=1e-8)


def test_projection_bad_input():
    with pytest.raises(ValidationError, match="P2: K has skew"):
        camera_from_projection([[700, 5, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]], width=10, height=10, name="P2")
    with pytest.raises(ValidationError, match="P2: the left 3x3 block is singular"):
        camera_from_projection([[700, 0, 600, 0], [0, 0, 0, 0], [0, 0, 1, 0]], width=10, height=10, name="P2")
    with pytest.raises(ValidationError, match=r"P2: expected shape \(3, 4\) or \(4, 4\), got \(3, 3\)"):
        camera_from_projection(np.eye(3), width=10, height=10, name="P2")
    with pytest.raises(ValidationError, match="P2: contains NaN or inf"):
        camera_from_projection(np.full((3, 4), np.nan), width=10, height=10, name="P2")
    with pytest.raises(ValidationError, match="P2: a 4x4 projection needs last row"):
        camera_from_projection(np.ones((4, 4)), width=10, height=10, name="P2")


# .log trajectories --------------------------------------------------------------------------
def some_frames():
    return [LogFrame((i, i, 3), Rigid3.from_euler_zyx(0.1 * i, -0.2, 0.3, translation=[i, 2.0, -1.0])) for i in range(3)]


def test_log_text_round_trip():
    frames = some_frames()
    back = parse_trajectory_log(format_trajectory_log(frames))
    assert [f.metadata for f in back] == [(0, 0, 3), (1, 1, 3), (2, 2, 3)]
    for a, b in zip(frames, back):
        assert a.world_from_cam.allclose(b.world_from_cam, atol=1e-15)


def test_log_file_reads_as_open3d_does(tmp_path):
    import open3d as o3d

    path = tmp_path / "trajectory.log"
    path.write_text(format_trajectory_log(some_frames()))
    ours = read_trajectory_log(path)
    theirs = o3d.io.read_pinhole_camera_trajectory(str(path)).parameters
    assert len(theirs) == 3
    for frame, param in zip(ours, theirs):
        np.testing.assert_allclose(frame.world_from_cam.inverse().matrix(), param.extrinsic, atol=1e-12)


def test_real_redwood_trajectories_read_as_open3d_does(real_data):
    import open3d as o3d

    for name in ("trajectory.log", "odometry.log"):
        path = real_data / "open3d_rgbd_testdata" / "RGBD" / name
        ours = read_trajectory_log(path)
        theirs = o3d.io.read_pinhole_camera_trajectory(str(path)).parameters
        assert len(ours) == len(theirs) == 5
        assert ours[1].metadata == (1, 1, 2)
        for frame, param in zip(ours, theirs):
            np.testing.assert_allclose(frame.world_from_cam.inverse().matrix(), param.extrinsic, atol=1e-5)


@pytest.mark.parametrize("text, match", [
    ("", "no frames"),
    ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n", "4 non-empty lines is not a whole number of frames"),
    ("0 0\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "line 1: expected a frame header of 3 integers, got '0 0'"),
    ("0 0 1\n1 0 0 0\n0 1 x 0\n0 0 1 0\n0 0 0 1\n", "line 3: expected 4 numbers of a matrix row, got '0 1 x 0'"),
    ("0 0 1\n2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", r"frame 0 \(line 1\) rotation: not orthonormal"),
    ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", r"frame 0 \(line 1\): last row"),
    ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 1 2\n1 0 0 0\n0 1 0 0\n0 0 1 nan\n0 0 0 1\n",
     r"frame 1 \(line 6\): contains NaN"),
])
def test_bad_log_files(tmp_path, text, match):
    path = tmp_path / "bad.log"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=f"{path}: .*{match}" if text else match):
        read_trajectory_log(path)


def test_log_reader_missing_and_binary(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_trajectory_log(tmp_path / "missing.log")
    (tmp_path / "bin.log").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(FileFormatError, match="not a text file"):
        read_trajectory_log(tmp_path / "bin.log")
    with pytest.raises(ValidationError, match=r"frames\[0\]: expected a LogFrame"):
        format_trajectory_log([Rigid3.identity()])
