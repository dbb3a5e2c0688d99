from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from calibration._common import CalibrationWarning
from calibration.intrinsics import Charuco, Checkerboard, calibrate_images, calibrate_points
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3

BOARD = Checkerboard(rows=7, cols=9, square_m=0.04)


def _relative_errors(camera: PinholeCamera, truth: PinholeCamera) -> dict[str, float]:
    return {k: abs(getattr(camera, k) / getattr(truth, k) - 1) for k in ("fx", "fy", "cx", "cy")}


def test_checkerboard_calibration_recovers_the_rendering_camera(checkerboard_photos, true_camera):
    result = calibrate_images(checkerboard_photos, BOARD, progress=False)
    errors = _relative_errors(result.camera, true_camera)
    assert max(errors.values()) < 0.005, errors
    assert result.rms_px < 0.5
    assert (result.camera.width, result.camera.height) == (640, 480)
    assert len(result.per_image_rms_px) == 12 and not result.skipped
    assert all(0 < e < 0.5 for e in result.per_image_rms_px.values())
    # overall RMS is the corner-weighted mean of the per-image RMS (same corner count per image)
    per = np.array(list(result.per_image_rms_px.values()))
    assert result.rms_px == pytest.approx(np.sqrt(np.mean(per ** 2)), rel=1e-9)
    # the distortion is recovered where it matters: projections agree with the true camera
    corners = np.array([[x, y, 1.0] for x in np.linspace(-0.55, 0.55, 9) for y in np.linspace(-0.42, 0.42, 7)])
    np.testing.assert_allclose(result.camera.project(corners), true_camera.project(corners), atol=0.6)


def test_calibration_poses_match_the_rendered_ones(tmp_path, photo_writer):
    poses = photo_writer["checkerboard"](tmp_path, n_views=5, seed=3)
    result = calibrate_images(tmp_path, BOARD, progress=False, min_images=5)
    for k, truth in enumerate(poses):
        est = result.cam_from_board[f"view_{k:02d}.png"]
        assert np.linalg.norm(est.translation - truth.translation) < 3e-3        # metres, at ~0.5 m
        angle = np.degrees(np.linalg.norm((est.inverse() @ truth).rotvec()))
        assert angle < 0.3


def test_skipped_images_are_named_in_warnings(tmp_path, checkerboard_photos):
    for k in range(4):
        (tmp_path / f"view_{k:02d}.png").write_bytes((checkerboard_photos / f"view_{k:02d}.png").read_bytes())
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 200, np.uint8))
    (tmp_path / "broken.jpg").write_bytes(b"not a jpeg")
    small = cv2.resize(cv2.imread(str(checkerboard_photos / "view_05.png")), (320, 240), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(tmp_path / "small.png"), small)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = calibrate_images(tmp_path, BOARD, progress=False)
    messages = sorted(str(w.message) for w in caught if issubclass(w.category, CalibrationWarning))
    assert messages == [
        "blank.png: checkerboard of 7 x 9 squares not found; skipped",
        "broken.jpg: not a readable image; skipped",
        "small.png: size 320x240 differs from the other images' 640x480; skipped",
    ]
    assert sorted(result.skipped) == ["blank.png", "broken.jpg", "small.png"]
    assert len(result.per_image_rms_px) == 4
    assert result.metadata()["skipped"]["broken.jpg"] == "not a readable image"


def test_too_few_usable_images_is_one_clear_error(tmp_path, checkerboard_photos):
    (tmp_path / "view_00.png").write_bytes((checkerboard_photos / "view_00.png").read_bytes())
    (tmp_path / "a.png").write_bytes(b"")
    (tmp_path / "b.png").write_bytes(b"garbage")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        with pytest.raises(ValidationError) as exc:
            calibrate_images(tmp_path, BOARD, progress=False)
    msg = str(exc.value)
    assert "1 of 3 images usable, need at least 3" in msg
    assert "not a readable image: 'a.png', 'b.png'" in msg
    assert "\n" not in msg


def test_empty_folder_and_missing_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("no images here")
    with pytest.raises(ValidationError, match="no image files"):
        calibrate_images(tmp_path, BOARD, progress=False)
    with pytest.raises(FileNotFoundError):
        calibrate_images(tmp_path / "missing", BOARD, progress=False)


