"""The compiled z-buffer against the Python-loop oracle, its properties, exact cases, OpenCV."""

from __future__ import annotations

import importlib

import cv2
import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crossdomain.core import OrthographicCamera, PinholeCamera, PointCloud, Rigid3, ValidationError
from crossdomain.geometry import project_points, zbuffer
from crossdomain.geometry.zbuffer import footprint_half_widths
from crossdomain.testing import oracles
from tests.strategies import points_in_camera, scenes


zbuffer_module = importlib.import_module("crossdomain.geometry.zbuffer")  # the package attribute is the function


def assert_same(fast, slow):
    np.testing.assert_array_equal(fast.index, slow.index)
    np.testing.assert_array_equal(fast.depth, slow.depth)
    assert fast.depth.dtype == np.float32 and fast.index.dtype == np.int64


# oracle ---------------------------------------------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(scenes(), st.integers(0, 3), st.sampled_from(["square", "disc"]))
def test_matches_oracle_on_random_scenes(scene, radius, footprint):
    args = (scene.camera, scene.cam_from_world, scene.points_in_world)
    assert_same(zbuffer(*args, radius_px=radius, footprint=footprint),
                oracles.zbuffer(*args, radius_px=radius, footprint=footprint))


@pytest.mark.parametrize("radius, footprint, one_pass", [(0, "square", True), (2, "square", True),
                                                        (3, "disc", True), (2, "square", False),
                                                        (3, "disc", False)])
def test_matches_oracle_on_a_crowded_view_with_both_thread_counts(radius, footprint, one_pass, monkeypatch):
    # enough points per pixel for the per-thread buffers and their merge, threads even for this
    # small a view, and both splat paths (one pass with a ring of rows, or a pass per width)
    monkeypatch.setattr(zbuffer_module, "_PARALLEL_MIN_WORK", 0)
    if not one_pass:
        monkeypatch.setattr(zbuffer_module, "_SPLAT_RING_BYTES", 0)
    cam = PinholeCamera(width=40, height=30, fx=35.0, fy=33.0, cx=19.2, cy=14.9, distortion=(-0.2, 0.05, 0.001, 0, 0))
    cam_from_world = Rigid3.from_rotvec([0.1, -0.2, 0.3], translation=[1.0, 2.0, 3.0])
    rng = np.random.default_rng(3)
    points = cam_from_world.inverse().apply(points_in_camera(cam, rng, 2000, duplicates=400))
    slow = oracles.zbuffer(cam, cam_from_world, points, radius_px=radius, footprint=footprint)
    threads = numba.get_num_threads()
    try:
        for n in sorted({1, threads}):
            numba.set_num_threads(n)
            assert_same(zbuffer(cam, cam_from_world, points, radius_px=radius, footprint=footprint), slow)
    finally:
        numba.set_num_threads(threads)


