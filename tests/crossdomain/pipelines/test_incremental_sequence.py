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


def _kitti_bins(folder, scans):
    """The sample's three frames as .bin + .label (our KITTI writer) in ``scans``."""
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud
    scans.mkdir()
    for i in range(3):
        xyz = np.load(folder / f"kitti_01_points_{i:06d}.npy").astype(np.float64)
        labels = np.load(folder / f"kitti_01_labels_{i:06d}.npy").reshape(-1).astype(np.int32)
        write_cloud(PointCloud(xyz, {"labels": labels}), scans / f"{i:06d}.bin")
    return scans


def test_semantickitti_frames_make_instances(real_data, tmp_path):
    """Through files and the CLI: .bin + .label (written by our KITTI writer), the sample's
    poses (with their timestamps) and calib; the instances are reported."""
    import csv

    from crossdomain.cli.main import main

    folder = real_data / KITTI
    scans = _kitti_bins(folder, tmp_path / "velodyne")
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
    # registered: consecutive frames line up to ~0.07 m inside the 15 m crop
    assert all(float(r["align_residual_m"]) < 0.15 for r in reports[1:])


def test_semantickitti_cars_need_a_larger_crop_and_poses_need_calib(real_data, tmp_path, capsys):
    """Every car of the sample lies 27-50 m away: the default 15 m crop drops them and says so;
    with a 60 m crop they are mapped (one car of 639 points, no cloud of fragments). Without
    --calib the frames do not line up and the run says so."""
    import csv

    from crossdomain.cli.main import main
    from crossdomain.io.clouds import read_cloud

    folder = real_data / KITTI
    scans = _kitti_bins(folder, tmp_path / "velodyne")
    args = ["incremental", str(scans), "--poses", str(folder / "poses_01_first3.txt"), "--ignore-labels", "0",
            "--no-progress", "--no-report"]
    calib = ["--calib", str(folder / "calib_Tr_seq00-02.txt")]
    capsys.readouterr()
    assert main([*args, *calib, "--out", str(tmp_path / "o15")]) == 0
    err = capsys.readouterr().err
    assert "100 % of the 1,031 points labelled class 1 lie beyond the 15 m crop" in err and "line up" not in err
    assert "class 0 " not in err  # ignored
    (tmp_path / "crop60.yaml").write_text("crop_m: 60\n")
    assert main([*args, *calib, "--config", str(tmp_path / "crop60.yaml"), "--out", str(tmp_path / "o60")]) == 0
    with (tmp_path / "o60" / "instances.csv").open() as f:
        cars = sorted((int(r["points"]) for r in csv.DictReader(f) if r["class"] == "1"), reverse=True)
    mapped = read_cloud(tmp_path / "o60" / "map.ply")
    car = mapped.fields["labels"] == 1
    # measured: 3 car instances (639, 105, 21 points), 763 of the 904 car map points in them
    assert cars[0] > 600 and len(cars) <= 5 and min(cars) >= 20
    assert (mapped.fields["instance"][car] >= 0).mean() > 0.8
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "nocalib")]) == 0
    assert "2 of 2 scans do not line up" in capsys.readouterr().err


# --- scan order, pose checks, crop, empty maps (issue 30) ---------------------------------------

@pytest.fixture(scope="module")
def short_street():
    from crossdomain.synthetic.street import street_sequence
    return street_sequence(n_scans=12, length_m=40.0, n_boxes=12, touching_pairs=1, azimuth_step_deg=0.8, seed=5)


def _write_named(seq, folder, names, poses_text=None):
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud
    folder.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        write_cloud(PointCloud(seq.points_in_scan[k], {"labels": seq.labels[k], "truth_instance": seq.instance[k]}),
                    folder / name)
    text = poses_text or "".join(" ".join(f"{v:.9g}" for v in t.matrix()[:3].ravel()) + "\n"
                                 for t in seq.world_from_scan)
    (folder / "poses.txt").write_text(text)
    return folder


def test_scans_run_in_natural_order_with_their_poses(short_street, tmp_path):
    padded = _write_named(short_street, tmp_path / "padded", [f"{k:06d}.ply" for k in range(12)])
    unpadded = _write_named(short_street, tmp_path / "unpadded", [f"scan_{k + 1}.ply" for k in range(12)])
    numeric = _write_named(short_street, tmp_path / "numeric", [f"{k}.ply" for k in range(12)])
    assert [p.name for p in list_scans(unpadded)][:3] == ["scan_1.ply", "scan_2.ply", "scan_3.ply"]
    maps = []
    for folder in (padded, unpadded, numeric):
        scans = list_scans(folder)
        res = run_sequence(scans, poses_for(scans, read_poses(folder / "poses.txt")), tmp_path / f"out_{folder.name}",
                           progress=False)
        assert res.warnings == []
        maps.append(res.map)
    for other in maps[1:]:  # the same map: same points in the same order, same instances
        np.testing.assert_array_equal(maps[0].points_in_world, other.points_in_world)
        np.testing.assert_array_equal(maps[0].instance_ids, other.instance_ids)


@pytest.mark.parametrize("names, match", [
    (["a.ply", "b.ply"], "do not differ by one frame number"),
    (["scan_1.ply", "scan_01.ply"], "same number"),
    (["left_1.ply", "right_2.ply"], "do not differ by one frame number"),
    (["1.ply", "01.ply"], "same frame number"),
])
def test_names_that_cannot_be_matched_to_lines_are_refused(tmp_path, names, match):
    with pytest.raises(ValidationError, match=match):
        poses_for([tmp_path / n for n in names], [Rigid3.identity()] * len(names))


