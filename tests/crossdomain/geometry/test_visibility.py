"""visible() and project_points(): oracle, occlusion, alignment with the z-buffer, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crossdomain.core import PinholeCamera, Rigid3, ValidationError
from crossdomain.geometry import project_points, visible, zbuffer
from crossdomain.geometry.poses import look_at
from crossdomain.testing import oracles
from tests.strategies import scenes


@settings(max_examples=80, deadline=None)
@given(scenes(), st.integers(0, 2), st.sampled_from([0.0, 0.05]), st.sampled_from([0.0, 0.01]))
def test_visible_matches_oracle(scene, radius, abs_tol, rel_tol):
    args = (scene.camera, scene.cam_from_world, scene.points_in_world)
    zb = zbuffer(*args, radius_px=radius)
    fast = visible(*args, radius_px=radius, abs_tol_m=abs_tol, rel_tol=rel_tol)
    np.testing.assert_array_equal(fast, oracles.visible(*args, zb, abs_tol_m=abs_tol, rel_tol=rel_tol))
    np.testing.assert_array_equal(fast, visible(*args, zbuffer=zb, abs_tol_m=abs_tol, rel_tol=rel_tol))
    assert fast.shape == (scene.points_in_world.shape[0],) and fast.dtype == bool


@settings(max_examples=60, deadline=None)
@given(scenes())
def test_project_points_matches_the_oracle_and_the_zbuffer(scene):
    args = (scene.camera, scene.cam_from_world, scene.points_in_world)
    p = project_points(*args)
    rows, cols, depth, usable = oracles.pixels(*args)
    inside = usable & (rows >= 0) & (rows < scene.camera.height) & (cols >= 0) & (cols < scene.camera.width)
    np.testing.assert_array_equal(p.valid, inside)
    np.testing.assert_array_equal(p.rows, np.where(inside, rows, -1))
    np.testing.assert_array_equal(p.cols, np.where(inside, cols, -1))
    np.testing.assert_array_equal(p.depth, depth)
    assert p.rows.dtype == np.int32 and p.cols.dtype == np.int32 and p.depth.dtype == np.float32
    # the points a z-buffer keeps find their own pixel, and with zero tolerance they are visible
    zb = zbuffer(*args)
    owners = zb.index[zb.filled]
    np.testing.assert_array_equal(zb.index[p.rows[owners], p.cols[owners]], owners)
    seen = visible(*args, zbuffer=zb, abs_tol_m=0.0, rel_tol=0.0)
    assert seen[owners].all()
    np.testing.assert_array_equal(p.depth[seen], zb.depth[p.rows[seen], p.cols[seen]])


def two_planes(camera):
    """A front plane (z = 2 m) over the left half of the view and a back plane (z = 5 m) over
    all of it, one point per pixel centre each."""
    rows, cols = np.mgrid[0:camera.height, 0:camera.width]

    def plane(z, mask):
        x = (cols[mask] - camera.cx) / camera.fx * z
        y = (rows[mask] - camera.cy) / camera.fy * z
        return np.stack([x, y, np.full(x.shape, z)], axis=1)

    left = cols < camera.width // 2
    return plane(2.0, left), plane(5.0, np.ones_like(left)), left


def test_a_front_plane_hides_the_back_plane():
    cam = PinholeCamera(width=32, height=24, fx=30.0, fy=30.0, cx=15.5, cy=11.5)
    front, back, left = two_planes(cam)
    world_from_cam = look_at([3.0, -8.0, 1.5], [3.0, 0.0, 1.5]).inverse()
    points = world_from_cam.apply(np.concatenate([front, back]))
    seen = visible(cam, world_from_cam.inverse(), points)
    assert seen[:len(front)].all()
    np.testing.assert_array_equal(seen[len(front):], ~left.ravel())
    # a generous tolerance (3 m at 5 m) lets the back plane through
    assert visible(cam, world_from_cam.inverse(), points, abs_tol_m=3.0).all()


def test_tolerance_is_absolute_plus_relative():
    cam = PinholeCamera(width=1, height=1, fx=1.0, fy=1.0, cx=0.0, cy=0.0)
    front = [0.0, 0.0, 10.0]
    behind = [[0.0, 0.0, 10.0 + dz] for dz in (0.049, 0.051, 0.149, 0.152)]
    seen = visible(cam, Rigid3.identity(), [front, *behind], abs_tol_m=0.05, rel_tol=0.0)
    assert seen.tolist() == [True, True, False, False, False]
    seen = visible(cam, Rigid3.identity(), [front, *behind], abs_tol_m=0.05, rel_tol=0.01)
    assert seen.tolist() == [True, True, True, True, False]     # 0.05 + 0.01 * 10.15 = 0.1515


def test_project_points_keeps_rows_aligned_and_unpacks():
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    points = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 2.0], [100.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    rows, cols, depth, valid = project_points(cam, Rigid3.identity(), points)
    assert valid.tolist() == [False, True, False, False]
    assert rows.tolist() == [-1, 1, -1, -1] and cols.tolist() == [-1, 2, -1, -1]
    assert depth.tolist() == [-1.0, 2.0, 1.0, 0.0]


@pytest.mark.parametrize("kwargs, match", [
    ({"zbuffer": "zb"}, r"zbuffer: expected a ZBuffer, got str"),
    ({"zbuffer": "wrong_size"}, r"zbuffer: shape \(2, 2\) disagrees with the camera's 4x3"),
    ({"zbuffer": "ok", "radius_px": 1}, r"radius_px: the given zbuffer was already rasterised"),
    ({"abs_tol_m": -0.1}, r"abs_tol_m: expected a finite value >= 0"),
    ({"rel_tol": float("nan")}, r"rel_tol: expected a finite value >= 0"),
    ({"radius_px": -2}, r"radius_px: expected an integer >= 0"),
    ({"points": [[0.0, 0.0, float("inf")]]}, r"points_in_world: 1 of 1 points have NaN or inf"),
])
def test_visible_bad_input(kwargs, match):
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    points = kwargs.pop("points", [[0.0, 0.0, 1.0]])
    which = kwargs.get("zbuffer")
    if which == "wrong_size":
        kwargs["zbuffer"] = zbuffer(PinholeCamera(width=2, height=2, fx=1.0, fy=1.0, cx=0.5, cy=0.5),
                                    Rigid3.identity(), np.zeros((0, 3)))
    elif which == "ok":
        kwargs["zbuffer"] = zbuffer(cam, Rigid3.identity(), np.zeros((0, 3)))
    with pytest.raises(ValidationError, match=match):
        visible(cam, Rigid3.identity(), points, **kwargs)


def test_project_points_bad_input():
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    with pytest.raises(ValidationError, match=r"points_in_world: 1 of 3 points have NaN or inf .*row 2"):
        project_points(cam, Rigid3.identity(), [[0, 0, 1], [0, 0, 2], [0, 0, np.nan]])
    with pytest.raises(ValidationError, match=r"points_in_world: expected shape \(N, 3\)"):
        project_points(cam, Rigid3.identity(), np.zeros(3))
