import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.images import write_image
from crossdomain.io.rgbd import decode_sunrgbd_depth, read_rgbd

PRIMESENSE = PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


def _write_png16(path, array):
    import cv2
    assert cv2.imwrite(str(path), array.astype(np.uint16))


def test_sunrgbd_decoding_of_a_handmade_png(tmp_path):
    mm = np.array([[0, 1, 1234], [8191, 4000, 65535 >> 3]], dtype=np.uint32)
    stored = ((mm << 3) | (mm >> 13)) & 0xFFFF  # what the SUN RGB-D toolbox writes
    _write_png16(tmp_path / "d.png", stored)
    write_image(tmp_path / "c.png", np.zeros((2, 3, 3), np.uint8))
    (tmp_path / "intrinsics.txt").write_text("2 0 1\n0 2 0.5\n0 0 1\n")
    frame = read_rgbd(tmp_path / "c.png", tmp_path / "d.png", format="sunrgbd")
    np.testing.assert_allclose(frame.depth, mm / 1000.0, rtol=1e-6)
    assert frame.camera.fx == 2.0 and frame.camera.cy == 0.5 and frame.camera.width == 3
    np.testing.assert_array_equal(decode_sunrgbd_depth(stored.astype(np.uint16)), (mm / 1000.0).astype(np.float32))


def test_plain_frame_to_cloud_masks_invalid_depth_and_keeps_pixels(tmp_path):
    depth_mm = np.array([[1000, 0], [2000, 1500]], np.uint16)
    _write_png16(tmp_path / "d.png", depth_mm)
    color = np.arange(12, dtype=np.uint8).reshape(2, 2, 3)
    write_image(tmp_path / "c.png", color)
    cam = PinholeCamera(width=2, height=2, fx=1.0, fy=2.0, cx=0.5, cy=0.5)
    frame = read_rgbd(tmp_path / "c.png", tmp_path / "d.png", camera=cam)
    cloud = frame.to_cloud()
    assert len(cloud) == 3
    assert cloud.fields["row"].tolist() == [0, 1, 1] and cloud.fields["col"].tolist() == [0, 0, 1]
    # x = (u - cx) z / fx, y = (v - cy) z / fy
    np.testing.assert_allclose(cloud.xyz, [[-0.5, -0.25, 1.0], [-1.0, 0.5, 2.0], [0.75, 0.375, 1.5]])
    np.testing.assert_array_equal(cloud.fields["colors"], color[[0, 1, 1], [0, 0, 1]])


@pytest.mark.parametrize("fmt,color,depth", [
    ("tum", "TUM_color.png", "TUM_depth.png"),
    ("sunrgbd", "SUN_color.jpg", "SUN_depth.png"),
    ("nyu", "NYU_color.ppm", "NYU_depth.pgm"),
])
def test_real_frames_agree_with_open3d(real_data, fmt, color, depth):
    import open3d as o3d

    folder = real_data / "open3d_rgbd_testdata" / "RGBD" / "other_formats"
    camera = PRIMESENSE if fmt == "sunrgbd" else None
    frame = read_rgbd(folder / color, folder / depth, format=fmt, camera=camera)
    reader = {"tum": o3d.geometry.RGBDImage.create_from_tum_format,
              "sunrgbd": o3d.geometry.RGBDImage.create_from_sun_format,
              "nyu": o3d.geometry.RGBDImage.create_from_nyu_format}[fmt]
    if fmt == "nyu":  # Open3D reads no PGM/PPM: its tutorial's reader (big-endian), then its byte swap
        import cv2
        data = (folder / depth).read_bytes()
        header_len = len(b"P5\n640 480\n65535\n") if data.startswith(b"P5\n") else len(b"P5 640 480 65535\n")
        raw = np.frombuffer(data, dtype=">u2", count=640 * 480, offset=header_len).reshape(480, 640)
        o3d_depth = o3d.geometry.Image(raw.astype(np.uint16))
        o3d_color = o3d.geometry.Image(np.ascontiguousarray(cv2.imread(str(folder / color))[:, :, ::-1]))
    else:
        o3d_color, o3d_depth = o3d.io.read_image(str(folder / color)), o3d.io.read_image(str(folder / depth))
    ref = reader(o3d_color, o3d_depth, convert_rgb_to_intensity=False)
    ref_depth = np.asarray(ref.depth)
    both = (ref_depth > 0) & (frame.depth > 0)
    assert both.mean() > 0.5
    # Open3D rounds NYU depth to whole millimetres on the way
    np.testing.assert_allclose(frame.depth[both], ref_depth[both], rtol=1e-5, atol=5.01e-4 if fmt == "nyu" else 1e-6)
    # Open3D clips depth at 3 m (tum/sun) or keeps larger ones; we never invent valid depth it lacks
    assert not ((frame.depth > 0) & (ref_depth == 0) & (frame.depth < 3.0)).any()


def test_real_redwood_frame_unprojects_like_open3d(real_data):
    import open3d as o3d

    folder = real_data / "open3d_rgbd_testdata" / "RGBD"
    frame = read_rgbd(folder / "color" / "00000.jpg", folder / "depth" / "00000.png", camera=PRIMESENSE)
    ours = frame.to_cloud()
    depth = o3d.io.read_image(str(folder / "depth" / "00000.png"))
    intr = o3d.camera.PinholeCameraIntrinsic(640, 480, 525.0, 525.0, 319.5, 239.5)
    ref = np.asarray(o3d.geometry.PointCloud.create_from_depth_image(depth, intr, depth_scale=1000.0,
                                                                      depth_trunc=1e9).points)
    assert len(ours) == len(ref)
    np.testing.assert_allclose(ours.xyz, ref, atol=1e-5)


def test_bad_rgbd_inputs(tmp_path):
    write_image(tmp_path / "c.png", np.zeros((4, 4, 3), np.uint8))
    _write_png16(tmp_path / "d.png", np.ones((3, 4)))
    cam = PinholeCamera(width=4, height=4, fx=1.0, fy=1.0, cx=1.5, cy=1.5)
    with pytest.raises(ValidationError, match="differ in size"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d.png", camera=cam)
    with pytest.raises(ValidationError, match="format 'kinect'"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d.png", format="kinect")
    with pytest.raises(ValidationError, match="depth_units_per_m"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d.png", format="tum", depth_units_per_m=1000)
    _write_png16(tmp_path / "d4.png", np.ones((4, 4)))
    with pytest.raises(ValidationError, match="camera: the plain format"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d4.png")
    with pytest.raises(ValidationError, match="preset camera"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d4.png", format="tum")
    write_image(tmp_path / "d8.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(FileFormatError, match="16-bit"):
        read_rgbd(tmp_path / "c.png", tmp_path / "d8.png", camera=cam)
    (tmp_path / "t.pgm").write_bytes(b"P5 4 4 65535\n\x00\x01")
    with pytest.raises(FileFormatError, match="truncated"):
        read_rgbd(tmp_path / "c.png", tmp_path / "t.pgm", format="nyu")
    with pytest.raises(FileNotFoundError, match="nope.png"):
        read_rgbd(tmp_path / "c.png", tmp_path / "nope.png", camera=cam)
