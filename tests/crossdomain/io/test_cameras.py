from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.io.cameras import (Rig, RigView, read_camera, read_camera_metadata, read_rig, write_camera,
                                    write_rig)

DISTORTED = PinholeCamera(width=640, height=480, fx=525.5, fy=524.25, cx=319.75, cy=239.125,
                          distortion=(0.1, -0.25, 0.001, -0.0005, 0.07))
PINHOLE = PinholeCamera(width=320, height=240, fx=250.0, fy=250.0, cx=159.5, cy=119.5)


def _views() -> list[RigView]:
    rng = np.random.default_rng(0)
    poses = [Rigid3.from_rotvec(rng.uniform(-1, 1, 3), rng.uniform(-5, 5, 3) + [512000.0, 5403000.0, 100.0])
             for _ in range(3)]
    return [RigView("a.jpg", DISTORTED, poses[0]), RigView("sub/b.jpg", PINHOLE, poses[1]),
            RigView("c.jpg", DISTORTED, poses[2])]


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_camera_round_trip(tmp_path, suffix):
    for cam in (DISTORTED, PINHOLE, OrthographicCamera(width=100, height=50, m_per_px=0.1, cx=-0.5, cy=-0.5)):
        path = write_camera(tmp_path / f"camera{suffix}", cam, metadata={"rms_px": np.float64(0.25),
                                                                           "per_image": {"a.png": 0.2}})
        assert read_camera(path) == cam
        assert read_camera_metadata(path) == {"rms_px": 0.25, "per_image": {"a.png": 0.2}}
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"camera{suffix}"]        # no temporary files left


def test_camera_file_is_the_documented_schema(tmp_path):
    write_camera(tmp_path / "camera.json", DISTORTED)
    doc = json.loads((tmp_path / "camera.json").read_text())
    assert doc == {"version": 1, "kind": "camera",
                   "camera": {"model": "pinhole", "width": 640, "height": 480, "fx": 525.5, "fy": 524.25,
                              "cx": 319.75, "cy": 239.125, "distortion": [0.1, -0.25, 0.001, -0.0005, 0.07]}}
    assert '"distortion": [0.1, -0.25, 0.001, -0.0005, 0.07]' in (tmp_path / "camera.json").read_text()


def test_open3d_intrinsics_are_read(tmp_path):
    (tmp_path / "o3d.json").write_text(json.dumps(
        {"width": 640, "height": 480, "intrinsic_matrix": [525.0, 0, 0, 0, 526.0, 0, 319.5, 239.5, 1]}))
    assert read_camera(tmp_path / "o3d.json") == PinholeCamera(width=640, height=480, fx=525.0, fy=526.0,
                                                               cx=319.5, cy=239.5)


@pytest.mark.parametrize("text, error, message", [
    ("", FileFormatError, "empty file"),
    ("{not json", FileFormatError, "not valid JSON \\(line 1 column 2"),
    ("[1, 2]", FileFormatError, "expected a mapping at the top level, got list"),
    ('{"kind": "camera", "camera": {}}', FileFormatError, "missing key 'version'"),
    ('{"version": "1", "kind": "camera"}', FileFormatError, "'version' must be an integer"),
    ('{"version": 7, "kind": "camera"}', UnsupportedFormatError, "version 7; this reader knows versions 1 to 1"),
    ('{"version": 1, "kind": "rig"}', FileFormatError, "'kind' is 'rig', expected 'camera'"),
    ('{"version": 1, "kind": "camera"}', FileFormatError, "missing key 'camera'"),
    ('{"version": 1, "kind": "camera", "camera": {"width": 640, "height": 480, "fx": 500}}', FileFormatError,
     "camera: missing fy, cx, cy"),
    ('{"version": 1, "kind": "camera", "camera": {"width": 640, "height": 480, "fx": "wide", "fy": 1, "cx": 1, "cy": 1}}',
     FileFormatError, "fx: expected a number, got 'wide'"),
    ('{"version": 1, "kind": "camera", "camera": [1, 2]}', FileFormatError, "expected a camera mapping, got list"),
    ('{"version": 1, "kind": "camera", "camera": {"model": "fisheye"}}', FileFormatError, "camera model 'fisheye'"),
])
def test_bad_camera_files(tmp_path, text, error, message):
    path = tmp_path / "camera.json"
    path.write_text(text)
    with pytest.raises(error, match=message) as exc:
        read_camera(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_binary_file_is_not_a_camera_file(tmp_path):
    (tmp_path / "camera.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(FileFormatError, match="not a UTF-8 text file"):
        read_camera(tmp_path / "camera.json")


finite = st.floats(min_value=-1e7, max_value=1e7, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), translation=st.lists(finite, min_size=3, max_size=3),
       focal=st.floats(1.0, 1e5), k=st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5),
       suffix=st.sampled_from([".json", ".yaml"]))