def test_calibrate_points_is_exact_on_exact_corners():
    truth = PinholeCamera(width=640, height=480, fx=610.0, fy=605.0, cx=330.0, cy=242.0,
                          distortion=(0.08, -0.15, 0.001, 0.0005, 0.02))
    board = BOARD.object_points()
    rng = np.random.default_rng(1)
    poses = [Rigid3.from_rotvec(rng.uniform(-0.5, 0.5, 3), [-0.15, -0.1, rng.uniform(0.5, 0.8)]) for _ in range(8)]
    pixels = [truth.project(p.apply(board)) for p in poses]
    result = calibrate_points([board] * 8, pixels, (640, 480), names=[f"p{i}" for i in range(8)])
    for key in ("fx", "fy", "cx", "cy"):
        assert getattr(result.camera, key) == pytest.approx(getattr(truth, key), abs=0.01)
    np.testing.assert_allclose(result.camera.distortion, truth.distortion, atol=2e-3)
    assert result.rms_px < 1e-3
    assert list(result.per_image_rms_px) == [f"p{i}" for i in range(8)]
    assert set(result.std) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}


@pytest.mark.parametrize("terms", [0, 4, 5, 8])
def test_distortion_terms_choose_the_model(terms):
    truth = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0,
                          distortion=(-0.1, 0.02, 0.0, 0.0))
    board = BOARD.object_points()
    rng = np.random.default_rng(2)
    poses = [Rigid3.from_rotvec([0.3 * np.cos(a), 0.3 * np.sin(a), 0.1], [-0.14, -0.1, 0.45])
             for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    pixels = [truth.project(p.apply(board)) + rng.normal(0, 0.05, (48, 2)) for p in poses]
    result = calibrate_points([board] * 6, pixels, (320, 240), distortion_terms=terms)
    if terms == 0:
        assert result.camera.distortion is None
        assert result.rms_px > 0.1                      # a pinhole model cannot absorb the distortion
    else:
        assert len(result.camera.distortion) == terms
        assert result.rms_px < 0.1
        if terms in (4, 5):
            assert result.camera.distortion[0] == pytest.approx(-0.1, abs=0.02)


def test_pattern_arguments_are_validated():
    with pytest.raises(ValidationError, match="at least 3 x 3 squares"):
        Checkerboard(rows=2, cols=9, square_m=0.04)
    with pytest.raises(ValidationError, match="square_m"):
        Checkerboard(rows=7, cols=9, square_m=0.0)
    with pytest.raises(ValidationError, match="marker_m: expected less than square_m"):
        Charuco(rows=5, cols=7, square_m=0.04, marker_m=0.05)
    with pytest.raises(ValidationError, match="dictionary"):
        Charuco(rows=5, cols=7, square_m=0.04, marker_m=0.03, dictionary="DICT_9X9")
    with pytest.raises(ValidationError, match="has 50 markers"):
        Charuco(rows=11, cols=11, square_m=0.04, marker_m=0.03, dictionary="DICT_4X4_50")
    with pytest.raises(ValidationError, match="distortion_terms"):
        calibrate_points([BOARD.object_points()], [np.zeros((48, 2))], (64, 48), distortion_terms=3)


def test_charuco_calibration(tmp_path, photo_writer, true_camera):
    board = Charuco(rows=5, cols=7, square_m=0.04, marker_m=0.03)
    px = 60
    texture = board.board().generateImage((7 * px, 5 * px), marginSize=0, borderBits=1)
    center = np.array([3.5 * 0.04, 2.5 * 0.04, 0.0])
    photo_writer["photos"](tmp_path, texture, 0.04 / px, Rigid3.identity(), center, n_views=8, seed=5,
                           distance_m=(0.4, 0.5))
    result = calibrate_images(tmp_path, board, progress=False)
    assert not result.skipped
    errors = _relative_errors(result.camera, true_camera)
    assert max(errors.values()) < 0.005, errors
    assert result.rms_px < 0.5
    assert result.metadata()["pattern"]["pattern"] == "charuco"
