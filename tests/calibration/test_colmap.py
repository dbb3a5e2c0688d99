from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from calibration.colmap import ColmapWarning
from calibration.colmap import read_colmap, read_colmap_points, rig_from_colmap
from calibration.undistort import Undistorter, undistort_image, undistorted_camera
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.geometry.convert import COLMAP_MODELS, camera_from_colmap_params, camera_to_colmap_params
from crossdomain.io.cameras import read_rig, write_rig

#: One camera per supported distortion model (COLMAP pixel convention), with its image size.
CAMERAS = [
    ("OPENCV", [500.0, 505.0, 320.5, 240.5, -0.12, 0.03, 0.001, -0.002], (640, 480)),
    ("SIMPLE_RADIAL", [450.0, 300.0, 200.0, 0.05], (600, 400)),
    ("RADIAL", [470.0, 310.0, 205.0, -0.04, 0.01], (620, 410)),
    ("FULL_OPENCV", [480.0, 482.0, 321.0, 239.0, -0.1, 0.02, 0.0005, 0.0003, 0.001, 0.01, 0.002, 0.0001], (640, 480)),
    ("PINHOLE", [400.0, 401.0, 160.0, 120.0], (320, 240)),
    ("SIMPLE_PINHOLE", [300.0, 160.0, 120.0], (320, 240)),
]


def build_model(cameras=CAMERAS, *, n_images: int = 8, n_points: int = 40, seed: int = 0) -> pycolmap.Reconstruction:
    """A reconstruction whose 2D observations are COLMAP's own projections of its 3D points."""
    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction()
    for cid, (model, params, (w, h)) in enumerate(cameras, start=1):
        cam = pycolmap.Camera.create_from_model_name(cid, model, 100.0, w, h)
        cam.params = params
        rec.add_camera_with_trivial_rig(cam)
    points = rng.uniform(-2, 2, (n_points, 3)) + [0.0, 0.0, 8.0]
    point_ids = [rec.add_point3D(p, pycolmap.Track()) for p in points]
    for iid in range(1, n_images + 1):
        cid = (iid - 1) % len(cameras) + 1
        cam = rec.cameras[cid]
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rng.uniform(-0.15, 0.15, 3)), rng.uniform(-0.5, 0.5, 3))
        image = pycolmap.Image(name=f"img_{iid:02d}.jpg", camera_id=cid, image_id=iid)
        image.points2D = pycolmap.Point2DList([pycolmap.Point2D(np.asarray(cam.img_from_cam(pose * p), float))
                                               for p in points])
        rec.add_image_with_trivial_frame(image, pose)
        for j, pid in enumerate(point_ids):
            rec.add_observation(pid, pycolmap.TrackElement(iid, j))
    return rec


@pytest.fixture(scope="module")
def model_dirs(tmp_path_factory) -> dict[str, Path]:
    rec = build_model()
    binary, text = tmp_path_factory.mktemp("bin"), tmp_path_factory.mktemp("txt")
    rec.write_binary(str(binary))
    rec.write_text(str(text))
    return {"binary": binary, "text": text}


@pytest.mark.parametrize("kind", ["binary", "text"])
def test_views_reproject_onto_the_stored_observations(model_dirs, kind):
    d = model_dirs[kind]
    rec = pycolmap.Reconstruction(str(d))
    views = read_colmap(d)
    assert [v.name for v in views] == [f"img_{i:02d}.jpg" for i in range(1, 9)]
    for v in views:
        image = rec.find_image_with_name(v.name)
        observed = np.array([p.xy for p in image.points2D])
        xyz = np.array([rec.points3D[p.point3D_id].xyz for p in image.points2D])
        ours = v.camera.project(v.cam_from_world.apply(xyz))
        # COLMAP's top-left pixel centre is (0.5, 0.5), ours (0, 0)
        np.testing.assert_allclose(ours, observed - 0.5, atol=1e-6)
        assert v.camera_id == str(image.camera_id)
        assert (v.camera.width, v.camera.height) == (rec.cameras[image.camera_id].width,
                                                     rec.cameras[image.camera_id].height)


