from __future__ import annotations

import json
import warnings

import numpy as np
import pye57
import pytest

from calibration._common import CalibrationWarning
from calibration.rig import (Mount, read_mounts, read_scan_poses, read_scan_poses_csv, rig_from_mount,
                             write_mounts)
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.io.cameras import read_rig, write_camera, write_rig

CAMERA = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)
# camera 0.2 m above the scanner origin, looking along the scanner's x axis (image right = -y, down = -z)
SCAN_FROM_CAM = Rigid3(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [0.0, 0.0, 0.2])
QUARTER_TURN_Z = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]             # (w, x, y, z)


def test_world_from_cam_is_world_from_scan_times_scan_from_cam():
    world_from_scan = {"A": Rigid3.from_quaternion(QUARTER_TURN_Z, [10.0, 20.0, 1.5]),
                       "B": Rigid3.from_rotvec([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])}
    rig = rig_from_mount(world_from_scan, [Mount("front", CAMERA, SCAN_FROM_CAM)], image_name="{scan}.jpg")
    assert rig.names == ["A.jpg", "B.jpg"]
    a = rig.view("A.jpg")
    np.testing.assert_allclose(a.cam_from_world.center, [10.0, 20.0, 1.7], atol=1e-12)
    # the camera looks along scanner x, which the quarter turn maps onto world y
    np.testing.assert_allclose(a.world_from_cam.apply_direction(np.array([[0.0, 0.0, 1.0]])), [[0, 1, 0]], atol=1e-12)
    # a point 5 m ahead of the scanner at camera height projects onto the principal point
    np.testing.assert_allclose(CAMERA.project(a.cam_from_world.apply(np.array([[10.0, 25.0, 1.7]]))),
                               [[319.5, 239.5]], atol=1e-9)
    rng = np.random.default_rng(0)
    points_in_cam = rng.uniform(-1, 1, (10, 3))
    for scan, view in zip("AB", rig):
        points_in_world = (world_from_scan[scan] @ SCAN_FROM_CAM).apply(points_in_cam)
        np.testing.assert_allclose(view.cam_from_world.apply(points_in_world), points_in_cam, atol=1e-12)
    assert rig.metadata["scans"] == ["A", "B"] and rig.cameras == {"front": CAMERA}


def test_several_mounts_and_name_patterns():
    scans = {"s1": Rigid3.identity(), "s2": Rigid3.identity()}
    mounts = [Mount("left", CAMERA, SCAN_FROM_CAM), Mount("right", CAMERA, Rigid3.from_rotvec([0, 0, np.pi]) @ SCAN_FROM_CAM)]
    rig = rig_from_mount(scans, mounts, image_name="pos{index:02d}/{mount}.png")
    assert rig.names == ["pos00/left.png", "pos00/right.png", "pos01/left.png", "pos01/right.png"]
    with pytest.raises(ValidationError, match="needs {mount} with 2 mounted cameras"):
        rig_from_mount(scans, mounts, image_name="{scan}.jpg")
    with pytest.raises(ValidationError, match=r"unknown field\(s\) \['station'\]"):
        rig_from_mount(scans, mounts, image_name="{station}_{mount}.jpg")
    with pytest.raises(ValidationError, match="needs {scan} or {index}"):
        rig_from_mount(scans, mounts[:1], image_name="{mount}.jpg")


def test_scan_poses_from_e57_headers(tmp_path):
    path = tmp_path / "scans.e57"
    e57 = pye57.E57(str(path), mode="w")
    xyz = {"cartesianX": np.zeros(3), "cartesianY": np.zeros(3), "cartesianZ": np.arange(3.0)}
    e57.write_scan_raw(xyz, name="station_A", rotation=np.array(QUARTER_TURN_Z), translation=np.array([10.0, 20.0, 1.5]))
    e57.write_scan_raw(xyz, name="station_B", rotation=np.array([1.0, 0, 0, 0]), translation=np.array([-3.0, 0.5, 0.0]))
    e57.write_scan_raw(xyz, name="")
    e57.close()
    poses = read_scan_poses(path)
    assert list(poses) == ["station_A", "station_B", "scan002"]                # unnamed scans: by index
    assert poses["station_A"].allclose(Rigid3.from_quaternion(QUARTER_TURN_Z, [10.0, 20.0, 1.5]), atol=1e-12)
    np.testing.assert_allclose(poses["station_B"].translation, [-3.0, 0.5, 0.0])
    # pye57 applies the same header pose to the points it reads: the two frames agree
    points_world = pye57.E57(str(path)).read_scan(0, transform=True, ignore_missing_fields=True)
    moved = poses["station_A"].apply(np.column_stack([xyz["cartesianX"], xyz["cartesianY"], xyz["cartesianZ"]]))
    np.testing.assert_allclose(np.column_stack([points_world[k] for k in ("cartesianX", "cartesianY", "cartesianZ")]),
                               moved, atol=1e-9)
    bad = tmp_path / "bad.e57"
    bad.write_bytes(b"not an e57 file at all")
    with pytest.raises(FileFormatError, match="not a readable E57 file"):
        read_scan_poses(bad)


