from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core.camera import PinholeCamera
from crossdomain.geometry.poses import look_at
from crossdomain.io.cameras import read_camera, read_camera_metadata

CAMERA = PinholeCamera(width=480, height=360, fx=420.0, fy=420.0, cx=240.0, cy=180.0)
ROWS, COLS, SQUARE_M, PX = 6, 8, 0.03, 30


def _board_photos(folder, n_views: int = 6) -> None:
    """Pinhole photos of a checkerboard (one white square of margin) by warping its texture."""
    j, i = np.mgrid[0:(ROWS + 2) * PX, 0:(COLS + 2) * PX] // PX
    inside = (j >= 1) & (j <= ROWS) & (i >= 1) & (i <= COLS)
    texture = np.where(((i + j) % 2 == 0) & inside, 0, 255).astype(np.uint8)
    m = SQUARE_M / PX
    texture_to_board = np.array([[m, 0, 0.5 * m - 2 * SQUARE_M], [0, m, 0.5 * m - 2 * SQUARE_M], [0, 0, 1]])
    center = np.array([(COLS - 2) * SQUARE_M / 2, (ROWS - 2) * SQUARE_M / 2, 0.0])
    for k in range(n_views):
        a = 2 * np.pi * k / n_views
        eye = center + 0.45 * np.array([0.45 * np.cos(a), 0.45 * np.sin(a), -0.9])
        pose = look_at(eye, center, up=(0.0, -1.0, 0.0))
        h = CAMERA.K @ np.column_stack([pose.rotation[:, 0], pose.rotation[:, 1], pose.translation]) @ texture_to_board
        photo = cv2.warpPerspective(texture, h, CAMERA.size, flags=cv2.INTER_AREA, borderValue=255)
        cv2.imwrite(str(folder / f"shot_{k}.png"), photo)


BOARD_ARGS = ["--rows", str(ROWS), "--cols", str(COLS), "--square-m", str(SQUARE_M)]


def test_calibrate_writes_the_camera_and_reports_errors(tmp_path, capsys):
    photos = tmp_path / "photos"
    photos.mkdir()
    _board_photos(photos)
    cv2.imwrite(str(photos / "shot_9_blank.png"), np.full((360, 480), 128, np.uint8))
    out = tmp_path / "camera.json"
    assert main(["calibrate", str(photos), *BOARD_ARGS, "--distortion", "0", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    cam = read_camera(out)
    for key in ("fx", "fy", "cx", "cy"):
        assert getattr(cam, key) == pytest.approx(getattr(CAMERA, key), rel=0.01)
    assert cam.distortion is None
    meta = read_camera_metadata(out)
    assert meta["images_used"] == 6 and list(meta["skipped"]) == ["shot_9_blank.png"]
    assert meta["pattern"] == {"pattern": "checkerboard", "rows": ROWS, "cols": COLS, "square_m": SQUARE_M}
    assert meta["rms_px"] < 0.5
    assert f"camera from 6 of 7 images, RMS {meta['rms_px']:.3f} px" in captured.out
    assert "  shot_0.png: " in captured.out
    assert captured.err.strip() == ("crossdomain: warning: shot_9_blank.png: checkerboard of 6 x 8 squares not "
                                    "found; skipped")
    json.loads(out.read_text())


def test_empty_folder_is_one_line_exit_2(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path), *BOARD_ARGS, "-o", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("crossdomain: error: images: no image files") and err.count("\n") == 1
    assert not (tmp_path / "c.json").exists()


def test_unreadable_images_are_one_line_exit_2(tmp_path, capsys):
    for name in ("a.png", "b.jpg", "c.png"):
        (tmp_path / name).write_bytes(b"\x89PNG garbage" if name.endswith("png") else b"")
    assert main(["calibrate", str(tmp_path), *BOARD_ARGS, "-o", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err
    assert err == (f"crossdomain: error: images {tmp_path}: 0 of 3 images usable, need at least 3 "
                   "(not a readable image: 'a.png', 'b.jpg', 'c.png')\n")


def test_missing_folder_and_bad_options(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "none"), *BOARD_ARGS, "-o", str(tmp_path / "c.json")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["calibrate", str(tmp_path), "--pattern", "charuco", *BOARD_ARGS, "-o", str(tmp_path / "c.json")]) == 2
    assert "--marker-m: required with --pattern charuco" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path), "--rows", "2", "--cols", "8", "--square-m", "0.03",
                 "-o", str(tmp_path / "c.json")]) == 2
    assert "at least 3 x 3 squares" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path), "-o", str(tmp_path / "c.json")]) == 2      # --rows missing
    assert "Missing option '--rows'" in capsys.readouterr().err