def test_models_without_rigs_and_frames_read_too(tmp_path, model_dirs):
    """COLMAP < 3.12 writes only cameras, images and points3D."""
    for name in ("cameras.txt", "images.txt", "points3D.txt"):
        (tmp_path / name).write_text((model_dirs["text"] / name).read_text())
    views = read_colmap(tmp_path)
    reference = read_colmap(model_dirs["binary"])
    assert [v.name for v in views] == [v.name for v in reference]
    for a, b in zip(views, reference):
        assert a.camera == b.camera
        assert a.cam_from_world.allclose(b.cam_from_world, atol=1e-12)


@pytest.mark.parametrize("model, params, size", CAMERAS)
def test_every_model_of_the_reader_projects_as_colmap_does(model, params, size):
    """The reader's cameras (crossdomain.geometry.convert) against pycolmap's own projection."""
    cam = camera_from_colmap_params(model, *size, params)
    colmap_cam = pycolmap.Camera.create_from_model_name(1, model, 100.0, *size)
    colmap_cam.params = params
    rng = np.random.default_rng(4)
    points_in_cam = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(1.0, 3.0, 50)])
    expected = np.array([colmap_cam.img_from_cam(p) for p in points_in_cam]) - 0.5
    np.testing.assert_allclose(cam.project(points_in_cam), expected, atol=1e-9)
    back_model, width, height, back_params = camera_to_colmap_params(cam)
    again = camera_from_colmap_params(back_model, width, height, back_params)
    np.testing.assert_allclose(again.project(points_in_cam), cam.project(points_in_cam), atol=1e-9)


