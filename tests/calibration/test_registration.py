from __future__ import annotations

import numpy as np
import pytest

from calibration.registration import PoseEstimate, read_correspondences, refine_pose, reprojection_errors
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3

CAMERA = PinholeCamera(width=1280, height=960, fx=1100.0, fy=1100.0, cx=640.0, cy=480.0,
                       distortion=(-0.08, 0.02, 0.0005, -0.0003))


def _scene(n: int, *, outlier_fraction: float, noise_px: float, seed: int, origin=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    world_from_cam = Rigid3.from_rotvec([0.2, -0.4, 0.1], translation=np.asarray(origin) + [1.0, -2.0, 1.5])
    cam_from_world = world_from_cam.inverse()
    points_in_cam = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(6, 20, n)])
    points_in_world = world_from_cam.apply(points_in_cam)
    pixels = CAMERA.project(points_in_cam) + rng.normal(0, noise_px, (n, 2))
    outliers = rng.permutation(n)[: int(round(outlier_fraction * n))]
    pixels[outliers] = rng.uniform([0, 0], [1280, 960], (len(outliers), 2))
    is_outlier = np.zeros(n, bool)
    is_outlier[outliers] = True
    return cam_from_world, points_in_world, pixels, is_outlier


def _pose_error(a: Rigid3, b: Rigid3) -> tuple[float, float]:
    angle_deg = float(np.degrees(np.linalg.norm((a.inverse() @ b).rotvec())))
    return angle_deg, float(np.linalg.norm(a.center - b.center))


def test_pnp_recovers_the_pose_with_20_percent_outliers():
    truth, points, pixels, is_outlier = _scene(200, outlier_fraction=0.2, noise_px=0.5, seed=0)
    est = refine_pose(points, pixels, CAMERA, threshold_px=3.0)
    assert isinstance(est, PoseEstimate)
    angle, offset = _pose_error(est.cam_from_world, truth)
    assert angle < 0.05 and offset < 0.02                    # degrees, metres (points 6-20 m away)
    # every true inlier kept, no outlier accepted (outliers land uniformly; none within 3 px by chance)
    assert est.inliers[~is_outlier].all()
    assert not est.inliers[is_outlier].any()
    assert est.rms_after_px == pytest.approx(0.5 * np.sqrt(2), rel=0.15)   # noise of 0.5 px per axis
    assert est.rms_after_px <= est.rms_before_px + 1e-9
    np.testing.assert_allclose(est.residuals_px, reprojection_errors(CAMERA, est.cam_from_world, points, pixels))


def test_refinement_reduces_the_error_of_an_initial_pose():
    truth, points, pixels, _ = _scene(60, outlier_fraction=0.2, noise_px=0.3, seed=1)
    rough = Rigid3.from_rotvec([0.0, 0.01, 0.0]) @ truth          # ~0.6 degrees off
    est = refine_pose(points, pixels, CAMERA, cam_from_world_init=rough)
    rough_rms = float(np.sqrt(np.mean(reprojection_errors(CAMERA, rough, points, pixels)[est.inliers] ** 2)))
    assert est.rms_before_px == pytest.approx(rough_rms)
    assert est.rms_before_px > 5.0 and est.rms_after_px < 0.6


def test_survey_coordinates_keep_millimetres():
    truth, points, pixels, _ = _scene(80, outlier_fraction=0.2, noise_px=0.0, seed=2, origin=(512_000.0, 5_403_000.0, 100.0))
    est = refine_pose(points, pixels, CAMERA)
    angle, offset = _pose_error(est.cam_from_world, truth)
    assert offset < 1e-3 and angle < 1e-4
    assert est.rms_after_px < 1e-4


def test_bad_correspondences():
    _, points, pixels, _ = _scene(30, outlier_fraction=0.0, noise_px=0.0, seed=3)
    with pytest.raises(ValidationError, match="at least 6 correspondences, got 5"):
        refine_pose(points[:5], pixels[:5], CAMERA)
    with pytest.raises(ValidationError, match="pixels: expected shape"):
        refine_pose(points, pixels[:10], CAMERA)
    rng = np.random.default_rng(0)
    with pytest.raises(ValidationError, match="RANSAC PnP found no pose"):
        refine_pose(points, rng.uniform(0, 1000, pixels.shape), CAMERA, threshold_px=0.5)


def test_correspondence_csv(tmp_path):
    path = tmp_path / "pairs.csv"
    path.write_text("# picked in CloudCompare\nlabel,u,v,x,y,z\npier,812.5,533.0,512344.18,5403215.02,101.95\n"
                    "deck,100,200,1,2,3\n")
    points, pixels = read_correspondences(path)
    np.testing.assert_array_equal(points, [[512344.18, 5403215.02, 101.95], [1, 2, 3]])
    np.testing.assert_array_equal(pixels, [[812.5, 533.0], [100, 200]])
    path.write_text("u,v,x,y\n1,2,3,4\n")
    with pytest.raises(FileFormatError, match="missing column"):
        read_correspondences(path)
    path.write_text("u,v,x,y,z\n1,2,3,four,5\n")
    with pytest.raises(FileFormatError, match="row 1: column y is 'four'"):
        read_correspondences(path)
    path.write_text("u,v,x,y,z\n")
    with pytest.raises(FileFormatError, match="no point pairs"):
        read_correspondences(path)
    with pytest.raises(FileNotFoundError):
        read_correspondences(tmp_path / "none.csv")
