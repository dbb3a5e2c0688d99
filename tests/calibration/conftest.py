"""Synthetic calibration photos: a planar board seen by a known, distorted camera.

Every output pixel averages ``supersample`` x ``supersample`` sub-pixel rays; each ray is
undistorted with OpenCV (once per camera), intersected with the board plane and looked up in the
board's texture, so the corners sit where the camera model puts them (cornerSubPix finds them to
~0.04 px on these images).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.poses import look_at

#: The camera the photos are rendered with (640 x 480, barrel distortion plus a little tangential).
TRUE_CAMERA = PinholeCamera(width=640, height=480, fx=520.0, fy=515.0, cx=322.5, cy=236.0,
                            distortion=(-0.21, 0.06, 0.0012, -0.0008, 0.0))

#: The checkerboard of the ``checkerboard_photos`` fixture.
BOARD_ROWS, BOARD_COLS, SQUARE_M = 7, 9, 0.04


def normalised_rays(camera: PinholeCamera, supersample: int) -> np.ndarray:
    """(H * s, W * s, 2) undistorted normalised coordinates of the sub-pixel sample centres."""
    s = supersample
    offsets = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(camera.width)[:, None] + offsets[None, :]).ravel()
    v = (np.arange(camera.height)[:, None] + offsets[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    pix = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pix, camera.K, camera.distortion_array,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12))
    return xy.reshape(camera.height * s, camera.width * s, 2)


def render_plane(rays: np.ndarray, camera: PinholeCamera, cam_from_texture: Rigid3, texture: np.ndarray,
                 texture_m_per_px: float, *, supersample: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) uint8 photo of a textured plane; texture pixel (0, 0) covers plane [0, m) x [0, m)."""
    r, t = cam_from_texture.rotation, cam_from_texture.translation
    h_inv = np.linalg.inv(np.column_stack([r[:, 0], r[:, 1], t]))   # normalised ray -> plane (x, y, 1)
    x, y = rays[..., 0], rays[..., 1]
    bw = h_inv[2, 0] * x + h_inv[2, 1] * y + h_inv[2, 2]
    map_x = ((h_inv[0, 0] * x + h_inv[0, 1] * y + h_inv[0, 2]) / bw / texture_m_per_px - 0.5).astype(np.float32)
    map_y = ((h_inv[1, 0] * x + h_inv[1, 1] * y + h_inv[1, 2]) / bw / texture_m_per_px - 0.5).astype(np.float32)
    fine = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=255)
    s = supersample
    photo = fine.reshape(camera.height, s, camera.width, s).astype(np.float64).mean(axis=(1, 3))
    photo = photo * 0.8 + 30 + rng.normal(0.0, noise, photo.shape)
    return np.clip(np.round(photo), 0, 255).astype(np.uint8)


def checker_texture(rows: int, cols: int, px_per_square: int) -> np.ndarray:
    """uint8 texture of a ``rows`` x ``cols`` checkerboard (top-left square black), one white square of margin."""
    j, i = np.mgrid[0:(rows + 2) * px_per_square, 0:(cols + 2) * px_per_square] // px_per_square
    inside = (j >= 1) & (j <= rows) & (i >= 1) & (i <= cols)
    return np.where(((i + j) % 2 == 0) & inside, 0, 255).astype(np.uint8)


def board_poses(center_m: np.ndarray, n: int, rng: np.random.Generator, *, distance_m=(0.45, 0.6)) -> list[Rigid3]:
    """``cam_from_board`` for ``n`` views from tilted directions all around the board's normal."""
    poses = []
    for k in range(n):
        az = 2 * np.pi * k / n + rng.uniform(-0.2, 0.2)
        tilt = np.deg2rad(rng.uniform(20, 38))
        dist = rng.uniform(*distance_m)
        eye = center_m + dist * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
        target = center_m + np.append(rng.uniform(-0.03, 0.03, 2), 0.0)
        roll = Rigid3.from_rotvec([0.0, 0.0, rng.uniform(-0.3, 0.3)])
        poses.append(roll @ look_at(eye, target, up=(0.0, -1.0, 0.0)))
    return poses


def write_photos(folder: Path, texture: np.ndarray, m_per_px: float, board_from_texture: Rigid3,
                 center_m: np.ndarray, *, n_views: int, seed: int, camera: PinholeCamera = TRUE_CAMERA,
                 supersample: int = 3, noise: float = 1.5, distance_m=(0.45, 0.6)) -> list[Rigid3]:
    """Write ``view_XX.png`` photos of a textured board; returns the true ``cam_from_board`` per view."""
    rng = np.random.default_rng(seed)
    rays = normalised_rays(camera, supersample)
    poses = board_poses(center_m, n_views, rng, distance_m=distance_m)
    for k, cam_from_board in enumerate(poses):
        photo = render_plane(rays, camera, cam_from_board @ board_from_texture, texture, m_per_px,
                             supersample=supersample, noise=noise, rng=rng)
        cv2.imwrite(str(folder / f"view_{k:02d}.png"), photo)
    return poses


def write_checkerboard_photos(folder: Path, *, n_views: int = 12, seed: int = 0, **kwargs) -> list[Rigid3]:
    """Photos of the :data:`BOARD_ROWS` x :data:`BOARD_COLS` checkerboard; board origin = first inner corner."""
    px = 40
    texture = checker_texture(BOARD_ROWS, BOARD_COLS, px)
    # the texture starts one margin square and one board square before the first inner corner
    board_from_texture = Rigid3(np.eye(3), [-2 * SQUARE_M, -2 * SQUARE_M, 0.0])
    center = np.array([(BOARD_COLS - 2) * SQUARE_M / 2, (BOARD_ROWS - 2) * SQUARE_M / 2, 0.0])
    return write_photos(folder, texture, SQUARE_M / px, board_from_texture, center, n_views=n_views, seed=seed,
                        **kwargs)


@pytest.fixture(scope="session")
def checkerboard_photos(tmp_path_factory) -> Path:
    """12 synthetic 640x480 photos of a 7 x 9 checkerboard (40 mm squares) taken with TRUE_CAMERA."""
    folder = tmp_path_factory.mktemp("checkerboard")
    write_checkerboard_photos(folder)
    return folder


@pytest.fixture(scope="session")
def true_camera() -> PinholeCamera:
    """The camera every synthetic photo here is rendered with."""
    return TRUE_CAMERA


@pytest.fixture(scope="session")
def photo_writer():
    """The functions that render boards: ``write_photos`` and ``write_checkerboard_photos``."""
    return {"photos": write_photos, "checkerboard": write_checkerboard_photos}
