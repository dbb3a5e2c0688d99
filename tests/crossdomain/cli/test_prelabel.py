import csv

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.io.cameras import write_camera
from crossdomain.io.clouds import read_cloud
from crossdomain.synthetic.room import RoomConfig, make_room_scene, write_room_frames

SEGMENTER = """
import numpy as np

def segment(image):
    return (image[..., 0].astype(np.int32) > 128).astype(np.int32)
"""


@pytest.fixture(scope="module")
def scene():
    return make_room_scene(RoomConfig(eyes_m=((2.4, 0.35, 1.4), (1.2, 0.5, 1.5)),
                                      targets_m=((2.4, 3.0, 0.5), (2.6, 3.5, 0.6)),
                                      image_width=48, image_height=36, focal_px=40.0))


@pytest.fixture
def seg_file(tmp_path):
    path = tmp_path / "seg.py"
    path.write_text(SEGMENTER)
    return f"python:{path}:segment"


def _summary(out):
    with (out / "summary.csv").open() as f:
        return list(csv.DictReader(f))


def test_prelabel_tum_sequence_and_resume(tmp_path, scene, seg_file, capsys):
    write_room_frames(scene, tmp_path / "seq", format="tum")
    write_camera(tmp_path / "cam.json", scene.views[0].frame.camera)
    out = tmp_path / "out"
    args = ["prelabel-rgbd", str(tmp_path / "seq"), "--format", "tum", "--segmenter", seg_file,
            "--classes", "background,bright", "--camera", str(tmp_path / "cam.json"), "--out", str(out),
            "--no-progress", "--render"]
    assert main(args) == 0
    assert "2 frames labelled, 0 already done, 0 failed" in capsys.readouterr().out
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["labelled", "labelled"]
    for row in rows:
        cloud = read_cloud(out / f"{row['name']}.ply")
        assert len(cloud) == 48 * 36 and set(np.unique(cloud.fields["labels"])) <= {0, 1}
        assert (out / f"{row['name']}.png").is_file()
        assert float(row["time_difference_s"]) == pytest.approx(0.01)
    assert main(args) == 0
    assert "0 frames labelled, 2 already done" in capsys.readouterr().out


def test_prelabel_plain_uses_the_folders_camera_file(tmp_path, scene, seg_file, capsys):
    write_room_frames(scene, tmp_path / "data", format="plain")   # writes data/camera.json
    assert main(["prelabel-rgbd", str(tmp_path / "data"), "--segmenter", seg_file, "--classes", "background,bright",
                 "--out", str(tmp_path / "out"), "--no-progress", "--no-agreement", "--color-by", "rgb",
                 "--rotation-noise-deg", "1.0"]) == 0
    rows = _summary(tmp_path / "out")
    assert len(rows) == 2 and rows[0]["agreement"] == ""
    cloud = read_cloud(tmp_path / "out" / "frame_000.ply")
    np.testing.assert_array_equal(cloud.fields["colors"],
                                  scene.views[0].frame.color[cloud.fields["row"], cloud.fields["col"]])
    # noise: some points fall outside the rotated view
    assert (cloud.fields["labels"] == -1).any() and (cloud.fields["labels"] >= 0).mean() > 0.8


def test_prelabel_sunrgbd_reads_per_frame_intrinsics(tmp_path, scene, seg_file):
    write_room_frames(scene, tmp_path / "sun", format="sunrgbd")
    assert main(["prelabel-rgbd", str(tmp_path / "sun"), "--format", "sunrgbd", "--segmenter", seg_file,
                 "--classes", "background,bright", "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    assert [r["name"] for r in _summary(tmp_path / "out")] == ["frame_000", "frame_001"]


@pytest.mark.parametrize("extra,message", [
    (["--format", "plain"], "camera"),                                # no camera anywhere
    (["--format", "tum", "--camera-preset", "tum", "--camera", "x.json"], "one of them"),
    (["--format", "tum", "--depth-units-per-m", "1000"], "depth units"),
    (["--format", "kinect"], "kinect"),                               # click's usage error
])
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, scene, seg_file, capsys, extra, message):
    write_room_frames(scene, tmp_path / "seq", format="tum")
    write_room_frames(scene, tmp_path / "plain", format="plain")
    (tmp_path / "plain" / "camera.json").unlink()
    folder = tmp_path / ("plain" if extra[1] == "plain" else "seq")
    code = main(["prelabel-rgbd", str(folder), "--segmenter", seg_file, "--classes", "background,bright",
                 "--out", str(tmp_path / "out"), "--no-progress", *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_missing_folder_is_exit_code_2(tmp_path, seg_file, capsys):
    assert main(["prelabel-rgbd", str(tmp_path / "none"), "--segmenter", seg_file, "--out", str(tmp_path / "o")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_prelabel_real_redwood_frames(real_data, tmp_path, seg_file):
    folder = real_data / "open3d_rgbd_testdata"
    out = tmp_path / "out"
    assert main(["prelabel-rgbd", str(folder / "RGBD"), "--format", "plain", "--camera",
                 str(folder / "camera_primesense.json"), "--segmenter", seg_file, "--classes", "background,bright",
                 "--out", str(out), "--no-progress"]) == 0
    rows = _summary(out)
    assert [r["name"] for r in rows] == ["00000", "00001", "00002", "00003", "00004"]
    for row in rows:
        # seen from the sensor itself, GPCP reproduces the photo's labels at every valid pixel
        assert float(row["agreement"]) == 1.0 and float(row["labelled"]) == 1.0
        assert 100_000 < int(row["points"]) <= 640 * 480
