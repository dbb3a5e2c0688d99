import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.io.rgbd import (RGBDFrame, decode_nyu_depth, decode_sunrgbd_depth, encode_nyu_depth,
                                 encode_sunrgbd_depth, read_rgbd, write_rgbd)

CAM = PinholeCamera(width=3, height=2, fx=2.0, fy=2.0, cx=1.0, cy=0.5)
DEPTH = np.array([[0.0, 0.5, 1.234], [2.0, 4.5, 8.19]], np.float32)


def test_sunrgbd_encoding_is_the_toolbox_bit_rotation():
    raw = encode_sunrgbd_depth(DEPTH)
    mm = np.rint(DEPTH.astype(np.float64) * 1000).astype(np.uint32)
    np.testing.assert_array_equal(raw, ((mm << 3) | (mm >> 13)) & 0xFFFF)
    np.testing.assert_allclose(decode_sunrgbd_depth(raw), DEPTH, atol=5e-4)
    with pytest.raises(ValidationError, match="8.191 m"):
        encode_sunrgbd_depth(np.array([[8.5]]))


def test_nyu_encoding_inverts_the_disparity_formula():
    raw = encode_nyu_depth(DEPTH)
    assert raw[0, 0] == 2047                       # no return
    back = decode_nyu_depth(raw)
    assert back[0, 0] == 0.0
    # one disparity step at depth z is about z^2 / 351.3 metres
    np.testing.assert_allclose(back[DEPTH > 0], DEPTH[DEPTH > 0], atol=float(DEPTH.max()) ** 2 / 351.3)


@pytest.mark.parametrize("fmt,depth_name,tol", [("plain", "d.png", 5e-4), ("tum", "d.png", 1e-4),
                                               ("sunrgbd", "d.png", 5e-4), ("nyu", "d.pgm", 0.2)])
def test_write_then_read_round_trips(tmp_path, fmt, depth_name, tol):
    color = np.arange(18, dtype=np.uint8).reshape(2, 3, 3)
    frame = RGBDFrame(color, DEPTH, CAM)
    write_rgbd(frame, tmp_path / "c.png", tmp_path / depth_name, format=fmt)
    back = read_rgbd(tmp_path / "c.png", tmp_path / depth_name, format=fmt, camera=CAM)
    np.testing.assert_array_equal(back.color, color)
    np.testing.assert_allclose(back.depth, DEPTH, atol=tol)
    assert (back.depth == 0).tolist() == (DEPTH == 0).tolist()
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_plain_units_and_bad_depths(tmp_path):
    frame = RGBDFrame(np.zeros((2, 3, 3), np.uint8), DEPTH, CAM)
    write_rgbd(frame, tmp_path / "c.png", tmp_path / "d.png", depth_units_per_m=5000)
    np.testing.assert_allclose(read_rgbd(tmp_path / "c.png", tmp_path / "d.png", depth_units_per_m=5000,
                                         camera=CAM).depth, DEPTH, atol=1e-4)
    with pytest.raises(ValidationError, match="16-bit range"):
        write_rgbd(frame, tmp_path / "c.png", tmp_path / "d.png", depth_units_per_m=10000)
    with pytest.raises(ValidationError, match="fixed by the tum"):
        write_rgbd(frame, tmp_path / "c.png", tmp_path / "d.png", format="tum", depth_units_per_m=1000)
    bad = RGBDFrame(np.zeros((2, 3, 3), np.uint8), np.full((2, 3), np.nan, np.float32), CAM)
    with pytest.raises(ValidationError, match="finite"):
        write_rgbd(bad, tmp_path / "c.png", tmp_path / "d.png")
    with pytest.raises(ValidationError, match="format"):
        write_rgbd(frame, tmp_path / "c.png", tmp_path / "d.png", format="kinect")
