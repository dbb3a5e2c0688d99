"""PinholeCamera / OrthographicCamera against OpenCV, image resizing and cropping, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crossdomain.core.camera import (KERNEL_PARAMS, MODEL_ORTHOGRAPHIC, MODEL_PINHOLE, OrthographicCamera,
                                     PinholeCamera, camera_from_dict)
from crossdomain.core.errors import ValidationError

DISTORTIONS = {
    "k1k2p1p2": (0.1, -0.05, 0.001, 0.002),
    "k1k2p1p2k3": (-0.28, 0.07, 0.0008, -0.0005, -0.008),
    "rational": (-0.3, 0.1, 0.001, -0.002, 0.02, 0.05, -0.01, 0.03),
    "rational_strong": (2.5, -0.4, 0.001, 0.002, 0.1, 2.8, 0.3, 0.4),
    "barrel_strong": (-0.45, 0.2, 0.0, 0.0, -0.04),
}


def make_camera(distortion=None, **kw):
    args = dict(width=640, height=480, fx=500.0, fy=510.0, cx=320.3, cy=241.2, distortion=distortion)
    args.update(kw)
    return PinholeCamera(**args)


def points_in_fov(camera, n, rng, *, fraction=0.95):
    """Points at 0.5..20 m whose normalised radius is inside the camera's valid field."""
    r_max = min(camera.valid_radius * fraction, 1.5)
    r = r_max * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0.5, 20.0, n)
    return np.stack([r * np.cos(a) * z, r * np.sin(a) * z, z], axis=1)


# OpenCV references --------------------------------------------------------------------------
@pytest.mark.parametrize("name", [None, *DISTORTIONS])
def test_project_agrees_with_opencv(name):
    cam = make_camera(DISTORTIONS.get(name))
    p = points_in_fov(cam, 500, np.random.default_rng(1))
    ours = cam.project(p)
    dist = np.zeros(5) if cam.distortion is None else np.array(cam.distortion)
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, dist)
    assert not np.isnan(ours).any()
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", [None, *DISTORTIONS])
def test_undistort_agrees_with_opencv_run_to_convergence(name):
    cam = make_camera(DISTORTIONS.get(name))
    p = points_in_fov(cam, 300, np.random.default_rng(2), fraction=0.8)
    uv = cam.project(p)
    dist = np.zeros(5) if cam.distortion is None else np.array(cam.distortion)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 500, 1e-15)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, dist, criteria=criteria).reshape(-1, 2)
    xy_d = np.stack([(uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy], axis=1)
    np.testing.assert_allclose(cam.undistort(xy_d), ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cam.undistort(xy_d), p[:, :2] / p[:, 2:], rtol=0, atol=1e-12)
    ref_px = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, dist, P=cam.K, criteria=criteria).reshape(-1, 2)
    np.testing.assert_allclose(cam.undistort_pixels(uv), ref_px, rtol=0, atol=1e-7)


def test_undistort_is_exact_where_opencv_default_is_not():
    cam = make_camera(DISTORTIONS["barrel_strong"], fx=300.0, fy=300.0)
    r = np.linspace(0.1, 0.99 * cam.valid_radius, 6)
    p = np.stack([r, np.zeros_like(r), np.ones_like(r)], axis=1)
    uv = cam.project(p)
    default = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(cam.distortion)).reshape(-1, 2)
    assert np.abs(default[:, 0] - r).max() > 0.05  # 5 fixed-point steps are far off near the edge
    np.testing.assert_allclose(cam.unproject(uv, p[:, 2]), p, rtol=0, atol=1e-12)


