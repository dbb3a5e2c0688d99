from __future__ import annotations

import json

import cv2
import numpy as np
import pycolmap

from crossdomain.cli.main import main
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.rigid import Rigid3
from crossdomain.io.cameras import Rig, RigView, read_rig, write_camera, write_rig

CAMERA = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)


def _colmap_model(folder, model: str = "SIMPLE_RADIAL", params=(480.0, 320.0, 240.0, -0.05)) -> None:
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, model, 100.0, 640, 480)
    cam.params = list(params)
    rec.add_camera_with_trivial_rig(cam)
    for iid in (1, 2, 3):
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0.1 * iid, 0.0])), np.array([0.5 * iid, 0.0, 0.0]))
        rec.add_image_with_trivial_frame(pycolmap.Image(name=f"im{iid}.jpg", camera_id=1, image_id=iid), pose)
    folder.mkdir(parents=True, exist_ok=True)
    rec.write_text(str(folder))


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("crossdomain: error: ") and err.count("\n") == 1, err
    return err


def test_from_colmap_writes_a_rig(tmp_path, capsys):
    _colmap_model(tmp_path / "sparse")
    images = tmp_path / "images"
    images.mkdir()
    for i in (1, 2, 3):
        cv2.imwrite(str(images / f"im{i}.jpg"), np.full((480, 640, 3), 90, np.uint8))
    out = tmp_path / "rig.json"
    assert main(["rig", "from-colmap", str(tmp_path / "sparse"), "--images", str(images), "-o", str(out)]) == 0
    assert f"{out}: 3 images, 1 cameras from" in capsys.readouterr().out
    rig = read_rig(out, images_dir=images)
    assert rig.names == ["im1.jpg", "im2.jpg", "im3.jpg"]
    cam = rig.cameras["1"]
    assert (cam.fx, cam.cx, cam.cy, cam.distortion) == (480.0, 319.5, 239.5, (-0.05, 0.0, 0.0, 0.0))
    und = tmp_path / "undistorted"
    out2 = tmp_path / "rig_pinhole.yaml"
    assert main(["rig", "from-colmap", str(tmp_path / "sparse"), "--images", str(images), "--undistort-to", str(und),
                 "-o", str(out2), "--no-progress"]) == 0
    pinhole = read_rig(out2, images_dir=und)
    assert all(v.camera.distortion is None for v in pinhole)


def test_model_folder_with_missing_files_is_one_line_exit_2(tmp_path, capsys):
    _colmap_model(tmp_path / "sparse")
    (tmp_path / "sparse" / "images.txt").unlink()
    assert main(["rig", "from-colmap", str(tmp_path / "sparse"), "-o", str(tmp_path / "rig.json")]) == 2
    assert "not a COLMAP sparse model, missing images.bin/.txt" in _one_line_error(capsys)
    assert main(["rig", "from-colmap", str(tmp_path / "nothing"), "-o", str(tmp_path / "rig.json")]) == 2
    assert "does not exist" in _one_line_error(capsys)
    assert not (tmp_path / "rig.json").exists()


def test_unsupported_camera_model_is_one_line_exit_2(tmp_path, capsys):
    _colmap_model(tmp_path / "sparse", "OPENCV_FISHEYE", (400.0, 400.0, 320.0, 240.0, 0.01, 0.0, 0.0, 0.0))
    assert main(["rig", "from-colmap", str(tmp_path / "sparse"), "-o", str(tmp_path / "rig.json")]) == 2
    err = _one_line_error(capsys)
    assert "camera 1 ('im1.jpg', 'im2.jpg', 'im3.jpg')" in err and "'OPENCV_FISHEYE': not supported" in err


