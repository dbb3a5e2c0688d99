"""Ray casting of analytic shapes: the renderer of the synthetic photos and masks, and the exact
visibility the z-buffer rules are measured against."""

import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.geometry.poses import look_at
from crossdomain.synthetic.occlusion import random_board_scene
from crossdomain.synthetic.raycast import Ball, Cylinder, Rectangle, cast_rays, first_hits, visible_points


def test_board_scene_mask_and_visibility_are_reproduced_exactly():
    s = random_board_scene(1.0, wall_points=5000)
    board = Rectangle((-0.5, -0.5, 3.0), (1.0, 0, 0), (0, 1.0, 0))
    wall = Rectangle((-1.5, -1.5, 6.0), (3.0, 0, 0), (0, 3.0, 0))
    depth, which = first_hits(s.cameras[0], s.poses[0], [board, wall])
    np.testing.assert_array_equal(which == 0, s.label_images[0] == 1)
    assert depth[120, 160] == pytest.approx(3.0) and depth[60, 100] == pytest.approx(6.0) and np.isinf(depth[5, 5])
    vis = visible_points(s.cameras[0], s.poses[0], s.points, s.truth == 0, [board, wall], np.array([0, 1]))
    np.testing.assert_array_equal(vis, s.visible[0])


def test_cylinder_silhouette_has_the_analytic_width_and_no_hole():
    # a column of radius 0.45 m, 10 m in front of the camera, axis along the image's rows
    cam = PinholeCamera(width=200, height=100, fx=230.0, fy=230.0, cx=99.5, cy=49.5)
    pose = look_at([0.0, -10.0, 2.0], [0.0, 0.0, 2.0])
    depth, which = first_hits(cam, pose, [Cylinder((0, 0, 0), (0, 0, 4), 0.45)])
    row = which[49] == 0
    runs = np.flatnonzero(np.diff(np.r_[0, row.astype(int), 0]))
    assert len(runs) == 2                                   # one run: no hole
    half = 230.0 * np.tan(np.arcsin(0.45 / 10.0))           # tangent rays from the centre
    assert row.sum() == pytest.approx(2 * half, abs=1.0)
    assert depth[49, 99] == pytest.approx(10.0 - 0.45, abs=1e-3)


def test_open_tube_ball_inside_and_misses():
    eye = np.zeros(3)
    rays = np.array([[0.0, 0, 1], [0, 0, -1], [1, 0, 0]])
    # looking along a tube's axis from inside it: the far end is open, the side is not met head-on
    t, which = cast_rays(eye, rays, [Cylinder((0, 0, -1), (0, 0, 2), 0.5)])
    assert which.tolist() == [-1, -1, 0] and t[2] == pytest.approx(0.5)
    # from inside a ball, every ray leaves it at the radius
    t, which = cast_rays(eye, rays, [Ball((0, 0, 0), 2.0)])
    np.testing.assert_allclose(t, 2.0)
    assert which.tolist() == [0, 0, 0]
    # a rectangle seen edge-on and one behind the rays are missed
    t, _ = cast_rays(eye, rays[:1], [Rectangle((-1, 0, 1), (2, 0, 0), (0, 0, 2)), Rectangle((-1, -1, -3), (2, 0, 0), (0, 2, 0))])
    assert np.isinf(t).all()


def test_a_culled_shape_is_still_found_where_it_reaches_behind_the_camera():
    # a ground plane under the camera: its corners lie behind the camera, so it is tested everywhere
    cam = PinholeCamera(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5)
    pose = look_at([0.0, 0.0, 1.5], [0.0, 10.0, 0.0])
    depth, which = first_hits(cam, pose, [Rectangle((-50, -50, 0), (100, 0, 0), (0, 100, 0))])
    assert (which[20:] == 0).all() and (which[:5] == -1).all()
    assert np.isfinite(depth[which == 0]).all()
