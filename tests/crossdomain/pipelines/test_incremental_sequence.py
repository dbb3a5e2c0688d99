"""Scan sequences through the instance map: poses, journaled state, online labels, real scans."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.pipelines.incremental import IncrementalConfig, InstanceMap
from crossdomain.pipelines.incremental.sequence import (label_scan, list_scans, photo_labeller, poses_for,
                                                        read_calib_tr, read_poses, run_sequence)
from crossdomain.synthetic.corridor import corridor_sequence
from crossdomain.transfer import PrecomputedSegmentations

KITTI = "semantickitti_open3dml_samples/seq01_frames_000000-000002"


def test_kitti_poses_with_timestamps_and_calib(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("0 1 0 0 0 0 1 0 0 0 0 1 0\n0.1 1 0 0 0 0 1 0 0 0 0 1 2\n")
    tr_file = tmp_path / "calib.txt"
    tr_file.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")
    tr = read_calib_tr(tr_file)
    plain, conj = read_poses(p), read_poses(p, calib_tr=tr)
    assert [t.translation.tolist() for t in plain] == [[0, 0, 0], [0, 0, 2]]
    # camera z forward is velodyne x forward: 2 m along the camera's z is 2 m along the scan's x
    np.testing.assert_allclose(conj[1].translation, [2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(conj[1].rotation, np.eye(3), atol=1e-12)


def test_csv_poses_by_name(tmp_path):
    p = tmp_path / "poses.csv"
    m = np.eye(4)
    m[0, 3] = 5
    p.write_text("name," + ",".join(f"m{i}" for i in range(16)) + "\n" + "b.ply," + ",".join(map(str, m.ravel())) + "\n"
                 + "a," + ",".join(map(str, np.eye(4).ravel())) + "\n")
    poses = read_poses(p)
    got = poses_for([tmp_path / "a.ply", tmp_path / "b.ply"], poses)
    assert [t.translation[0] for t in got] == [0, 5]
    with pytest.raises(ValidationError, match="no pose for scan c.ply"):
        poses_for([tmp_path / "c.ply"], poses)


@pytest.mark.parametrize("text, match", [
    ("1 0 0 0 0 1 0 0 0 0 1\n", "expected 12 numbers"),
    ("1 0 0 0 0 1 0 0 0 0 1 x\n", "no number"),
    ("2 0 0 0 0 2 0 0 0 0 2 0\n", "not orthonormal"),
    ("\n", "no pose"),
])
def test_bad_pose_files(tmp_path, text, match):
    p = tmp_path / "poses.txt"
    p.write_text(text)
    with pytest.raises((FileFormatError, ValidationError), match=match):
        read_poses(p)


def test_bad_calib_and_scan_folders(tmp_path):
    (tmp_path / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(FileFormatError, match="no 'Tr:' line"):
        read_calib_tr(tmp_path / "calib.txt")
    with pytest.raises(FileNotFoundError, match="SCANS_DIR"):
        list_scans(tmp_path / "none")
    with pytest.raises(ValidationError, match="holds no scan"):
        list_scans(tmp_path)
    (tmp_path / "a.ply").write_text("")
    (tmp_path / "b.las").write_text("")
    with pytest.raises(ValidationError, match="mixes scan formats"):
        list_scans(tmp_path)
    with pytest.raises(ValidationError, match="2 poses for 3 scans"):
        poses_for([tmp_path / "x.ply", tmp_path / "y.ply", tmp_path / "z.ply"], [Rigid3.identity()] * 2)


@pytest.fixture(scope="module")
def short_sequence(tmp_path_factory):
    seq = corridor_sequence(n_scans=5, azimuth_step_deg=0.8, seed=1)
    folder = tmp_path_factory.mktemp("seq")
    seq.write(folder)
    return seq, folder


def test_run_sequence_resumes_after_a_crash_to_the_same_map(short_sequence, tmp_path, monkeypatch):
    seq, folder = short_sequence
    scans = list_scans(folder)
    poses = poses_for(scans, read_poses(folder / "poses.txt"))
    full = run_sequence(scans, poses, tmp_path / "full", truth_field="truth_instance", progress=False)
    calls = {"n": 0}
    original = InstanceMap.add_scan

    def crashing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("killed")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(InstanceMap, "add_scan", crashing)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(scans, poses, tmp_path / "part", truth_field="truth_instance", progress=False)
    monkeypatch.setattr(InstanceMap, "add_scan", original)
    with pytest.raises(ValidationError, match="--resume"):
        run_sequence(scans, poses, tmp_path / "part", progress=False)
    again = run_sequence(scans, poses, tmp_path / "part", resume=True, truth_field="truth_instance", progress=False)
    assert again.resumed_from == 2
    np.testing.assert_array_equal(full.map.instance_ids, again.map.instance_ids)
    np.testing.assert_array_equal(full.map.points_in_world, again.map.points_in_world)
    np.testing.assert_array_equal(full.map.normals, again.map.normals)
    np.testing.assert_array_equal(full.truth, again.truth)
    drop = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert drop(full.reports) == drop(again.reports)
    assert (tmp_path / "full" / "instances.csv").read_text() == (tmp_path / "part" / "instances.csv").read_text()
    assert len(full.truth) == len(full.map) and set(np.unique(full.truth)) <= set(np.concatenate(seq.instance))
    with pytest.raises(ValidationError, match="another config"):
        run_sequence(scans, poses, tmp_path / "part", resume=True, config=IncrementalConfig(radius_m=0.4),
                     progress=False)


def test_online_labels_from_the_photo_at_each_pose(tmp_path):
    """The labels of a scan come from transferring a segmented photo taken at its pose."""
    cam = PinholeCamera(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5)
    scan_from_cam = Rigid3.from_matrix([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0]])  # camera looks along scan x
    cam_from_scan = scan_from_cam.inverse()
    left = np.zeros((30, 40), np.int32)
    left[:, :20] = 2  # image left = scan +y: class 2, right: class 1
    left[:, 20:] = 1
    rng = np.random.default_rng(0)
    wall_pts = np.column_stack([np.full(4000, 3.0), rng.uniform(-2, 2, 4000), rng.uniform(-1.5, 1.5, 4000)])
    labels = label_scan(wall_pts, None, camera=cam, cam_from_scan=cam_from_scan,
                        segmenter=PrecomputedSegmentations(ClassMap(("bg", "a", "b")), {"s0": left}), name="s0")
    seen = labels >= 0
    assert seen.mean() > 0.9
    assert (labels[seen & (wall_pts[:, 1] > 0.05)] == 2).all() and (labels[seen & (wall_pts[:, 1] < -0.05)] == 1).all()
    with pytest.warns(UserWarning, match="sees no point"):
        behind = label_scan(-wall_pts, None, camera=cam, cam_from_scan=cam_from_scan,
                            segmenter=PrecomputedSegmentations(ClassMap(("bg", "a", "b")), {"s0": left}), name="s0")
    assert (behind == -1).all()
    # a sequence labelled on the fly: one instance per photo class
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud
    for k in range(2):
        write_cloud(PointCloud(wall_pts - [0.3 * k, 0, 0], {"labels": np.zeros(4000, np.int32)}), tmp_path / f"s{k}.ply")
    poses = [Rigid3.from_euler_zyx(0, 0, 0, translation=[0.3 * k, 0, 0]) for k in range(2)]
    seg = PrecomputedSegmentations(ClassMap(("bg", "a", "b")), {"s0": left, "s1": left})
    res = run_sequence(list_scans(tmp_path), poses, tmp_path / "out",
                       labeller=photo_labeller(seg, cam, cam_from_scan, {"s0": None, "s1": None}), progress=False)
    inst = res.map.instances()
    assert sorted(inst["label"].tolist()) == [1, 2]


def test_semantickitti_frames_line_up_with_conjugated_poses(real_data):
    """SemanticKITTI poses are camera-0 poses: conjugated by Tr they register the velodyne
    frames; the median nearest-neighbour distance between consecutive frames is measured."""
    from scipy.spatial import cKDTree
    folder = real_data / KITTI
    tr = read_calib_tr(folder / "calib_Tr_seq00-02.txt")
    conj = read_poses(folder / "poses_01_first3.txt", calib_tr=tr)
    raw = read_poses(folder / "poses_01_first3.txt")
    points = [np.load(folder / f"kitti_01_points_{i:06d}.npy").astype(np.float64) for i in range(3)]

    def median_nn(poses):
        world = [t.apply(p) for t, p in zip(poses, points)]
        return [float(np.median(cKDTree(world[k]).query(world[k + 1][::7])[0])) for k in range(2)]

    aligned, identity, unconjugated = median_nn(conj), median_nn([Rigid3.identity()] * 3), median_nn(raw)
    # measured: 0.114 / 0.112 m registered, 0.149 / 0.185 m with identity poses, 0.95 m unconjugated
    assert all(a < 0.8 * i for a, i in zip(aligned, identity))
    assert all(a < 0.13 for a in aligned) and all(u > 0.5 for u in unconjugated)
    np.testing.assert_allclose(np.linalg.norm(conj[2].translation), 2.0, atol=0.05)  # ~1 m per frame, along x
    assert conj[2].translation[0] > 1.9


def test_semantickitti_frames_make_instances(real_data, tmp_path):
    """Through files and the CLI: .bin + .label (written by our KITTI writer), the sample's
    poses (with their timestamps) and calib; the instances are reported."""
    import csv

    from crossdomain.cli.main import main
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud

    folder = real_data / KITTI
    scans = tmp_path / "velodyne"
    scans.mkdir()
    for i in range(3):
        xyz = np.load(folder / f"kitti_01_points_{i:06d}.npy").astype(np.float64)
        labels = np.load(folder / f"kitti_01_labels_{i:06d}.npy").reshape(-1).astype(np.int32)
        write_cloud(PointCloud(xyz, {"labels": labels}), scans / f"{i:06d}.bin")
    out = tmp_path / "out"
    code = main(["incremental", str(scans), "--poses", str(folder / "poses_01_first3.txt"),
                 "--calib", str(folder / "calib_Tr_seq00-02.txt"), "--ignore-labels", "0", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    with (out / "instances.csv").open() as f:
        rows = list(csv.DictReader(f))
    by_class: dict[int, list[int]] = {}
    for r in rows:
        by_class.setdefault(int(r["class"]), []).append(int(r["points"]))
    from crossdomain.io.clouds import read_cloud
    mapped = read_cloud(out / "map.ply")
    assert set(by_class) == set(np.unique(mapped.fields["labels"]).tolist()) - {0} >= {9, 15, 17}
    assert (mapped.fields["instance"][mapped.fields["labels"] == 0] == -1).all()
    assert sum(sum(v) for v in by_class.values()) == int((mapped.fields["instance"] >= 0).sum())
    # the road (9) is one instance: its largest holds 99 % of its points
    assert max(by_class[9]) >= 0.99 * sum(by_class[9])
    with (out / "scans.csv").open() as f:
        reports = list(csv.DictReader(f))
    assert [int(r["points_in"]) for r in reports] == [90404, 90318, 90449]
    assert int(reports[1]["points_duplicate"]) > int(reports[1]["points_new"]) > 0
