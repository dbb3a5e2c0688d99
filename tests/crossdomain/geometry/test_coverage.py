"""The coverage rule on tiny depth images with exact expectations."""

import numpy as np
import pytest

from crossdomain.core import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.zbuffer import ZBuffer
from crossdomain.geometry.coverage import CoverageRule, coverage_depth

CAM = PinholeCamera(width=64, height=64, fx=64.0, fy=64.0, cx=31.5, cy=31.5)


def _zb(depth):
    depth = np.asarray(depth, np.float32)
    index = np.where(np.isfinite(depth), np.arange(depth.size).reshape(depth.shape), -1)
    return ZBuffer(depth=depth, index=index)


def test_holes_of_a_sparse_front_surface_are_closed_and_what_lies_beside_it_is_not():
    depth = np.full((64, 64), 8.0, np.float32)
    depth[16:48:3, 16:48:3] = 2.0                        # every third pixel: 2-px holes
    cov = coverage_depth(CAM, _zb(depth))
    inner = np.zeros((64, 64), bool)
    inner[17:46, 17:46] = True
    assert (cov.closed[inner] == 2.0).all()              # every hole inside the board
    assert (cov.closed[:, :12] == 8.0).all() and (cov.closed[:12] == 8.0).all()   # wall beside it
    assert cov.enclosed == int((inner & (depth == 8.0)).sum()) + int(((cov.closed == 2.0) & ~inner & (depth == 8.0)).sum())


def test_scan_lines_get_a_margin_across_the_lines_only():
    depth = np.full((64, 64), np.inf, np.float32)
    depth[::6, :] = 5.0                                  # lines 6 rows apart, dense along them
    cov = coverage_depth(CAM, _zb(depth))
    assert (cov.rho_rows == 3).all() and (cov.rho_cols == 0).all()   # 0.5 * 6, 0.5 * 1
    # a wall behind lines (columns 16..47), seen between them, is closed at the lines' depth;
    # the wall beside the lines is not
    wall = np.full((64, 64), 20.0, np.float32)
    wall[::6, 16:48] = 5.0
    cov = coverage_depth(CAM, _zb(wall))
    assert (cov.closed[2:60, 18:46] == 5.0).all() and (cov.closed[:, :12] == 20.0).all()


def test_isolated_points_close_nothing_and_a_slanted_plane_does_not_hide_itself():
    depth = np.full((64, 64), np.inf, np.float32)
    depth[::20, ::20] = 3.0
    cov = coverage_depth(CAM, _zb(depth))
    assert cov.enclosed == 0 and (cov.rho_rows == 0).all()
    # a plane tilted 60 degrees about the vertical axis, sampled on every other pixel
    cols = np.arange(64)
    slanted = np.full((64, 64), np.inf, np.float32)
    z = 4.0 + cols * (4.0 / 64.0) * np.tan(np.deg2rad(60))
    slanted[::2, ::2] = z[None, ::2]
    cov = coverage_depth(CAM, _zb(slanted))
    filled = np.isfinite(slanted)
    np.testing.assert_array_equal(cov.closed[filled], slanted[filled])


def test_orthographic_camera_and_bad_input():
    ortho = OrthographicCamera(width=32, height=32, m_per_px=0.1, cx=15.5, cy=15.5)
    depth = np.full((32, 32), 10.0, np.float32)
    depth[8:24:2, 8:24:2] = 1.0
    assert coverage_depth(ortho, _zb(depth)).closed[13, 13] == 1.0
    with pytest.raises(ValidationError, match="disagrees with the camera"):
        coverage_depth(CAM, _zb(depth))
    with pytest.raises(ValidationError, match="max_gap_px a power of 2"):
        CoverageRule(max_gap_px=12)


def test_the_margin_is_the_front_surfaces_not_that_of_the_background_seen_through_its_holes():
    cam = PinholeCamera(width=128, height=128, fx=128.0, fy=128.0, cx=63.5, cy=63.5)
    depth = np.full((128, 128), 8.0, np.float32)          # a dense wall ...
    depth[::6, ::6] = 2.0                                 # ... behind a surface sampled every 6 px
    cov = coverage_depth(cam, _zb(depth))
    assert (cov.closed[6:120, 6:120] == 2.0).all()       # the wall is hidden in its holes
    # the enclosed wall pixels (gap 1) do not count: the margin is half the front surface's gap
    assert (cov.rho_rows[1:3, 1:3] == 3).all() and (cov.rho_cols[1:3, 1:3] == 3).all()