def test_scan_poses_from_csv(tmp_path):
    path = tmp_path / "scans.csv"
    path.write_text("# exported from the registration report\nscan,tx,ty,tz,qw,qx,qy,qz,rmse_m\n"
                    f"A,10,20,1.5,{QUARTER_TURN_Z[0]},0,0,{QUARTER_TURN_Z[3]},0.004\n\nB,0,0,0,2,0,0,0,0.003\n")
    poses = read_scan_poses(path)
    assert poses["A"].allclose(Rigid3.from_quaternion(QUARTER_TURN_Z, [10, 20, 1.5]))
    assert poses["B"].allclose(Rigid3.identity())                      # quaternions are normalised
    for text, message in [
        ("scan,tx,ty,tz,qw\nA,1,2,3,1\n", "missing column"),
        ("scan,tx,ty,tz,qw,qx,qy,qz\nA,1,2,x,1,0,0,0\n", "line 2: column tz is 'x'"),
        ("scan,tx,ty,tz,qw,qx,qy,qz\nA,1,2,3,1,0,0,0\nA,1,2,3,1,0,0,0\n", "line 3: scan 'A' listed twice"),
        ("scan,tx,ty,tz,qw,qx,qy,qz\nA,1,2,3,0,0,0,0\n", "zero quaternion"),
        ("scan,tx,ty,tz,qw,qx,qy,qz\n", "no scan rows"),
        ("", "empty"),
    ]:
        path.write_text(text)
        with pytest.raises(FileFormatError, match=message):
            read_scan_poses_csv(path)
    with pytest.raises(UnsupportedFormatError, match=".e57 or .csv"):
        read_scan_poses(tmp_path / "scans.txt")


def test_mount_file_with_a_camera_file_reference(tmp_path):
    write_camera(tmp_path / "camera.json", CAMERA)
    (tmp_path / "mount.json").write_text(json.dumps({
        "version": 1, "kind": "mount",
        "mounts": [{"name": "front", "camera": "camera.json", "scan_from_cam": SCAN_FROM_CAM.to_dict()}]}))
    [mount] = read_mounts(tmp_path / "mount.json")
    assert mount.camera == CAMERA and mount.scan_from_cam.allclose(SCAN_FROM_CAM)
    write_mounts(tmp_path / "inline.yaml", [mount])
    [again] = read_mounts(tmp_path / "inline.yaml")
    assert again.camera == CAMERA and again.name == "front"
    for mounts, message in [
        ([], "non-empty list"),
        ([{"name": "x", "camera": "missing.json", "scan_from_cam": SCAN_FROM_CAM.to_dict()}], "does not exist"),
        ([{"name": "x", "camera": CAMERA.to_dict()}], "missing key.*'scan_from_cam'"),
        ([{"name": "x", "camera": CAMERA.to_dict(), "scan_from_cam": {"rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]],
                                                                        "translation": [0, 0, 0]}}], "not orthonormal"),
    ]:
        (tmp_path / "m.json").write_text(json.dumps({"version": 1, "kind": "mount", "mounts": mounts}))
        with pytest.raises((FileFormatError, FileNotFoundError), match=message):
            read_mounts(tmp_path / "m.json")


def test_missing_images_raise_or_are_skipped(tmp_path):
    scans = {"A": Rigid3.identity(), "B": Rigid3.identity(), "C": Rigid3.identity()}
    mounts = [Mount("cam", CAMERA, SCAN_FROM_CAM)]
    (tmp_path / "A_cam.jpg").write_bytes(b"x")
    (tmp_path / "C_cam.jpg").write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match="1 of 3 images not found.*'B_cam.jpg'"):
        rig_from_mount(scans, mounts, images_dir=tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rig = rig_from_mount(scans, mounts, images_dir=tmp_path, skip_missing=True)
    assert rig.names == ["A_cam.jpg", "C_cam.jpg"]
    assert [str(w.message) for w in caught if w.category is CalibrationWarning] == [
        f"1 of 3 images not found in {tmp_path}, left out: 'B_cam.jpg'"]
    write_rig(tmp_path / "rig.json", rig)
    assert read_rig(tmp_path / "rig.json", images_dir=tmp_path).names == rig.names
