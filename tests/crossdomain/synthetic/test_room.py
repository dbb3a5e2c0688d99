import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.geometry.poses import look_at
from crossdomain.io.rgbd import read_rgbd
from crossdomain.synthetic.room import (BOX, FLOOR, TABLE, WALL, ROOM_CLASSES, RoomConfig, make_room_scene, render_room,
                                        write_room_frames)


@pytest.fixture(scope="module")
def scene():
    return make_room_scene()


def test_frame_looking_straight_at_the_back_wall_has_exact_depth():
    cfg = RoomConfig(boxes=(), table_center_xy_m=(0.5, 0.5), table_size_m=(0.2, 0.2), image_width=9, image_height=7,
                     focal_px=8.0, color_noise=0.0)
    view = render_room(cfg, cfg.camera(), look_at((2.5, 1.5, 1.3), (2.5, 4.5, 1.3)))
    # the back wall y = 4.5 is 3 m ahead: depth (camera z) is 3 m at every pixel that sees it
    wall = view.labels == WALL
    assert wall[3, 4] and wall.mean() > 0.5
    np.testing.assert_allclose(view.frame.depth[wall & (view.instances == 5)], 3.0, rtol=1e-6)
    # the floor row below the centre: z = 1.3 * f / (row - cy) for a level camera
    rows = np.flatnonzero(view.labels[:, 4] == FLOOR)
    np.testing.assert_allclose(view.frame.depth[rows, 4], 1.3 * 8.0 / (rows - 3.0), rtol=1e-6)


def test_default_scene_has_every_object_and_the_boxes_touch_in_the_image(scene):
    view = scene.views[0]
    assert view.frame.depth.dtype == np.float32 and (view.frame.depth > 0).all()
    assert set(np.unique(view.labels)) == {FLOOR, WALL, TABLE, BOX}
    box0, box1 = scene.instance_names.index("box_0"), scene.instance_names.index("box_1")
    a, b = view.instances == box0, view.instances == box1
    assert a.sum() > 500 and b.sum() > 200
    # 4-neighbouring pixels of the two boxes: they touch in the image, and differ by > 1 m in depth
    touch = ((a[:, :-1] & b[:, 1:]) | (b[:, :-1] & a[:, 1:])).sum() + ((a[:-1] & b[1:]) | (b[:-1] & a[1:])).sum()
    assert touch >= 10
    assert np.median(view.frame.depth[b]) - np.median(view.frame.depth[a]) > 1.0
    # same colour: only depth tells them apart
    np.testing.assert_allclose(view.frame.color[a].mean(0), view.frame.color[b].mean(0), atol=25)


def test_view_cloud_carries_ground_truth_and_fused_cloud_is_in_world(scene):
    view = scene.views[0]
    cloud = view.cloud()
    assert len(cloud) == view.labels.size
    np.testing.assert_array_equal(cloud.fields["labels"], view.labels[cloud.fields["row"], cloud.fields["col"]])
    world = scene.fused_cloud()
    floor = world.fields["labels"] == FLOOR
    np.testing.assert_allclose(world.xyz[floor, 2], 0.0, atol=1e-4)


def test_sensor_effects_add_noise_and_outliers():
    base = make_room_scene().views[0].frame.depth
    noisy = make_room_scene(RoomConfig(depth_noise_scale=1.0, flying_pixel_fraction=0.01)).views[0].frame.depth
    rel = np.abs(noisy - base) / base
    assert 0.003 < (rel > 0.05).mean() < 0.02          # about 1 % flying pixels
    small = rel < 0.05
    sigma = 0.0012 + 0.0019 * (base[small] - 0.4) ** 2     # the axial noise model
    assert 0.9 < np.std((noisy - base)[small] / sigma) < 1.1


@pytest.mark.parametrize("fmt", ["plain", "tum", "sunrgbd", "nyu"])
def test_frames_written_in_each_layout_read_back(tmp_path, scene, fmt):
    names = write_room_frames(scene, tmp_path, format=fmt)
    assert len(names) == 1
    color = next(p for p in tmp_path.rglob("*") if p.is_file() and p.parent.name in ("color", "rgb", "image")
                 or p.name.startswith("r-"))
    depth = next(p for p in tmp_path.rglob("*") if p.is_file() and p.parent.name == "depth" or p.name.startswith("d-"))
    frame = read_rgbd(color, depth, format=fmt, camera=scene.views[0].frame.camera if fmt != "sunrgbd" else None)
    np.testing.assert_array_equal(frame.color, scene.views[0].frame.color)
    tol = {"plain": 5e-4, "tum": 1e-4, "sunrgbd": 5e-4, "nyu": 0.03}[fmt]
    np.testing.assert_allclose(frame.depth, scene.views[0].frame.depth, atol=tol)


def test_bad_room_configs():
    with pytest.raises(ValidationError, match="eyes_m, targets_m"):
        RoomConfig(eyes_m=((1.0, 1.0, 1.0),), targets_m=())
    with pytest.raises(ValidationError, match="outside the room"):
        cfg = RoomConfig()
        render_room(cfg, cfg.camera(), look_at((9.0, 1.0, 1.0), (2.0, 2.0, 1.0)))
    with pytest.raises(ValidationError, match="boxes\\[0\\]"):
        make_room_scene(RoomConfig(boxes=(((1.0, 1.0, 0.2), (0.0, 1.0, 1.0)),)))
    assert ROOM_CLASSES.names == ("background", "floor", "wall", "table", "box")