# properties -----------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(scenes())
def test_never_keeps_a_farther_point(scene):
    zb = zbuffer(scene.camera, scene.cam_from_world, scene.points_in_world)
    rows, cols, depth, usable = oracles.pixels(scene.camera, scene.cam_from_world, scene.points_in_world)
    h, w = zb.shape
    inside = usable & (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    # every point is at least as far as what its pixel keeps ...
    assert (zb.depth[rows[inside], cols[inside]] <= depth[inside]).all()
    # ... and what a pixel keeps is a point of that pixel with that depth
    r, c = np.nonzero(zb.index >= 0)
    kept = zb.index[r, c]
    assert inside[kept].all()
    np.testing.assert_array_equal(rows[kept], r)
    np.testing.assert_array_equal(cols[kept], c)
    np.testing.assert_array_equal(depth[kept], zb.depth[r, c])
    assert np.isinf(zb.depth[zb.index < 0]).all()
    assert zb.filled.sum() == len({(a, b) for a, b in zip(rows[inside], cols[inside])})


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_splatting_only_adds_coverage_and_never_makes_a_pixel_farther(scene):
    args = (scene.camera, scene.cam_from_world, scene.points_in_world)
    previous = zbuffer(*args)
    for radius in (1, 2, 3):
        square = zbuffer(*args, radius_px=radius)
        disc = zbuffer(*args, radius_px=radius, footprint="disc")
        for splat in (square, disc):
            assert (splat.filled >= previous.filled).all()
            assert (splat.depth <= previous.depth).all()
        assert (square.filled >= disc.filled).all() and (square.depth <= disc.depth).all()
        previous = disc


def test_footprints():
    assert footprint_half_widths(3, "disc").tolist() == [0, 2, 2, 3, 2, 2, 0]
    assert footprint_half_widths(5, "disc").tolist() == [0, 3, 4, 4, 4, 5, 4, 4, 4, 3, 0]
    cam = PinholeCamera(width=9, height=9, fx=1.0, fy=1.0, cx=4.0, cy=4.0)
    disc = zbuffer(cam, Rigid3.identity(), [[0.0, 0.0, 1.0]], radius_px=2, footprint="disc")
    assert disc.filled.astype(int).tolist()[2:7] == [[0, 0, 0, 0, 1, 0, 0, 0, 0],
                                                     [0, 0, 0, 1, 1, 1, 0, 0, 0],
                                                     [0, 0, 1, 1, 1, 1, 1, 0, 0],
                                                     [0, 0, 0, 1, 1, 1, 0, 0, 0],
                                                     [0, 0, 0, 0, 1, 0, 0, 0, 0]]
    assert zbuffer(cam, Rigid3.identity(), [[0.0, 0.0, 1.0]], radius_px=2).filled.sum() == 25


def test_a_point_just_outside_the_image_splats_into_it():
    cam = PinholeCamera(width=4, height=4, fx=1.0, fy=1.0, cx=1.5, cy=1.5)
    zb = zbuffer(cam, Rigid3.identity(), [[-2.5, 0.0, 1.0]], radius_px=1)   # u = -1: column -1
    assert zb.index[:, 0].tolist() == [-1, 0, 0, 0] and (zb.index[:, 1:] == -1).all()


@pytest.mark.parametrize("n", [0, 50])
def test_points_behind_the_camera_or_empty_input_give_an_empty_buffer(n):
    cam = PinholeCamera(width=6, height=5, fx=4.0, fy=4.0, cx=2.5, cy=2.0)
    points = np.random.default_rng(0).uniform(-1, 1, (n, 3))
    points[:, 2] = -np.abs(points[:, 2])
    if n:
        points[:3] = 0.0                                      # on the camera centre: z = 0
    for radius in (0, 2):
        zb = zbuffer(cam, Rigid3.identity(), points, radius_px=radius)
        assert zb.shape == (5, 6) and (zb.index == -1).all() and np.isposinf(zb.depth).all()


# exact cases ----------------------------------------------------------------------------------
def test_plane_seen_head_on():
    cam = PinholeCamera(width=8, height=6, fx=4.0, fy=5.0, cx=3.5, cy=2.5)
    rows, cols = np.mgrid[0:6, 0:8]
    z = 2.0
    plane = np.stack([(cols - cam.cx) * z / cam.fx, (rows - cam.cy) * z / cam.fy, np.full(rows.shape, z)], -1)
    points = np.concatenate([plane.reshape(-1, 3) * 1.5, plane.reshape(-1, 3)])  # same rays, farther copy first
    world_from_cam = Rigid3.from_rotvec([0.0, 0.0, 0.0], translation=[10.0, -4.0, 1.5])
    zb = zbuffer(cam, world_from_cam.inverse(), world_from_cam.apply(points))
    np.testing.assert_array_equal(zb.index, 48 + np.arange(48).reshape(6, 8))
    np.testing.assert_allclose(zb.depth, 2.0, atol=1e-6)


def test_orthographic_birds_eye_sees_the_roof_over_the_ground():
    cam, cam_from_world = OrthographicCamera.birds_eye((0.0, 0.0, 10.0, 5.0), m_per_px=0.5, height_m=100.0)
    rows, cols = np.mgrid[0:10, 0:20]
    ground = np.stack([(cols + 0.5) * 0.5, 5.0 - (rows + 0.5) * 0.5, np.zeros(rows.shape)], -1).reshape(-1, 3)
    roof = ground[(ground[:, 0] > 2) & (ground[:, 0] < 4)] + [0.0, 0.0, 3.0]
    zb = zbuffer(cam, cam_from_world, np.concatenate([ground, roof]))
    on_roof = (cols * 0.5 + 0.25 > 2) & (cols * 0.5 + 0.25 < 4)
    np.testing.assert_allclose(zb.depth, np.where(on_roof, 97.0, 100.0))
    assert (zb.index[on_roof] >= 200).all() and (zb.index[~on_roof] == np.flatnonzero(~on_roof.ravel())).all()


# distortion -----------------------------------------------------------------------------------
DISTORTIONS = [(0.1, -0.05, 0.001, 0.002), (-0.28, 0.07, 0.0008, -0.0005, -0.008),
               (-0.3, 0.1, 0.001, -0.002, 0.02, 0.05, -0.01, 0.03)]


@pytest.mark.parametrize("distortion", DISTORTIONS)
def test_pixels_agree_with_opencv_project_points(distortion):
    cam = PinholeCamera(width=64, height=48, fx=50.0, fy=52.0, cx=31.7, cy=23.2, distortion=distortion)
    rng = np.random.default_rng(5)
    points = points_in_camera(cam, rng, 4000)
    points = points[(points[:, 2] > 0) & (np.hypot(points[:, 0], points[:, 1]) < 0.9 * cam.valid_radius * points[:, 2])]
    ref, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), cam.K, cam.distortion_array)
    ref = ref.reshape(-1, 2)
    f = (ref + 0.5) % 1.0
    far_from_edges = (np.minimum(f, 1.0 - f) > 1e-6).all(axis=1)
    expected_col, expected_row = np.floor(ref[:, 0] + 0.5), np.floor(ref[:, 1] + 0.5)
    inside = (expected_col >= 0) & (expected_col < 64) & (expected_row >= 0) & (expected_row < 48)
    p = project_points(cam, Rigid3.identity(), points)
    check = far_from_edges
    np.testing.assert_array_equal(p.valid[check], inside[check])
    np.testing.assert_array_equal(p.rows[check & inside], expected_row[check & inside])
    np.testing.assert_array_equal(p.cols[check & inside], expected_col[check & inside])
    zb = zbuffer(cam, Rigid3.identity(), points)
    r, c = np.nonzero(zb.filled)
    owners = zb.index[r, c]
    ok = far_from_edges[owners]
    assert ok.mean() > 0.99
    np.testing.assert_array_equal(expected_row[owners[ok]], r[ok])
    np.testing.assert_array_equal(expected_col[owners[ok]], c[ok])