def test_project_formula_without_distortion():
    cam = PinholeCamera(width=100, height=80, fx=50.0, fy=40.0, cx=49.5, cy=39.5)
    p = np.array([[1.0, -2.0, 4.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(cam.project(p), [[50 * 0.25 + 49.5, 40 * -0.5 + 39.5], [49.5, 39.5]])


def test_unproject_is_the_paper_formula():
    cam = PinholeCamera(width=100, height=80, fx=50.0, fy=40.0, cx=49.5, cy=39.5)
    uv = np.array([[0.0, 0.0], [99.0, 79.0], [10.5, 20.25]])
    z = np.array([2.0, 0.5, 3.0])
    expected = np.stack([(uv[:, 0] - 49.5) * z / 50.0, (uv[:, 1] - 39.5) * z / 40.0, z], axis=1)
    np.testing.assert_array_equal(cam.unproject(uv, z), expected)


def test_behind_and_on_the_camera_plane_is_nan_and_rows_stay():
    cam = make_camera(DISTORTIONS["k1k2p1p2"])
    uv = cam.project([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0, -2.0], [0.1, 0.1, 1.0]])
    assert uv.shape == (4, 2)
    assert np.isnan(uv[1:3]).all() and not np.isnan(uv[[0, 3]]).any()


# the valid field of a distortion model ------------------------------------------------------
def test_valid_radius_of_barrel_distortion_is_analytic():
    cam = make_camera((-0.1, 0.0, 0.0, 0.0))
    assert cam.valid_radius == pytest.approx(np.sqrt(1 / 0.3), rel=1e-12)
    assert make_camera((0.1, 0.0, 0.0, 0.0)).valid_radius == np.inf
    assert make_camera().valid_radius == np.inf


def test_valid_radius_stops_at_the_rational_pole():
    # denominator 1 - r^2 reaches 0 at r = 1 while the numerator keeps growing
    cam = make_camera((0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0))
    assert cam.valid_radius == pytest.approx(1.0, abs=1e-9)


def test_folded_back_points_are_nan_not_in_the_image():
    cam = make_camera((-0.1, 0.0, 0.0, 0.0))
    p = np.array([[3.0, 0.0, 1.0]])  # 72 degrees off axis, r * (1 - 0.1 r^2) = 0.3
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, np.array(cam.distortion))
    assert cam.in_image(ref.reshape(-1, 2)).all()  # OpenCV puts it inside the image
    assert np.isnan(cam.project(p)).all()
    # a distorted position no undistorted point reaches has no inverse
    assert np.isnan(cam.undistort(np.array([[1.3, 0.0]]))).all()


# properties ---------------------------------------------------------------------------------
pixel_fraction = st.floats(0.02, 0.98, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([None, *DISTORTIONS]), pixel_fraction, pixel_fraction, st.floats(0.1, 100.0))
def test_unproject_then_project_is_identity(name, fu, fv, z):
    cam = make_camera(DISTORTIONS.get(name))
    uv = np.array([[fu * cam.width, fv * cam.height]])
    p = cam.unproject(uv, np.array([z]))
    if np.isnan(p).any():
        # only the strong rational model folds back inside the image: its corners, beyond the
        # largest distorted radius 0.7186 that the valid field reaches, have no inverse
        assert name == "rational_strong"
        assert np.hypot((uv[0, 0] - cam.cx) / cam.fx, (uv[0, 1] - cam.cy) / cam.fy) > 0.7
        return
    np.testing.assert_allclose(p[0, 2], z)
    np.testing.assert_allclose(cam.project(p), uv, rtol=0, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([None, *DISTORTIONS]), st.integers(0, 2**32 - 1))
def test_project_then_unproject_is_identity(name, seed):
    cam = make_camera(DISTORTIONS.get(name))
    p = points_in_fov(cam, 20, np.random.default_rng(seed))
    np.testing.assert_allclose(cam.unproject(cam.project(p), p[:, 2]), p, rtol=0, atol=1e-9)


# the image and the camera -------------------------------------------------------------------
def coordinate_image(width, height):
    """(H, W, 2) float32: each pixel holds its own (u, v)."""
    v, u = np.mgrid[:height, :width].astype(np.float32)
    return np.dstack([u, v])


def sample(image, uv):
    """Bilinear lookup of an (H, W, 2) image at (N, 2) pixel positions inside it (float64;
    cv2.remap quantises positions to 1/32 pixel)."""
    u, v = uv[:, 0], uv[:, 1]
    c0, r0 = np.floor(u).astype(int), np.floor(v).astype(int)
    a, b = (u - c0)[:, None], (v - r0)[:, None]
    img = image.astype(np.float64)
    return ((1 - a) * (1 - b) * img[r0, c0] + a * (1 - b) * img[r0, c0 + 1]
            + (1 - a) * b * img[r0 + 1, c0] + a * b * img[r0 + 1, c0 + 1])


def points_seen_by(camera, n, rng, *, margin_px=2.0):
    """Points at 0.5..20 m that project at least ``margin_px`` inside ``camera``'s image."""
    uv = np.stack([rng.uniform(margin_px, camera.width - 1 - margin_px, n),
                   rng.uniform(margin_px, camera.height - 1 - margin_px, n)], axis=1)
    return camera.unproject(uv, rng.uniform(0.5, 20.0, n))


@pytest.mark.parametrize("size", [(32, 24), (100, 75), (45, 61)])
@pytest.mark.parametrize("name", [None, "k1k2p1p2k3"])
def test_resized_camera_follows_cv2_resize(size, name):
    cam = make_camera(DISTORTIONS.get(name), width=64, height=48, fx=40.0, fy=42.0, cx=31.2, cy=24.1)
    small = cam.resized(*size)
    resized = cv2.resize(coordinate_image(64, 48), size, interpolation=cv2.INTER_LINEAR)
    p = points_seen_by(small, 200, np.random.default_rng(3), margin_px=1.5)
    # the resized image, read where the resized camera projects a point, holds the position at
    # which the original camera projects it (bilinear resizing of a linear ramp is exact)
    np.testing.assert_allclose(sample(resized, small.project(p)), cam.project(p), rtol=0, atol=1e-4)
    assert small.distortion == cam.distortion


def test_cropped_camera_follows_the_crop():
    cam = make_camera(DISTORTIONS["k1k2p1p2"], width=64, height=48, fx=40.0, fy=42.0, cx=31.2, cy=24.1)
    crop = cam.cropped(10, 5, 30, 20)
    image = coordinate_image(64, 48)[5:25, 10:40]
    crop.check_image(image)
    p = points_seen_by(crop, 100, np.random.default_rng(4), margin_px=1e-3)
    uv = crop.project(p)
    assert crop.in_image(uv).all()
    np.testing.assert_allclose(sample(image, uv), cam.project(p), rtol=0, atol=1e-5)
    np.testing.assert_allclose(uv, cam.project(p) - [10, 5], rtol=0, atol=1e-9)
    with pytest.raises(ValidationError, match=r"crop \(40, 5, 30, 20\): outside the 64x48 image"):
        cam.cropped(40, 5, 30, 20)


def test_resize_maps_pixel_centres():
    cam = PinholeCamera(width=4, height=2, fx=1.0, fy=1.0, cx=1.5, cy=0.5)
    half = cam.resized(2, 1)
    assert (half.cx, half.cy, half.fx, half.fy) == (0.5, 0.0, 0.5, 0.5)  # c' = (c + 0.5) s - 0.5


def test_in_image_edges():
    cam = PinholeCamera(width=4, height=3, fx=1.0, fy=1.0, cx=1.5, cy=1.0)
    uv = np.array([[-0.5, -0.5], [3.49, 2.49], [3.5, 0.0], [0.0, 2.5], [-0.51, 0.0], [np.nan, 0.0]])
    assert cam.in_image(uv).tolist() == [True, True, False, False, False, False]


def test_check_image():
    cam = PinholeCamera(width=4, height=3, fx=1.0, fy=1.0, cx=1.5, cy=1.0)
    cam.check_image(np.zeros((3, 4)))
    cam.check_image(np.zeros((3, 4, 3)))
    with pytest.raises(ValidationError, match=r"photo: shape \(4, 3, 3\) \(3x4 pixels\) disagrees with the "
                                              r"camera's 4x3 \(expected shape \(3, 4\[, C\]\)\)"):
        cam.check_image(np.zeros((4, 3, 3)), name="photo")
    with pytest.raises(ValidationError, match=r"image: shape \(3,\) disagrees"):
        cam.check_image(np.zeros(3))


# parameters ---------------------------------------------------------------------------------
def test_K_from_K_and_kernel_array():
    cam = make_camera(DISTORTIONS["k1k2p1p2"])
    np.testing.assert_array_equal(cam.K, [[500.0, 0, 320.3], [0, 510.0, 241.2], [0, 0, 1]])
    assert PinholeCamera.from_K(cam.K, 640, 480, distortion=cam.distortion) == cam
    a = cam.as_array()
    assert a.shape == (KERNEL_PARAMS,)
    np.testing.assert_array_equal(a, [MODEL_PINHOLE, 500.0, 510.0, 320.3, 241.2, 0.1, -0.05, 0.001, 0.002, 0, 0, 0, 0])
    np.testing.assert_array_equal(make_camera(DISTORTIONS["rational"]).as_array()[5:], DISTORTIONS["rational"])
    with pytest.raises(ValidationError, match="K: expected"):
        PinholeCamera.from_K([[500, 1, 320], [0, 500, 240], [0, 0, 1]], 640, 480)


def test_distortion_normalisation():
    assert make_camera([0, 0, 0, 0, 0]).distortion is None
    assert make_camera(np.array([0.1, 0, 0, 0])).distortion == (0.1, 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(make_camera((0.1, 0, 0, 0)).distortion_array, [0.1, 0, 0, 0, 0])
    np.testing.assert_array_equal(make_camera().distortion_array, np.zeros(5))
    assert len(make_camera(DISTORTIONS["rational"]).distortion_array) == 8


@pytest.mark.parametrize("name", [None, "rational"])
def test_dict_round_trip(name):
    cam = make_camera(DISTORTIONS.get(name))
    assert camera_from_dict(cam.to_dict()) == cam
    ortho = OrthographicCamera(width=10, height=5, m_per_px=0.1, cx=-0.5, cy=-0.5)
    assert camera_from_dict(ortho.to_dict()) == ortho
    with pytest.raises(ValidationError, match="camera model 'fisheye'"):
        camera_from_dict({"model": "fisheye"})
    with pytest.raises(ValidationError, match="camera: missing fx, fy"):
        camera_from_dict({"width": 3, "height": 2, "cx": 1, "cy": 1})


@pytest.mark.parametrize("kw, match", [
    ({"fx": 0.0}, "fx: expected a finite value > 0, got 0.0"),
    ({"fy": -5.0}, "fy: expected a finite value > 0, got -5.0"),
    ({"fx": np.nan}, "fx: expected a finite value > 0"),
    ({"cx": np.inf}, "cx: expected a finite number, got inf"),
    ({"cy": "centre"}, "cy: expected a finite number, got 'centre'"),
    ({"width": 0}, "width: expected an integer > 0, got 0"),
    ({"height": 2.5}, "height: expected an integer, got 2.5"),
    ({"distortion": (0.1, 0.2, 0.3)}, "distortion: expected 4, 5 or 8 OpenCV coefficients .* got 3"),
    ({"distortion": np.zeros(6)}, "distortion: expected 4, 5 or 8 .* got 6"),
    ({"distortion": (0.1, np.nan, 0, 0)}, "distortion: contains NaN or inf"),
    ({"distortion": "k1"}, "distortion: expected OpenCV coefficients"),
])
def test_bad_parameters_name_the_argument(kw, match):
    with pytest.raises(ValidationError, match=match):
        make_camera(**kw)


def test_bad_points_and_pixels_name_the_argument():
    cam = make_camera(DISTORTIONS["k1k2p1p2"])
    with pytest.raises(ValidationError, match="points_in_cam: 1 of 2 points have NaN or inf"):
        cam.project([[0.0, 0.0, 1.0], [0.0, np.inf, 1.0]])
    with pytest.raises(ValidationError, match=r"points_in_cam: expected shape \(N, 3\), got shape \(2, 2\)"):
        cam.project(np.zeros((2, 2)))
    with pytest.raises(ValidationError, match=r"pixels: expected shape \(N, 2\)"):
        cam.unproject(np.zeros((2, 3)), np.ones(2))
    with pytest.raises(ValidationError, match=r"depth: expected shape \(2,\), got shape \(3,\)"):
        cam.unproject(np.zeros((2, 2)), np.ones(3))
    with pytest.raises(ValidationError, match="pixels: contains NaN or inf"):
        cam.unproject([[np.nan, 0.0]], [1.0])
    with pytest.raises(ValidationError, match=r"xy: expected shape \(N, 2\)"):
        cam.distort(np.zeros(2))
    with pytest.raises(ValidationError, match=r"resized|width: expected an integer > 0"):
        cam.resized(0, 10)


# orthographic -------------------------------------------------------------------------------
def test_birds_eye_rotated_heading():
    cam, cam_from_world = OrthographicCamera.birds_eye((0.0, 0.0, 4.0, 2.0), m_per_px=0.5, heading_deg=90.0)
    assert (cam.width, cam.height) == (8, 4)
    # heading 90: image u runs north (+y); the region's (a, b) = (along, left) frame maps a -> y, b -> -x
    world = np.array([[-1.75, 0.25, 0.0]])  # a = 0.25, b = 1.75: top-left pixel centre
    np.testing.assert_allclose(cam.project(cam_from_world.apply(world)), [[0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(cam_from_world.apply(world)[0, 2], 1000.0)  # height_m above z = 0
    assert np.linalg.det(cam_from_world.rotation) == pytest.approx(1.0)


def test_orthographic_round_trip_and_kernel_array():
    cam = OrthographicCamera(width=10, height=5, m_per_px=0.2, cx=4.5, cy=2.0)
    p = np.array([[0.3, -0.1, 7.0], [1.0, 0.4, 2.0]])
    np.testing.assert_allclose(cam.unproject(cam.project(p), p[:, 2]), p, atol=1e-14)
    assert np.isnan(cam.project([[0.0, 0.0, -1.0]])).all()
    np.testing.assert_array_equal(cam.as_array()[:5], [MODEL_ORTHOGRAPHIC, 5.0, 5.0, 4.5, 2.0])
    cam.check_image(np.zeros((5, 10)))
    with pytest.raises(ValidationError, match=r"raster: shape \(10, 5\)"):
        cam.check_image(np.zeros((10, 5)), name="raster")


@pytest.mark.parametrize("call, match", [
    (lambda: OrthographicCamera(width=4, height=4, m_per_px=0.0, cx=0, cy=0), "m_per_px: expected a finite value > 0"),
    (lambda: OrthographicCamera(width=4, height=4, m_per_px=1.0, cx=np.nan, cy=0), "cx: expected a finite number"),
    (lambda: OrthographicCamera.birds_eye((0, 0, -1, 1), m_per_px=1.0), "bounds_xy: expected xmin < xmax"),
    (lambda: OrthographicCamera.birds_eye((0, 0, 1), m_per_px=1.0), r"bounds_xy: expected shape \(4,\)"),
])
def test_orthographic_bad_input(call, match):
    with pytest.raises(ValidationError, match=match):
        call()


def test_numpy_scalars_read_as_numbers_in_messages():
    with pytest.raises(ValidationError, match=r"fx: expected a finite value > 0, got -5.0$"):
        make_camera(fx=np.float64(-5.0))