def test_ambiguous_names_are_one_line_at_the_command(short_street, tmp_path, capsys):
    from crossdomain.cli.main import main
    folder = _write_named(short_street, tmp_path / "s", ["a.ply", "b.ply"],
                          poses_text="1 0 0 0 0 1 0 0 0 0 1 0\n" * 2)
    assert main(["incremental", str(folder), "--poses", str(folder / "poses.txt"), "--out", str(tmp_path / "o"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "frame number" in err
    assert not (tmp_path / "o").exists()


def test_camera_poses_without_tr_warn(short_street, tmp_path):
    """Poses given as camera poses (x right, y down, z forward) are right only with --calib;
    without it the scans do not line up and the run says so."""
    tr = Rigid3.from_matrix([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]])  # velodyne -> camera axes
    cam_text = "".join(" ".join(f"{v:.9g}" for v in (tr @ t @ tr.inverse()).matrix()[:3].ravel()) + "\n"
                       for t in short_street.world_from_scan[:6])
    folder = _write_named(short_street, tmp_path / "s", [f"{k:06d}.ply" for k in range(6)], poses_text=cam_text)
    (folder / "calib.txt").write_text("Tr: " + " ".join(map(str, tr.matrix()[:3].ravel())) + "\n")
    scans = list_scans(folder)
    with pytest.warns(UserWarning, match="do not line up"):
        wrong = run_sequence(scans, poses_for(scans, read_poses(folder / "poses.txt")), tmp_path / "wrong",
                             progress=False)
    right = run_sequence(scans, poses_for(scans, read_poses(folder / "poses.txt", calib_tr=read_calib_tr(folder / "calib.txt"))),
                         tmp_path / "right", progress=False)
    assert right.warnings == [] and len(wrong.warnings) == 1 and "5 of 5 scans" in wrong.warnings[0]
    res_right = [float(r["align_residual_m"]) for r in right.reports[1:]]
    res_wrong = [float(r["align_residual_m"]) for r in wrong.reports[1:]]
    assert max(res_right) < 0.3 and min(res_wrong) > 0.5  # measured 0.17-0.2 m against 1.6-2.0 m


def test_identity_poses_of_a_turning_sensor_do_not_line_up():
    from crossdomain.pipelines.incremental.checks import ALIGN_WARN_M, alignment_residual
    from crossdomain.synthetic.street import street_sequence
    seq = street_sequence(n_scans=1, keep_share=1.0, azimuth_step_deg=1.0, seed=6)
    first = seq.world_from_scan[0]
    turned = first @ Rigid3.from_euler_zyx(np.radians(20.0), 0.0, 0.0)  # the sensor turns in place
    points_turned = turned.inverse().apply(first.apply(seq.points_in_scan[0]))
    right = alignment_residual(points_turned, turned, seq.points_in_scan[0], first)
    identity = alignment_residual(points_turned, Rigid3.identity(), seq.points_in_scan[0], Rigid3.identity())
    assert right < 1e-9 and identity > ALIGN_WARN_M


def test_crop_losses_are_counted_and_a_class_mostly_beyond_warns(short_street, tmp_path):
    folder = _write_named(short_street, tmp_path / "s", [f"{k:06d}.ply" for k in range(4)])
    scans = list_scans(folder)[:4]
    poses = poses_for(scans, read_poses(folder / "poses.txt"))
    with pytest.warns(UserWarning, match="labelled class 0 lie beyond the 4 m crop"):
        res = run_sequence(scans, poses, tmp_path / "o", config=IncrementalConfig(crop_m=4.0), progress=False)
    for r, k in zip(res.reports, range(4)):
        inside = (np.abs(short_street.points_in_scan[k]) <= 4.0).all(axis=1)
        assert int(r["points_beyond_crop"]) == int((~inside).sum())
        lost = {c: (b, n) for c, b, n in (item.replace(":", " ").replace("/", " ").split()
                                          for item in r["beyond_by_class"].split())}
        labels = short_street.labels[k]
        assert int(lost["0"][0]) == int(((labels == 0) & ~inside).sum())
    assert not any("class 0" in w for w in run_sequence(scans, poses, tmp_path / "o15", progress=False).warnings)


def test_empty_scan_among_others_and_an_empty_map(short_street, tmp_path, capsys):
    from crossdomain.cli.main import main
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import read_cloud, write_cloud
    folder = _write_named(short_street, tmp_path / "s", [f"{k:06d}.ply" for k in range(3)])
    write_cloud(PointCloud(np.zeros((0, 3)), {"labels": np.zeros(0, np.int32),
                                              "truth_instance": np.zeros(0, np.int32)}), folder / "000001.ply")
    assert main(["incremental", str(folder), "--poses", str(folder / "poses.txt"), "--out", str(tmp_path / "o"),
                 "--truth-field", "truth_instance", "--no-progress"]) == 0
    assert (tmp_path / "o" / "report.html").is_file()
    # a map that ends empty (every point beyond the crop): a valid empty map, said once
    far = tmp_path / "far"
    far.mkdir()
    for k in range(2):
        write_cloud(PointCloud(np.array([[40.0, 0, 0], [41, 0, 0]]), {"labels": np.ones(2, np.int32)}), far / f"{k}.ply")
    (far / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 2)
    capsys.readouterr()
    assert main(["incremental", str(far), "--poses", str(far / "poses.txt"), "--out", str(tmp_path / "e"),
                 "--no-progress"]) == 0
    io = capsys.readouterr()
    assert "the map is empty" in io.err and len(io.err.strip().splitlines()) == 1
    assert "0 map points (4 scan points beyond the 15 m crop)" in io.out
    assert len(read_cloud(tmp_path / "e" / "map.ply")) == 0
    assert (tmp_path / "e" / "instances.csv").read_text().count("\n") == 1  # the header
    assert not (tmp_path / "e" / "instances_top.png").exists() and not (tmp_path / "e" / "report.html").exists()