def test_far_off_axis_points_that_opencv_folds_into_the_image_are_ignored():
    cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5, distortion=(-0.5, 0.0, 0.0, 0.0))
    assert cam.valid_radius == pytest.approx(np.sqrt(1 / 1.5), rel=1e-6)   # d/dr (r - 0.5 r^3) = 0
    angle = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    r = 1.3                                             # r_d = 1.3 - 0.5 * 1.3^3 = 0.20: inside
    points = np.stack([r * np.cos(angle), r * np.sin(angle), np.ones_like(angle)], 1) * 4.0
    ref, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), cam.K, cam.distortion_array)
    assert cam.in_image(ref.reshape(-1, 2)).all()        # OpenCV puts all of them in the image
    assert (zbuffer(cam, Rigid3.identity(), points).index == -1).all()
    assert not project_points(cam, Rigid3.identity(), points).valid.any()


# precision ------------------------------------------------------------------------------------
def test_utm_coordinates_give_the_same_buffer_as_near_the_origin():
    cam = PinholeCamera(width=48, height=32, fx=40.0, fy=40.0, cx=23.5, cy=15.5, distortion=(-0.1, 0.01, 0.0, 0.0))
    rng = np.random.default_rng(11)
    rows, cols = np.mgrid[0:32, 0:48]
    u = cols.ravel() + rng.uniform(-0.3, 0.3, rows.size)
    v = rows.ravel() + rng.uniform(-0.3, 0.3, rows.size)
    xy = cam.undistort(np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy], 1))
    depth = rng.permutation(np.arange(rows.size))[:, None] * 0.002 + 5.0   # distinct, 2 mm apart
    layer = np.concatenate([xy * depth, depth], 1)
    points_in_cam = np.concatenate([layer, layer[rng.permutation(rows.size)] * [1, 1, 1.001]])
    world_from_cam = Rigid3.from_rotvec([1.2, -0.3, 0.4])
    offset = np.array([512_345.0, 5_412_345.0, 250.0])
    near = zbuffer(cam, world_from_cam.inverse(), world_from_cam.apply(points_in_cam))
    utm_pose = Rigid3(world_from_cam.rotation, offset).inverse()
    far = zbuffer(cam, utm_pose, world_from_cam.apply(points_in_cam) + offset)
    assert near.filled.mean() > 0.99
    np.testing.assert_array_equal(far.index, near.index)
    np.testing.assert_allclose(far.depth, near.depth, rtol=1e-6)


# input handling -------------------------------------------------------------------------------
def test_accepts_a_point_cloud_and_float32_points():
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    points = np.array([[0.0, 0.0, 2.0], [0.5, 0.5, 1.0]])
    expected = zbuffer(cam, Rigid3.identity(), points)
    for given_points in (PointCloud(points), points.astype(np.float32), points.tolist(), np.asfortranarray(points)):
        assert_same(zbuffer(cam, Rigid3.identity(), given_points), expected)


@pytest.mark.parametrize("kwargs, match", [
    ({"points_in_world": [[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]]},
     r"points_in_world: 1 of 2 points have NaN or inf .*row 1"),
    ({"points_in_world": [[0.0, np.inf, 1.0]]}, r"points_in_world: 1 of 1 points have NaN or inf"),
    ({"points_in_world": np.zeros((3, 2))}, r"points_in_world: expected shape \(N, 3\), got shape \(3, 2\)"),
    ({"points_in_world": np.array([["a", "b", "c"]])}, r"points_in_world: expected numeric"),
    ({"radius_px": -1}, r"radius_px: expected an integer >= 0, got -1"),
    ({"radius_px": 1.5}, r"radius_px: expected an integer"),
    ({"radius_px": 65}, r"radius_px: expected at most 64, got 65"),
    ({"footprint": "circle"}, r"footprint: expected one of \('square', 'disc'\), got 'circle'"),
    ({"camera": "pinhole"}, r"camera: expected a PinholeCamera or OrthographicCamera, got str"),
    ({"cam_from_world": np.eye(4)}, r"cam_from_world: expected a Rigid3"),
])
def test_bad_input_names_the_argument(kwargs, match):
    args = {"camera": PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0),
            "cam_from_world": Rigid3.identity(), "points_in_world": np.zeros((1, 3))}
    args.update(kwargs)
    with pytest.raises(ValidationError, match=match):
        zbuffer(args.pop("camera"), args.pop("cam_from_world"), args.pop("points_in_world"), **args)