def test_rig_round_trip_property(tmp_path_factory, rotvec, translation, focal, k, suffix):
    cam = PinholeCamera(width=100, height=80, fx=focal, fy=focal * 1.01, cx=49.5, cy=39.5, distortion=k)
    pose = Rigid3.from_rotvec(rotvec, translation)
    path = tmp_path_factory.mktemp("rig") / f"rig{suffix}"
    write_rig(path, [RigView("a.png", cam, pose)])
    back = read_rig(path).view("a.png")
    assert back.camera == cam                                   # floats are written exactly (repr)
    np.testing.assert_allclose(back.cam_from_world.rotation, pose.rotation, atol=1e-12)
    np.testing.assert_array_equal(back.cam_from_world.translation, pose.translation)


def test_camera_paths(tmp_path):
    with pytest.raises(FileNotFoundError, match="camera file .* does not exist"):
        read_camera(tmp_path / "none.json")
    with pytest.raises(UnsupportedFormatError, match="suffix '.txt' not supported"):
        read_camera(tmp_path / "camera.txt")
    with pytest.raises(UnsupportedFormatError):
        write_camera(tmp_path / "camera.ini", PINHOLE)
    with pytest.raises(ValidationError, match="does not exist"):
        write_camera(tmp_path / "no" / "camera.json", PINHOLE)
    (tmp_path / "bad.yaml").write_text("camera: [unclosed\n")
    with pytest.raises(FileFormatError, match="not valid YAML"):
        read_camera(tmp_path / "bad.yaml")


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_rig_round_trip_shares_cameras(tmp_path, suffix):
    rig = Rig(_views(), metadata={"source": "test"})
    assert [v.camera_id for v in rig] == ["1", "2", "1"]
    write_rig(tmp_path / f"rig{suffix}", rig)
    back = read_rig(tmp_path / f"rig{suffix}")
    assert back.names == ["a.jpg", "sub/b.jpg", "c.jpg"]
    assert back.cameras == {"1": DISTORTED, "2": PINHOLE}
    assert back.metadata == {"source": "test"}
    for a, b in zip(back, rig):
        assert a.camera_id == b.camera_id
        np.testing.assert_allclose(a.cam_from_world.matrix(), b.cam_from_world.matrix(), atol=1e-9, rtol=0)


def test_rig_file_lists_each_camera_once(tmp_path):
    write_rig(tmp_path / "rig.json", _views())
    doc = json.loads((tmp_path / "rig.json").read_text())
    assert doc["version"] == 1 and doc["kind"] == "rig"
    assert list(doc["cameras"]) == ["1", "2"]
    assert [(i["name"], i["camera"]) for i in doc["images"]] == [("a.jpg", "1"), ("sub/b.jpg", "2"), ("c.jpg", "1")]
    assert set(doc["images"][0]["cam_from_world"]) == {"rotation", "translation"}


def test_explicit_camera_ids_are_kept_and_checked():
    views = [RigView("a.jpg", DISTORTED, Rigid3.identity(), "nikon"), RigView("b.jpg", PINHOLE, Rigid3.identity())]
    assert Rig(views).cameras == {"nikon": DISTORTED, "1": PINHOLE}
    with pytest.raises(ValidationError, match="camera id 'nikon' names two different cameras"):
        Rig([views[0], RigView("b.jpg", PINHOLE, Rigid3.identity(), "nikon")])
    with pytest.raises(ValidationError, match="image name 'a.jpg' already used by views\\[0\\]"):
        Rig([views[0], views[0]])
    with pytest.raises(ValidationError, match="at least one view"):
        Rig([])