def test_unsupported_camera_model_is_named(tmp_path):
    fisheye = ("OPENCV_FISHEYE", [400.0, 400.0, 320.0, 240.0, 0.01, 0.0, 0.0, 0.0], (640, 480))
    build_model([CAMERAS[0], fisheye], n_images=4).write(str(tmp_path))
    with pytest.raises(UnsupportedFormatError) as exc:
        read_colmap(tmp_path)
    msg = str(exc.value)
    assert "OPENCV_FISHEYE" in msg and "camera 2" in msg and "'img_02.jpg'" in msg and "\n" not in msg
    assert set(COLMAP_MODELS) == {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"}


def test_missing_and_broken_model_files(tmp_path, model_dirs):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_colmap(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileFormatError, match=r"missing cameras.bin/.txt, images.bin/.txt, points3D.bin/.txt \(found: nothing\)"):
        read_colmap(empty)
    partial = tmp_path / "partial"
    partial.mkdir()
    for name in ("cameras.bin", "points3D.bin"):
        (partial / name).write_bytes((model_dirs["binary"] / name).read_bytes())
    with pytest.raises(FileFormatError, match=r"missing images.bin/.txt \(found: cameras.bin, points3D.bin\)"):
        read_colmap(partial)
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    for f in model_dirs["binary"].iterdir():
        data = f.read_bytes()
        (truncated / f.name).write_bytes(data[: len(data) // 2] if f.name == "images.bin" else data)
    with pytest.raises(FileFormatError, match="COLMAP model unreadable"):
        read_colmap(truncated)
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    for name in ("cameras.txt", "images.txt", "points3D.txt"):
        (garbage / name).write_text("1 this is not a model\n")
    with pytest.raises(FileFormatError, match="unreadable"):
        read_colmap(garbage)


def test_unposed_images_are_skipped_with_a_warning(monkeypatch, model_dirs):
    rec = build_model(CAMERAS[:1], n_images=3)
    rec.add_image_with_trivial_frame(pycolmap.Image(name="lost.jpg", camera_id=1, image_id=99))
    monkeypatch.setattr("crossdomain.io.colmap._load_reconstruction", lambda d: rec)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        views = read_colmap(model_dirs["binary"])
    assert [v.name for v in views] == ["img_01.jpg", "img_02.jpg", "img_03.jpg"]
    assert [str(w.message).split(": ", 1)[1] for w in caught if w.category is ColmapWarning] == [
        "1 images without a pose skipped: 'lost.jpg'"]


def test_sparse_points(model_dirs):
    xyz, rgb = read_colmap_points(model_dirs["binary"])
    assert xyz.shape == (40, 3) and rgb.shape == (40, 3) and rgb.dtype == np.uint8
    np.testing.assert_allclose(xyz.mean(axis=0), [0, 0, 8], atol=0.6)


def _write_images(folder: Path, views) -> None:
    rng = np.random.default_rng(0)
    folder.mkdir(exist_ok=True)
    for v in views:
        cv2.imwrite(str(folder / v.name), rng.integers(0, 255, (v.camera.height, v.camera.width, 3), dtype=np.uint8))


def test_rig_from_colmap_round_trips_through_the_rig_file(tmp_path, model_dirs):
    views = read_colmap(model_dirs["binary"])
    _write_images(tmp_path / "images", views)
    rig = rig_from_colmap(model_dirs["binary"], images_dir=tmp_path / "images")
    write_rig(tmp_path / "rig.json", rig)
    back = read_rig(tmp_path / "rig.json", images_dir=tmp_path / "images")
    assert back.names == [v.name for v in views]
    assert sorted(back.cameras) == [str(i) for i in range(1, 7)]
    for a, b in zip(back, views):
        assert a.camera == b.camera and a.cam_from_world.allclose(b.cam_from_world, atol=1e-12)
    assert back.metadata["source"] == "colmap"
    (tmp_path / "images" / "img_03.jpg").unlink()
    with pytest.raises(FileNotFoundError, match="1 of 8 images not found .*'img_03.jpg'"):
        rig_from_colmap(model_dirs["binary"], images_dir=tmp_path / "images")


def test_undistorted_rig_images_are_pinhole_images(tmp_path, model_dirs):
    views = read_colmap(model_dirs["binary"])
    _write_images(tmp_path / "images", views)
    rig = rig_from_colmap(model_dirs["binary"], images_dir=tmp_path / "images", undistort_to=tmp_path / "und",
                          progress=False)
    assert all(v.camera.distortion is None for v in rig)
    assert rig.metadata["undistorted"] is True
    for v, orig in zip(rig, views):
        out = cv2.imread(str(tmp_path / "und" / v.name))
        assert out.shape == (orig.camera.height, orig.camera.width, 3)
        assert v.cam_from_world.allclose(orig.cam_from_world)
    with pytest.raises(ValidationError, match="needs images_dir"):
        rig_from_colmap(model_dirs["binary"], undistort_to=tmp_path / "und2")


def test_undistortion_moves_pixels_to_their_pinhole_positions():
    cam = PinholeCamera(width=320, height=240, fx=250.0, fy=250.0, cx=160.0, cy=120.0,
                        distortion=(-0.25, 0.05, 0.001, 0.0))
    # an image whose pixels hold their own coordinates: bilinear remapping keeps ramps exact
    vv, uu = np.mgrid[0:240, 0:320].astype(np.float32)
    ramps = np.stack([uu, vv], axis=2)
    for alpha in (0.0, 1.0):
        undistorted, pinhole = undistort_image(ramps, cam, alpha=alpha)
        assert pinhole.distortion is None and pinhole == undistorted_camera(cam, alpha=alpha)
        grid = np.array([[u, v] for u in np.arange(20, 300, 23.0) for v in np.arange(20, 220, 19.0)])
        rays = pinhole.unproject(grid, np.ones(len(grid)))
        source = cam.project(rays)                          # where each pinhole pixel comes from
        inside = cam.in_image(source) & (source >= 0).all(1) & (source <= [319, 239]).all(1)
        got = undistorted[grid[inside, 1].astype(int), grid[inside, 0].astype(int)]
        np.testing.assert_allclose(got, source[inside], atol=0.02)
        assert inside.sum() > 100
    with pytest.raises(ValidationError, match="disagrees with the camera"):
        Undistorter(cam)(np.zeros((10, 10)))
