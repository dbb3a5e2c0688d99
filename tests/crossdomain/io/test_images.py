import numpy as np
import pytest

from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.io.images import list_images, read_image, read_mask, write_image, write_mask


def test_image_roundtrip_is_rgb(tmp_path):
    import cv2

    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0] = 200  # red
    write_image(tmp_path / "a.png", rgb)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), rgb)
    # OpenCV itself sees BGR: red lands in its last channel
    assert cv2.imread(str(tmp_path / "a.png"))[0, 0].tolist() == [0, 0, 200]


def test_grey_and_16bit_images_become_rgb8(tmp_path):
    import cv2

    grey16 = np.full((3, 3), 0x1234, np.uint16)
    cv2.imwrite(str(tmp_path / "g.png"), grey16)
    img = read_image(tmp_path / "g.png")
    assert img.shape == (3, 3, 3) and img.dtype == np.uint8 and int(img[0, 0, 0]) == 0x12


@pytest.mark.parametrize("top", [3, 254, 300])
def test_mask_roundtrip_8_and_16_bit_with_ignore(tmp_path, top):
    lab = np.array([[0, 1, -1], [top, 2, 0]], np.int32)
    write_mask(tmp_path / "m.png", lab)
    np.testing.assert_array_equal(read_mask(tmp_path / "m.png"), lab)


def test_palette_mask_reads_indices(tmp_path):
    from PIL import Image

    lab = np.array([[0, 1], [2, -1]], np.int32)
    write_mask(tmp_path / "p.png", lab, palette=[[0, 0, 0], [255, 0, 0], [0, 255, 0]])
    with Image.open(tmp_path / "p.png") as im:
        assert im.mode == "P"
    np.testing.assert_array_equal(read_mask(tmp_path / "p.png"), lab)


def test_bad_images_and_masks(tmp_path):
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(FileFormatError, match="broken.png"):
        read_image(tmp_path / "broken.png")
    with pytest.raises(FileFormatError, match="broken.png"):
        read_mask(tmp_path / "broken.png")
    with pytest.raises(FileNotFoundError, match="missing.png"):
        read_image(tmp_path / "missing.png")
    write_image(tmp_path / "rgb.png", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(FileFormatError, match="colour image"):
        read_mask(tmp_path / "rgb.png")
    with pytest.raises(ValidationError, match="image_rgb"):
        write_image(tmp_path / "x.png", np.zeros((2, 2, 4), np.uint8))
    with pytest.raises(UnsupportedFormatError, match=".gif"):
        write_image(tmp_path / "x.gif", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValidationError, match="labels"):
        write_mask(tmp_path / "m.png", np.array([[-2]]))
    assert [p.name for p in list_images(tmp_path)] == ["broken.png", "rgb.png"]
