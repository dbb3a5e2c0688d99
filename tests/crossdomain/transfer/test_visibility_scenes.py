"""The automatic visibility rule on the point distributions users have: random samples, sparse
far fields, lidar scan lines, sparse SfM models (with their tracks) and a real KITTI frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.core.observations import Observations
from crossdomain.core.rigid import Rigid3
from crossdomain.synthetic.occlusion import lidar_car_scene, random_board_scene, sfm_spheres_scene, wall_on_ground_scene
from crossdomain.transfer.visibility import view_votes


def _labels(scene, view=0, **kw):
    vv = view_votes(scene.cameras[view], scene.poses[view], scene.points, scene.label_images[view], **kw)
    seen = np.zeros(len(scene.points), bool)
    seen[vv.point_index] = True
    lab = np.full(len(scene.points), -1)
    lab[vv.point_index] = vv.labels
    return seen, lab, vv


@pytest.mark.parametrize("ppp", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("wall", [{}, {"wall_points": 3000, "wall_depth_m": 20.0, "wall_half_m": (10.0, 8.0)}],
                         ids=["dense-wall", "sparse-far-wall"])
def test_random_board_hides_what_is_behind_and_keeps_what_is_beside(ppp, wall):
    s = random_board_scene(ppp, **wall)
    seen, lab, vv = _labels(s)
    behind = ~s.visible[0] & (s.truth == 0)
    assert behind.sum() > 400
    assert (lab[behind] == 1).mean() <= 0.01          # labelled through the occluder
    assert seen[s.visible[0]].mean() >= 0.99          # visible points kept
    assert vv.visibility.rule == "coverage" and vv.visibility.max_scale_px >= 2
    # radius 0 leaks through the holes of the random sample (exp(-ppp) of its pixels are empty)
    _, lab0, _ = _labels(s, radius_px=0)
    assert (lab0[behind] == 1).mean() > 0.5 * np.exp(-ppp)


def test_lidar_scan_lines_car_in_front_of_a_wall():
    s = lidar_car_scene()
    seen, lab, vv = _labels(s)
    car_seen = (s.truth == 1) & s.visible[0]
    behind = ~s.visible[0] & (s.truth == 0)
    assert behind.sum() > 1000
    assert (lab[car_seen] == 1).mean() >= 0.95
    assert (lab[behind] == 1).mean() <= 0.01
    # the margin follows the scan lines: wider across them (rows) than along them
    assert vv.visibility.margin_px[0] > vv.visibility.margin_px[1]
    _, lab0, _ = _labels(s, radius_px=0)
    precision = (s.truth[lab == 1] == 1).mean()
    assert (lab0[behind] == 1).mean() > 0.05 and precision > (s.truth[lab0 == 1] == 1).mean()


def test_sparse_sfm_model_keeps_its_track_observations_and_tracks_mode_is_exact():
    s = sfm_spheres_scene()
    obs = Observations.from_lists([f"v{k}" for k in range(len(s.cameras))],
                                  [np.flatnonzero(s.visible[:, i]) for i in range(len(s.points))])
    kept, tracks_exact = [], True
    for k in range(len(s.cameras)):
        seen, _, _ = _labels(s, k)
        kept.append(seen[s.visible[k]])
        tracked, _, vv = _labels(s, k, visibility="tracks", observed=obs.points_of(f"v{k}"))
        tracks_exact &= np.array_equal(tracked, s.visible[k])
        assert vv.visibility.rule == "tracks"
        both, _, _ = _labels(s, k, visibility="both", observed=obs.points_of(f"v{k}"))
        assert (both >= seen).all() and (both >= tracked).all()
    assert np.concatenate(kept).mean() >= 0.99
    assert tracks_exact


def test_view_report_counts():
    s = random_board_scene(2.0, wall_points=5000)
    seen, _, vv = _labels(s)
    v = vv.visibility
    assert v.in_view == len(s.points) and v.visible == seen.sum()
    assert v.hidden_share == pytest.approx(1 - seen.sum() / len(s.points))
    assert 0.1 < v.covered <= 1.0
    assert "hidden" in v.describe() and "covered" in v.describe()
    fixed = view_votes(s.cameras[0], Rigid3.identity(), s.points, s.label_images[0], radius_px=1).visibility
    assert (fixed.rule, fixed.radius_px) == ("radius", 1)


def _box_points(points_rect, box):
    x, y, z, length, height, width, ry = box
    c, s = np.cos(ry), np.sin(ry)
    local = (points_rect - [x, y, z]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (np.abs(local[:, 0]) <= length / 2) & (local[:, 1] <= 0) & (local[:, 1] >= -height) \
        & (np.abs(local[:, 2]) <= width / 2)


def test_kitti_000008_points_in_the_3d_boxes_keep_their_class(real_data):
    from crossdomain.geometry.convert import camera_from_projection

    folder = real_data / "kitti_object_000008"
    info = json.loads((folder / "000008_info.json").read_text())["data_list"][0]
    velo = np.fromfile(folder / "000008.bin", dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
    cam2 = info["images"]["CAM2"]
    camera, cam2_from_rect = camera_from_projection(cam2["cam2img"], width=cam2["width"], height=cam2["height"])
    rect_from_velo = Rigid3.from_matrix(info["images"]["R0_rect"]) @ Rigid3.from_matrix(
        info["lidar_points"]["Tr_velo_to_cam"])
    objects = [inst for inst in info["instances"] if inst["bbox_label_3d"] >= 0]
    # masks painted from the 2D boxes, nearest box last; class = KITTI label + 1
    mask = np.zeros((camera.height, camera.width), np.int32)
    for inst in sorted(objects, key=lambda i: -i["depth"]):
        x0, y0, x1, y1 = (int(np.floor(v + 0.5)) for v in inst["bbox"])
        mask[max(y0, 0):y1 + 1, max(x0, 0):x1 + 1] = inst["bbox_label"] + 1
    inside = np.zeros(len(velo), np.int32)
    rect = rect_from_velo.apply(velo)
    for inst in objects:
        inside[_box_points(rect, inst["bbox_3d"])] = inst["bbox_label_3d"] + 1
    assert (inside > 0).sum() > 4000

    def scores(**kw):
        vv = view_votes(camera, cam2_from_rect @ rect_from_velo, velo, mask, **kw)
        lab = np.full(len(velo), -1)
        lab[vv.point_index] = vv.labels
        kept = (lab[inside > 0] == inside[inside > 0]).mean()
        return kept, (lab[lab > 0] == inside[lab > 0]).mean()

    kept, precision = scores()
    kept0, precision0 = scores(radius_px=0)
    assert kept >= 0.95 and precision >= precision0


def test_a_sparse_surface_that_leaves_the_image_still_hides_what_is_behind_it_at_the_border():
    from crossdomain.core import PinholeCamera
    cam = PinholeCamera(width=64, height=48, fx=64.0, fy=64.0, cx=31.5, cy=23.5)
    # a board at 2 m sampled every 5 px, from row 24 to beyond the bottom border, before a dense wall at 6 m
    g = np.stack(np.meshgrid(np.arange(-40, 40, 5.0), np.arange(0, 60, 5.0)), -1).reshape(-1, 2) / 64.0 * 2.0
    board = np.c_[g, np.full(len(g), 2.0)]
    w = np.stack(np.meshgrid(np.arange(-48, 48, 0.5), np.arange(-36, 36, 0.5)), -1).reshape(-1, 2) / 64.0 * 6.0
    wall = np.c_[w, np.full(len(w), 6.0)]
    pts = np.r_[board, wall]
    vv = view_votes(cam, Rigid3.identity(), pts, np.zeros((48, 64), np.int32))
    seen = np.zeros(len(pts), bool)
    seen[vv.point_index] = True
    rows = 64.0 * wall[:, 1] / 6.0 + 23.5
    behind = np.flatnonzero((rows > 26) & (rows < 47.5) & (np.abs(wall[:, 0]) < 1.0)) + len(board)
    assert behind.size > 1000 and seen[behind].mean() == 0.0   # the last rows included
    cols = 64.0 * wall[:, 0] / 6.0 + 31.5
    beside = np.flatnonzero((rows > -0.5) & (rows < 20) & (cols > -0.5) & (cols < 63.5)) + len(board)
    assert seen[beside].mean() >= 0.99


def test_wall_on_ground_with_normals_hides_behind_the_crease_and_keeps_the_grazing_ground():
    from crossdomain.geometry import project_points
    s = wall_on_ground_scene()
    in_image = project_points(s.cameras[0], s.poses[0], s.points).valid
    behind = in_image & ~s.visible[0]
    assert behind.sum() > 10000                               # 21,152 in the image
    seen, lab, _ = _labels(s, normals=s.normals)
    # the ground just behind the wall's foot lies within tol of the wall's samples' ground plane:
    # the crease test (the point behind the wall sample's own plane) hides it
    assert (lab[behind] == 1).sum() <= 5                      # measured: 0 (61 before the crease test)
    # several ground points per pixel far away: the own-pixel slope allowance keeps them
    assert seen[s.visible[0]].mean() >= 0.94                  # measured: 0.951 (0.30 before the allowance)
    assert seen[s.visible[0] & (s.truth == 1)].mean() >= 0.98  # measured: 0.989
    # without normals the z-buffer keeps one surface depth per pixel: the grazing ground is lost
    seen0, lab0, _ = _labels(s)
    assert seen0[s.visible[0]].mean() < 0.4 and (lab0[behind] == 1).sum() > 20   # measured: 0.30, 61
