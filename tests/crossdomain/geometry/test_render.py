"""Colour, label and depth images rendered through the z-buffer; the render -> lookup round trip."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import OrthographicCamera, PinholeCamera, PointCloud, Rigid3, ValidationError
from crossdomain.geometry import project_points, render_colors, render_depth, render_labels, visible, zbuffer
from crossdomain.geometry.poses import look_at
from tests.strategies import points_in_camera


def scene(n=3000, seed=0):
    cam = PinholeCamera(width=40, height=30, fx=36.0, fy=36.0, cx=19.5, cy=14.5, distortion=(-0.15, 0.02, 0.0, 0.0))
    cam_from_world = look_at([2.0, -6.0, 3.0], [0.0, 0.0, 0.5])
    rng = np.random.default_rng(seed)
    points = cam_from_world.inverse().apply(points_in_camera(cam, rng, n, duplicates=n // 10))
    return cam, cam_from_world, points, rng


def test_label_round_trip_through_the_image():
    cam, cam_from_world, points, rng = scene()
    labels = rng.integers(0, 7, points.shape[0]).astype(np.int32)
    image = render_labels(cam, cam_from_world, points, labels)
    assert image.shape == (30, 40) and image.dtype == np.int32
    zb = zbuffer(cam, cam_from_world, points)
    np.testing.assert_array_equal(image, np.where(zb.filled, labels[np.maximum(zb.index, 0)], -1))
    # every point that owns its pixel reads its own label back
    p = project_points(cam, cam_from_world, points)
    owners = np.flatnonzero(p.valid)[zb.index[p.rows[p.valid], p.cols[p.valid]] == np.flatnonzero(p.valid)]
    assert owners.size > 500
    np.testing.assert_array_equal(image[p.rows[owners], p.cols[owners]], labels[owners])


def test_labels_of_a_plane_come_back_exactly():
    cam = PinholeCamera(width=16, height=12, fx=15.0, fy=15.0, cx=7.5, cy=5.5)
    rows, cols = np.mgrid[0:12, 0:16]
    z = 4.0
    plane = np.stack([(cols - cam.cx) / cam.fx * z, (rows - cam.cy) / cam.fy * z, np.full(rows.shape, z)], -1)
    world_from_cam = Rigid3.from_rotvec([0.3, 0.2, -0.1], translation=[100.0, 200.0, 30.0])
    points = world_from_cam.apply(plane.reshape(-1, 3))
    labels = (cols.ravel() // 4 + 2 * (rows.ravel() // 6)).astype(np.int32)   # 8 painted blocks
    image = render_labels(cam, world_from_cam.inverse(), PointCloud(points, {"labels": labels}))
    np.testing.assert_array_equal(image, labels.reshape(12, 16))
    p = project_points(cam, world_from_cam.inverse(), points)
    assert p.valid.all()
    np.testing.assert_array_equal(image[p.rows, p.cols], labels)
    assert visible(cam, world_from_cam.inverse(), points).all()


def test_colors_and_depth_follow_the_zbuffer():
    cam, cam_from_world, points, rng = scene(seed=1)
    colors = rng.integers(0, 256, (points.shape[0], 3)).astype(np.uint8)
    for radius in (0, 2):
        zb = zbuffer(cam, cam_from_world, points, radius_px=radius)
        rgb = render_colors(cam, cam_from_world, points, colors, radius_px=radius, background=(1, 2, 3))
        assert rgb.shape == (30, 40, 3) and rgb.dtype == np.uint8
        np.testing.assert_array_equal(rgb[zb.filled], colors[zb.index[zb.filled]])
        assert (rgb[~zb.filled] == [1, 2, 3]).all()
        depth = render_depth(cam, cam_from_world, points, radius_px=radius)
        assert depth.dtype == np.float32
        np.testing.assert_array_equal(depth[zb.filled], zb.depth[zb.filled])
        assert (depth[~zb.filled] == 0.0).all()
        np.testing.assert_array_equal(render_depth(cam, cam_from_world, points, radius_px=radius, background=np.inf),
                                      zb.depth)
    assert (~zbuffer(cam, cam_from_world, points).filled).any()   # background really was tested


def test_cloud_fields_and_orthographic_view():
    cam, cam_from_world = OrthographicCamera.birds_eye((0.0, 0.0, 4.0, 2.0), m_per_px=1.0, height_m=10.0)
    xyz = np.array([[0.5, 1.5, 0.0], [0.5, 1.5, 2.0], [3.5, 0.5, 1.0]])
    cloud = PointCloud(xyz, {"colors": [[10, 0, 0], [20, 0, 0], [30, 0, 0]], "labels": [1, 2, 3]})
    assert render_labels(cam, cam_from_world, cloud).tolist() == [[2, -1, -1, -1], [-1, -1, -1, 3]]
    assert render_colors(cam, cam_from_world, cloud)[:, :, 0].tolist() == [[20, 0, 0, 0], [0, 0, 0, 30]]
    assert render_depth(cam, cam_from_world, cloud).tolist() == [[8.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 9.0]]


@pytest.mark.parametrize("call, match", [
    (lambda c, t, p: render_colors(c, t, p), r"colors: required unless cloud_or_points is a PointCloud"),
    (lambda c, t, p: render_colors(c, t, p, np.zeros((2, 3))), r"colors: expected uint8 RGB 0..255, got dtype float64"),
    (lambda c, t, p: render_colors(c, t, p, np.zeros((1, 3), np.uint8)), r"colors: expected shape \(2, 3\)"),
    (lambda c, t, p: render_colors(c, t, p, [[0, 0, 256], [0, 0, 0]]), r"colors: values outside 0..255"),
    (lambda c, t, p: render_colors(c, t, p, np.zeros((2, 3), np.uint8), background=(0, 0)),
     r"background: expected three"),
    (lambda c, t, p: render_labels(c, t, p, [0.5, 1.0]), r"labels: expected \(2,\) integers"),
    (lambda c, t, p: render_labels(c, t, p), r"labels: required unless"),
    (lambda c, t, p: render_depth(c, t, p, background="x"), r"background: expected a number"),
    (lambda c, t, p: render_depth(c, t, [[0.0, 0.0]]), r"cloud_or_points: expected shape \(N, 3\)"),
    (lambda c, t, p: render_depth(c, t, p, radius_px=-1), r"radius_px: expected an integer >= 0"),
    (lambda c, t, p: render_depth(c, t, [[np.nan, 0.0, 1.0]]), r"cloud_or_points: 1 of 1 points have NaN"),
    (lambda c, t, p: render_labels(c, t, p, [1, 2], background=2**40), r"background: expected an int32 label"),
])
def test_bad_input(call, match):
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    with pytest.raises(ValidationError, match=match):
        call(cam, Rigid3.identity(), np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 2.0]]))