def test_rig_that_names_a_missing_image(tmp_path):
    write_rig(tmp_path / "rig.json", _views())
    images = tmp_path / "images"
    (images / "sub").mkdir(parents=True)
    (images / "a.jpg").write_bytes(b"x")
    (images / "sub" / "b.jpg").write_bytes(b"x")
    with pytest.raises(FileNotFoundError) as exc:
        read_rig(tmp_path / "rig.json", images_dir=images)
    assert str(exc.value) == f"{tmp_path / 'rig.json'}: 1 of 3 images not found in {images}: 'c.jpg'"
    (images / "c.jpg").write_bytes(b"x")
    assert len(read_rig(tmp_path / "rig.json", images_dir=images)) == 3
    with pytest.raises(FileNotFoundError, match="images folder .* does not exist"):
        read_rig(tmp_path / "rig.json", images_dir=tmp_path / "elsewhere")


def _rig_doc() -> dict:
    return {"version": 1, "kind": "rig", "cameras": {"1": PINHOLE.to_dict()},
            "images": [{"name": "a.jpg", "camera": "1", "cam_from_world": Rigid3.identity().to_dict()}]}


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("images"), "missing key 'images'"),
    (lambda d: d.update(images={}), "'images' must be a list, got dict"),
    (lambda d: d.update(images=[]), "'images' is empty"),
    (lambda d: d.update(cameras=[]), "'cameras' must be a mapping"),
    (lambda d: d["images"][0].pop("cam_from_world"), "images\\[0\\]: missing key\\(s\\) 'cam_from_world'"),
    (lambda d: d["images"][0].update(camera="7"), "images\\[0\\] \\('a.jpg'\\): camera id '7' is not in 'cameras'"),
    (lambda d: d["images"][0].update(camera=[1]), "'camera' must be a camera id"),
    (lambda d: d["images"][0].update(name=3), "'name' must be a non-empty string, got 3"),
    (lambda d: d["images"].append(dict(d["images"][0])), "images\\[1\\] \\('a.jpg'\\): name already used by images\\[0\\]"),
    (lambda d: d["images"][0]["cam_from_world"].update(rotation=[[1, 0], [0, 1]]), "cam_from_world: rotation: expected shape"),
    (lambda d: d["images"][0].update(cam_from_world={"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}),
     "missing key 'translation'"),
    (lambda d: d["images"][0]["cam_from_world"].update(translation=[0, "a", 0]), "translation: cannot convert"),
    (lambda d: d["cameras"]["1"].update(width=-3), "cameras\\['1'\\]: width: expected an integer > 0, got -3"),
    (lambda d: d.update(metadata=[1]), "'metadata' must be a mapping"),
])
def test_bad_rig_files(tmp_path, change, message):
    doc = _rig_doc()
    change(doc)
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=message) as exc:
        read_rig(path)
    assert "\n" not in str(exc.value)


def test_rig_file_accepts_a_4x4_matrix_and_integer_camera_ids(tmp_path):
    doc = _rig_doc()
    doc["images"][0]["camera"] = 1
    doc["images"][0]["cam_from_world"] = {"matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]]}
    (tmp_path / "rig.json").write_text(json.dumps(doc))
    view = read_rig(tmp_path / "rig.json").view("a.jpg")
    assert view.camera_id == "1" and view.cam_from_world.translation.tolist() == [1.0, 2.0, 3.0]


def test_metadata_must_be_plain_data(tmp_path):
    with pytest.raises(ValidationError, match="metadata.when: object cannot be written"):
        write_camera(tmp_path / "c.json", PINHOLE, metadata={"when": object()})
    with pytest.raises(ValidationError, match="nan cannot be written"):
        write_rig(tmp_path / "r.json", Rig(_views(), metadata={"rms": float("nan")}))