def test_from_mount_with_csv_scan_poses(tmp_path, capsys):
    write_camera(tmp_path / "camera.json", CAMERA)
    scan_from_cam = Rigid3(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [0.0, 0.0, 0.2])
    (tmp_path / "mount.json").write_text(json.dumps({"version": 1, "kind": "mount", "mounts": [
        {"name": "cam", "camera": "camera.json", "scan_from_cam": scan_from_cam.to_dict()}]}))
    (tmp_path / "scans.csv").write_text("scan,tx,ty,tz,qw,qx,qy,qz\nS1,10,20,1.5,1,0,0,0\nS2,15,20,1.5,1,0,0,0\n")
    images = tmp_path / "photos"
    images.mkdir()
    (images / "S1.jpg").write_bytes(b"x")
    out = tmp_path / "rig.json"
    args = ["rig", "from-mount", "--scans", str(tmp_path / "scans.csv"), "--mount", str(tmp_path / "mount.json"),
            "--image-name", "{scan}.jpg", "--images", str(images), "-o", str(out)]
    assert main(args) == 2
    assert "1 of 2 images not found" in _one_line_error(capsys)
    assert main(args + ["--skip-missing"]) == 0
    captured = capsys.readouterr()
    assert captured.err == f"crossdomain: warning: 1 of 2 images not found in {images}, left out: 'S2.jpg'\n"
    rig = read_rig(out)
    assert rig.names == ["S1.jpg"]
    np.testing.assert_allclose(rig.view("S1.jpg").cam_from_world.center, [10.0, 20.0, 1.7])


def test_rig_naming_a_missing_image_is_one_line_exit_2(tmp_path, capsys):
    write_rig(tmp_path / "rig.json", [RigView("a.jpg", CAMERA, Rigid3.identity()),
                                      RigView("b.jpg", CAMERA, Rigid3.from_rotvec([0, 0, 0], [1, 2, 3]))])
    (tmp_path / "a.jpg").write_bytes(b"x")
    assert main(["rig", "info", str(tmp_path / "rig.json")]) == 0
    out = capsys.readouterr().out
    assert "2 images, 1 cameras" in out and "camera 1: PinholeCamera 640x480, 2 images" in out
    assert "x -1.000 .. 0.000, y -2.000 .. 0.000, z -3.000 .. 0.000 m" in out
    assert main(["rig", "info", str(tmp_path / "rig.json"), "--images", str(tmp_path)]) == 2
    assert _one_line_error(capsys) == (f"crossdomain: error: {tmp_path / 'rig.json'}: 1 of 2 images not found "
                                       f"in {tmp_path}: 'b.jpg'\n")
    (tmp_path / "broken.json").write_text('{"version": 1, "kind": "rig", "cameras": {}, "images": [{"name": "a.jpg"}]}')
    assert main(["rig", "info", str(tmp_path / "broken.json")]) == 2
    assert "images[0]: missing key(s) 'camera', 'cam_from_world'" in _one_line_error(capsys)


def test_refine_updates_one_pose(tmp_path, capsys):
    rng = np.random.default_rng(0)
    truth = Rigid3.from_rotvec([0.05, -0.1, 0.02], [0.2, -0.1, 1.0])
    rough = Rigid3.from_rotvec([0.0, 0.01, 0.0]) @ truth
    write_rig(tmp_path / "rig.json", Rig([RigView("a.jpg", CAMERA, rough), RigView("b.jpg", CAMERA, Rigid3.identity())]))
    points = rng.uniform([-2, -1.5, 5], [2, 1.5, 9], (30, 3))
    pixels = CAMERA.project(truth.apply(points))
    pixels[:5] += [80.0, -50.0]
    rows = "\n".join(f"{u},{v},{x},{y},{z}" for (u, v), (x, y, z) in zip(pixels, points))
    (tmp_path / "pairs.csv").write_text("u,v,x,y,z\n" + rows + "\n")
    out = tmp_path / "refined.json"
    assert main(["rig", "refine", str(tmp_path / "rig.json"), "--image", "a.jpg", "--pairs",
                 str(tmp_path / "pairs.csv"), "-o", str(out)]) == 0
    assert "a.jpg: 25 of 30 pairs inliers" in capsys.readouterr().out
    refined = read_rig(out)
    assert refined.view("a.jpg").cam_from_world.allclose(truth, atol=1e-6)
    assert refined.view("b.jpg").cam_from_world.allclose(Rigid3.identity())
    report = refined.metadata["refined"]["a.jpg"]
    assert report["inliers"] == 25 and report["rms_after_px"] < 1e-6 < 1.0 < report["rms_before_px"]
    assert main(["rig", "refine", str(tmp_path / "rig.json"), "--image", "zzz.jpg", "--pairs",
                 str(tmp_path / "pairs.csv"), "-o", str(out)]) == 2
    assert "no image 'zzz.jpg' in the rig" in _one_line_error(capsys)
