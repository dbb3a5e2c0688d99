import csv
import itertools

import numpy as np
import pytest

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.clouds import read_cloud
from crossdomain.io.images import read_image
from crossdomain.pipelines.rgbd.gpcp import GPCPConfig
from crossdomain.pipelines.rgbd.prelabel import (PrelabelOptions, associate_timestamps, discover_frames, prelabel_dataset,
                                            read_timestamp_list)
from crossdomain.segmenters import CallableSegmenter
from crossdomain.synthetic.room import ROOM_CLASSES, RoomConfig, make_room_scene, write_room_frames

EYES = ((2.4, 0.35, 1.4), (1.2, 0.5, 1.5), (3.6, 0.6, 1.3))
TARGETS = ((2.4, 3.0, 0.5), (2.6, 3.5, 0.6), (2.0, 3.2, 0.4))


@pytest.fixture(scope="module")
def scene():
    return make_room_scene(RoomConfig(eyes_m=EYES, targets_m=TARGETS, image_width=64, image_height=48, focal_px=52.0))


def _truth_segmenter(scene):
    """Labels by nearest class colour of the first frame: a per-pixel segmenter that knows the room."""
    v = scene.views[0]
    protos = np.array([v.frame.color[v.labels == c].mean(0) if (v.labels == c).any() else [-999.0] * 3
                       for c in range(len(ROOM_CLASSES))])

    def fn(im):
        d = ((im[:, :, None, :].astype(np.float64) - protos[None, None]) ** 2).sum(-1)
        return d.argmin(-1).astype(np.int32)

    return CallableSegmenter(fn, class_map=ROOM_CLASSES, name="truth")


def _tum_associate(first, second, max_difference):
    """TUM RGB-D's associate.py, verbatim in spirit: the oracle."""
    potential = sorted((abs(a - b), a, b) for a in first for b in second if abs(a - b) < max_difference)
    fk, sk, matches = list(first), list(second), []
    for _, a, b in potential:
        if a in fk and b in sk:
            fk.remove(a)
            sk.remove(b)
            matches.append((a, b))
    return sorted(matches)


def test_association_matches_tums_script():
    rng = np.random.default_rng(0)
    rgb = np.cumsum(rng.uniform(0.02, 0.05, 200))
    keep = rng.random(200) < 0.9
    depth = np.sort(rgb[keep] + rng.normal(0, 0.012, keep.sum()))
    ours = [(rgb[i], depth[j]) for i, j in associate_timestamps(rgb, depth, max_difference_s=0.02)]
    assert ours == _tum_associate(rgb.tolist(), depth.tolist(), 0.02)
    assert len(ours) > 100


@pytest.mark.parametrize("fmt", ["plain", "tum", "sunrgbd", "nyu"])
def test_discovery_finds_every_frame_of_each_layout(tmp_path, scene, fmt):
    names = write_room_frames(scene, tmp_path / fmt, format=fmt)
    frames = discover_frames(tmp_path / fmt, format=fmt)
    assert [f.name for f in frames] == sorted(names)
    for f in frames:
        assert f.color.is_file() and f.depth.is_file()
        if fmt in ("tum", "nyu"):
            assert f.time_difference_s == pytest.approx(0.01, abs=1e-6)
        else:
            assert f.time_difference_s is None


def test_tum_folders_without_lists_pair_by_file_names(tmp_path, scene):
    write_room_frames(scene, tmp_path, format="tum")
    listed = discover_frames(tmp_path, format="tum")
    (tmp_path / "rgb.txt").unlink()
    by_names = discover_frames(tmp_path, format="tum")
    assert [(f.name, f.color, f.depth) for f in by_names] == [(f.name, f.color, f.depth) for f in listed]
    assert read_timestamp_list(tmp_path / "depth.txt")[0][1].startswith("depth/")
    # depth images 0.01 s after their colour image have no partner within 0.005 s
    with pytest.raises(ValidationError, match="no tum frames"):
        discover_frames(tmp_path, format="tum", max_time_difference_s=0.005)


def test_nested_sun_folders_and_depth_bfx(tmp_path, scene):
    write_room_frames(scene, tmp_path / "kv2" / "kinect2data", format="sunrgbd")
    first = tmp_path / "kv2" / "kinect2data" / "frame_000"
    (first / "depth").rename(first / "depth_bfx")
    frames = discover_frames(tmp_path, format="sunrgbd")
    assert [f.name for f in frames][0] == "kv2__kinect2data__frame_000"
    assert frames[0].depth.parent.name == "depth_bfx" and frames[1].depth.parent.name == "depth"
    (first / "image" / "extra.png").write_bytes((first / "image" / "frame_000.png").read_bytes())
    with pytest.raises(FileFormatError, match="one image"):
        discover_frames(tmp_path, format="sunrgbd")


