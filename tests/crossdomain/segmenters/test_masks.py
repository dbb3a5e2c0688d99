"""masks:DIR - precomputed masks looked up by the photo's file stem."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.io.images import write_image, write_mask
from crossdomain.segmenters import get_segmenter
from crossdomain.segmenters.masks import MaskFolderSegmenter


@pytest.fixture
def folders(tmp_path):
    photos, masks = tmp_path / "photos", tmp_path / "masks"
    photos.mkdir(), masks.mkdir()
    labels = np.array([[0, 1, 2, -1], [2, 2, 1, 0], [0, 0, 0, 0]])
    write_image(photos / "IMG_1.jpg", np.zeros((3, 4, 3), np.uint8))
    write_mask(masks / "IMG_1.png", labels)
    (masks / "classes.txt").write_text("background\ndeck\nrailing\n")
    return photos, masks, labels


def test_mask_by_stem_with_classes_from_the_folder(folders):
    photos, masks, labels = folders
    seg = get_segmenter(f"masks:{masks}")
    assert seg.class_map.names == ("background", "deck", "railing")
    out = seg.segment_file(photos / "IMG_1.jpg")
    np.testing.assert_array_equal(out.labels, labels)
    assert out.labels.dtype == np.int32 and out.confidence_image().tolist()[0] == [1, 1, 1, 0]
    # the photo need not exist: only its stem is used
    np.testing.assert_array_equal(seg.segment_file("elsewhere/IMG_1.tif").labels, labels)


def test_missing_mask_names_the_image(folders):
    photos, masks, _ = folders
    seg = MaskFolderSegmenter(masks)
    with pytest.raises(FileNotFoundError, match=rf"{photos / 'IMG_2.jpg'}: no mask IMG_2\{{.png,.tif,.tiff,.pgm,.jpg,.jpeg\}} in {masks}"):
        seg.segment_file(photos / "IMG_2.jpg")
    write_mask(masks / "IMG_2.png", np.zeros((3, 4), np.int32))          # written later: found
    assert seg.segment_file(photos / "IMG_2.jpg").labels.shape == (3, 4)


def test_label_outside_the_class_map_names_the_mask(folders):
    photos, masks, _ = folders
    write_mask(masks / "IMG_1.png", np.array([[0, 3], [1, 2]]))
    write_image(photos / "IMG_1.jpg", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValidationError, match=rf"{masks / 'IMG_1.png'}: returned labels 0..3, outside its class map's -1..2"):
        get_segmenter(f"masks:{masks}").segment_file(photos / "IMG_1.jpg")


def test_mask_and_photo_sizes_must_agree(folders):
    photos, masks, _ = folders
    write_image(photos / "IMG_1.jpg", np.zeros((5, 4, 3), np.uint8))
    with pytest.raises(ValidationError, match=r"IMG_1.png: mask is 4x3 px, its image .*IMG_1.jpg is 4x5 px"):
        MaskFolderSegmenter(masks).segment_file(photos / "IMG_1.jpg")


def test_class_map_sources_and_errors(folders, tmp_path):
    _, masks, _ = folders
    (masks / "classes.txt").unlink()
    with pytest.raises(ValidationError, match="no class map; put classes.json or classes.txt"):
        get_segmenter(f"masks:{masks}")
    cm = ClassMap(("background", "a", "b"))
    assert get_segmenter(f"masks:{masks}", class_map=cm).class_map is cm
    (masks / "classes.json").write_text('{"names": ["background", "x", "y", "z"]}')
    assert MaskFolderSegmenter(masks).class_map.names == ("background", "x", "y", "z")
    with pytest.raises(FileNotFoundError, match="no such mask folder"):
        get_segmenter(f"masks:{tmp_path / 'nope'}")
    with pytest.raises(ValidationError, match="runs on the CPU only"):
        get_segmenter(f"masks:{masks}", device="cuda")


def test_duplicate_stems_and_bare_arrays(folders):
    photos, masks, _ = folders
    write_mask(masks / "IMG_1.tif".replace(".tif", ".png"), np.zeros((3, 4), np.int32))
    from PIL import Image
    Image.fromarray(np.zeros((3, 4), np.uint8)).save(masks / "IMG_1.tif")
    seg = MaskFolderSegmenter(masks)
    with pytest.raises(ValidationError, match=r"several masks of stem 'IMG_1'"):
        seg.segment_file(photos / "IMG_1.jpg")
    with pytest.raises(ValidationError, match=r"call segment_file\(path\)"):
        seg.segment(np.zeros((3, 4, 3), np.uint8))


def _camera_folders(tmp_path, layout):
    """Two cameras' photos cam0/000001.png, cam1/000001.png; masks in ``layout`` ('flat' or 'per-camera')."""
    photos, masks = tmp_path / "photos", tmp_path / "masks"
    for cam, value in (("cam0", 1), ("cam1", 2)):
        (photos / cam).mkdir(parents=True)
        write_image(photos / cam / "000001.png", np.zeros((3, 4, 3), np.uint8))
        target = masks / cam / "000001.png" if layout == "per-camera" else masks / "000001.png"
        target.parent.mkdir(parents=True, exist_ok=True)
        write_mask(target, np.full((3, 4), value))
    return photos, masks


def test_per_camera_mask_folders_match_by_relative_path(tmp_path):
    photos, masks = _camera_folders(tmp_path, "per-camera")
    seg = MaskFolderSegmenter(masks, class_map=ClassMap(("background", "a", "b")))
    assert seg.segment_file(photos / "cam0" / "000001.png").labels.max() == 1
    assert seg.segment_file(photos / "cam1" / "000001.png").labels.max() == 2
    assert seg.mask_paths([photos / "cam0" / "000001.png", photos / "cam1" / "000001.png"]) == \
        [masks / "cam0" / "000001.png", masks / "cam1" / "000001.png"]
    # an image outside both camera folders: its stem finds two masks, which is an error
    with pytest.raises(ValidationError, match=r"several masks of stem '000001'.*'cam0/000001.png', 'cam1/000001.png'"):
        seg.mask_path(tmp_path / "other" / "000001.png")


def test_one_flat_mask_for_two_cameras_images_is_an_error(tmp_path):
    photos, masks = _camera_folders(tmp_path, "flat")
    seg = MaskFolderSegmenter(masks, class_map=ClassMap(("background", "a", "b")))
    with pytest.raises(ValidationError, match=r"000001.png would label both .*cam0/000001.png and .*cam1/000001.png"):
        seg.mask_paths([photos / "cam0" / "000001.png", photos / "cam1" / "000001.png"])


def test_transfer_refuses_one_mask_for_two_cameras(tmp_path):
    from crossdomain.core import PinholeCamera, PointCloud, Rigid3
    from crossdomain.transfer.labels import transfer_labels

    photos, masks = _camera_folders(tmp_path, "flat")
    cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)

    class View:
        def __init__(self, name):
            self.name, self.camera, self.cam_from_world = name, cam, Rigid3.identity()

    seg = MaskFolderSegmenter(masks, class_map=ClassMap(("background", "a", "b")))
    with pytest.raises(ValidationError, match="would label both"):
        transfer_labels(PointCloud([[0.0, 0.0, 2.0], [0.1, 0.0, 2.0]]), [View("cam0/000001.png"), View("cam1/000001.png")], seg,
                        images=photos, progress=False)
