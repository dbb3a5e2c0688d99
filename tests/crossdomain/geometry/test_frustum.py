"""Frustum culling: the per-point mask against project_points, boxes never reject a seen point."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from crossdomain.core import OrthographicCamera, PinholeCamera, Rigid3, ValidationError
from crossdomain.geometry import boxes_in_frustum, frustum_mask, project_points
from tests.strategies import scenes


@settings(max_examples=60, deadline=None)
@given(scenes())
def test_mask_is_project_points_valid_and_grows_with_the_margin(scene):
    args = (scene.camera, scene.cam_from_world, scene.points_in_world)
    mask = frustum_mask(*args)
    np.testing.assert_array_equal(mask, project_points(*args).valid)
    wider = frustum_mask(*args, margin_px=3.0)
    assert (wider >= mask).all()
    assert (frustum_mask(*args, far_m=5.0) <= mask).all()


@settings(max_examples=60, deadline=None)
@given(scenes(max_points=200))
def test_boxes_never_reject_a_tile_with_a_point_in_view(scene):
    points = scene.points_in_world
    if points.shape[0] == 0:
        return
    # tile the cloud on a 4 x 4 x 4 grid over its bounding box
    lo, hi = points.min(axis=0), points.max(axis=0)
    step = np.maximum((hi - lo) / 4, 1e-9)
    tile = np.minimum(((points - lo) // step).astype(int), 3)
    keys = tile @ [16, 4, 1]
    corners = lo + np.stack(np.unravel_index(np.arange(64), (4, 4, 4)), axis=1) * step
    for margin in (0.0, 2.0):
        keep = boxes_in_frustum(scene.camera, scene.cam_from_world, corners, corners + step, margin_px=margin)
        seen = frustum_mask(scene.camera, scene.cam_from_world, points, margin_px=margin)
        assert keep[keys[seen]].all()


@pytest.mark.parametrize("camera", [
    PinholeCamera(width=40, height=30, fx=30.0, fy=30.0, cx=19.5, cy=14.5),
    PinholeCamera(width=40, height=30, fx=30.0, fy=30.0, cx=19.5, cy=14.5, distortion=(-0.3, 0.08, 0.0, 0.0, 0.0)),
    OrthographicCamera(width=40, height=30, m_per_px=0.1, cx=19.5, cy=14.5),
])
def test_boxes_clearly_outside_are_rejected(camera):
    lower = np.array([[-0.1, -0.1, 5.0],       # on the axis, in front: kept
                      [-0.1, -0.1, -5.0],      # behind
                      [50.0, -0.1, 5.0],       # far to the right
                      [-0.1, -60.0, 5.0],      # far above
                      [-0.1, -0.1, 500.0]])    # beyond far_m
    keep = boxes_in_frustum(camera, Rigid3.identity(), lower, lower + 0.2, far_m=100.0)
    assert keep.tolist() == [True, False, False, False, False]
    # moving camera and boxes together changes nothing
    world_from_cam = Rigid3.from_rotvec([0.4, -1.0, 0.2], translation=[4.0e5, 5.0e6, 120.0])
    moved = world_from_cam.apply(np.concatenate([lower, lower + 0.2]))
    lo, hi = np.minimum(moved[:5], moved[5:]), np.maximum(moved[:5], moved[5:])
    # a rotated box's axis-aligned hull is larger, so only the clear cases are compared
    keep = boxes_in_frustum(camera, world_from_cam.inverse(), lo, hi, far_m=100.0)
    assert keep.tolist() == [True, False, False, False, False]


def test_bad_input():
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    with pytest.raises(ValidationError, match="margin_px: expected a finite value >= 0"):
        frustum_mask(cam, Rigid3.identity(), np.zeros((1, 3)), margin_px=-1)
    with pytest.raises(ValidationError, match="far_m: expected a value > near_m"):
        frustum_mask(cam, Rigid3.identity(), np.zeros((1, 3)), far_m=0.0)
    with pytest.raises(ValidationError, match="points_in_world: 1 of 1 points have NaN"):
        frustum_mask(cam, Rigid3.identity(), [[np.nan, 0, 1]])
    with pytest.raises(ValidationError, match=r"upper: expected shape \(1, 3\)"):
        boxes_in_frustum(cam, Rigid3.identity(), np.zeros((1, 3)), np.zeros((2, 3)))
    with pytest.raises(ValidationError, match="lower, upper: expected lower <= upper, row 0"):
        boxes_in_frustum(cam, Rigid3.identity(), np.ones((1, 3)), np.zeros((1, 3)))