def test_discovery_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        discover_frames(tmp_path / "nope")
    with pytest.raises(ValidationError, match="plain layout"):
        discover_frames(tmp_path, format="plain")
    with pytest.raises(ValidationError, match="format 'kinect'"):
        discover_frames(tmp_path, format="kinect")
    (tmp_path / "color").mkdir()
    (tmp_path / "depth").mkdir()
    with pytest.raises(ValidationError, match="no plain frames"):
        discover_frames(tmp_path, format="plain")


def test_dataset_is_labelled_resumed_and_never_half_written(tmp_path, scene, monkeypatch):
    write_room_frames(scene, tmp_path / "data", format="plain")
    frames = discover_frames(tmp_path / "data", format="plain")
    seg = _truth_segmenter(scene)
    out = tmp_path / "out"
    camera = scene.views[0].frame.camera
    options = PrelabelOptions(format="plain", render_png=True)

    # a crash while the second PLY is being written: no half file remains, the first stays done
    import plyfile
    real_write = plyfile.PlyData.write
    calls = itertools.count()

    def crashing(self, stream):
        if next(calls) == 1:
            with open(stream, "wb") as f:
                f.write(b"ply\nformat binary_little_endian 1.0\n")
            raise KeyboardInterrupt
        return real_write(self, stream)

    monkeypatch.setattr(plyfile.PlyData, "write", crashing)
    with pytest.raises(KeyboardInterrupt):
        prelabel_dataset(frames, seg, out, options=options, camera=camera, progress=False)
    monkeypatch.setattr(plyfile.PlyData, "write", real_write)
    assert sorted(p.name for p in out.glob("*.ply")) == ["frame_000.ply"]
    assert not [p for p in out.iterdir() if "partial" in p.name]

    summary = prelabel_dataset(frames, seg, out, options=options, camera=camera, progress=False)
    assert (summary.written, summary.skipped, summary.failed) == (2, 1, 0)
    for view in scene.views:
        cloud = read_cloud(out / f"{view.name}.ply")
        rows, cols = cloud.fields["row"], cloud.fields["col"]
        expected = seg.segment(view.frame.color).labels[rows, cols]
        np.testing.assert_array_equal(cloud.fields["labels"], expected)   # GPCP identity, through the file
        np.testing.assert_array_equal(cloud.fields["colors"], ROOM_CLASSES.colorize(expected))
        assert read_image(out / f"{view.name}.png").shape == (48, 64, 3)
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == ["frame_000", "frame_001", "frame_002"]
    assert rows[1]["status"] == "labelled" and float(rows[1]["agreement"]) == 1.0 and int(rows[1]["points"]) == 48 * 64

    again = prelabel_dataset(frames, seg, out, options=options, camera=camera, progress=False)
    assert (again.written, again.skipped) == (0, 3)
    with (out / "summary.csv").open() as f:
        assert [r["points"] for r in csv.DictReader(f)][1:] == [r["points"] for r in rows][1:]

    # another run's settings are refused
    with pytest.raises(ValidationError, match="other settings"):
        prelabel_dataset(frames, seg, out, options=PrelabelOptions(gpcp=GPCPConfig(rotation_noise_deg=1.0)),
                         camera=camera, progress=False)


def test_bad_frames_are_recorded_or_stop_the_run(tmp_path, scene):
    write_room_frames(scene, tmp_path / "data", format="plain")
    (tmp_path / "data" / "depth" / "frame_001.png").write_bytes(b"\x89PNG broken")
    frames = discover_frames(tmp_path / "data", format="plain")
    seg = _truth_segmenter(scene)
    camera = scene.views[0].frame.camera
    with pytest.raises(FileFormatError, match="frame_001.png"):
        prelabel_dataset(frames, seg, tmp_path / "stop", camera=camera, progress=False)
    assert (tmp_path / "stop" / "frame_000.ply").is_file()
    summary = prelabel_dataset(frames, seg, tmp_path / "go", camera=camera, skip_bad=True, progress=False)
    assert (summary.written, summary.failed) == (2, 1)
    assert summary.rows[1]["status"] == "failed" and "frame_001.png" in summary.rows[1]["message"]


def test_nyu_needs_registration_to_be_assumed(tmp_path, scene):
    write_room_frames(scene, tmp_path, format="nyu")
    frames = discover_frames(tmp_path, format="nyu")
    seg = _truth_segmenter(scene)
    camera = scene.views[0].frame.camera
    with pytest.raises(ValidationError, match="assume_registered"):
        prelabel_dataset(frames, seg, tmp_path / "a", options=PrelabelOptions(format="nyu"), camera=camera,
                         progress=False)
    summary = prelabel_dataset(frames, seg, tmp_path / "b", options=PrelabelOptions(format="nyu", assume_registered=True,
                                                                                   color_by="rgb"),
                               camera=camera, progress=False)
    assert summary.written == 3
    cloud = read_cloud(tmp_path / "b" / f"{frames[0].name}.ply")
    # NYU disparity is quantised, the photo's colours travel unchanged
    np.testing.assert_array_equal(cloud.fields["colors"],
                                  scene.views[0].frame.color[cloud.fields["row"], cloud.fields["col"]])
