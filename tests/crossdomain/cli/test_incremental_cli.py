"""``crossdomain incremental``: outputs, bad input, and --resume after killing the command."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.io.clouds import read_cloud
from crossdomain.synthetic.corridor import corridor_sequence


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scans")
    corridor_sequence(n_scans=8, azimuth_step_deg=0.8, seed=2).write(folder)
    return folder


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_outputs_and_scores(scans, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["incremental", str(scans), "--poses", str(scans / "poses.txt"), "--out", str(out),
                 "--truth-field", "truth_instance", "--no-progress"]) == 0
    line = capsys.readouterr().out
    assert "8 scans" in line and "NMI" in line
    cloud = read_cloud(out / "map.ply")
    assert {"labels", "instance"} <= set(cloud.fields)
    instances = _rows(out / "instances.csv")
    assert list(instances[0]) == ["id", "class", "points", "min_x", "min_y", "min_z", "max_x", "max_y", "max_z",
                                  "first_scan", "last_scan"]
    ids, counts = np.unique(cloud.fields["instance"][cloud.fields["instance"] >= 0], return_counts=True)
    assert {int(r["id"]): int(r["points"]) for r in instances} == dict(zip(ids.tolist(), counts.tolist()))
    for r in instances:  # bounding boxes hold their points
        pts = cloud.xyz[cloud.fields["instance"] == int(r["id"])]
        assert (pts.min(axis=0) >= [float(r[k]) - 1e-4 for k in ("min_x", "min_y", "min_z")]).all()
        assert (pts.max(axis=0) <= [float(r[k]) + 1e-4 for k in ("max_x", "max_y", "max_z")]).all()
    reports = _rows(out / "scans.csv")
    assert [int(r["scan"]) for r in reports] == list(range(8))
    assert sum(int(r["points_new"]) for r in reports) == len(cloud)
    import json
    scores = json.loads((out / "metrics.json").read_text())
    assert scores["nmi"] > 0.85 and set(scores) >= {"nmi", "ami", "ari", "v_measure", "instances_per_object",
                                                     "small_share", "unassigned_share", "per_class"}
    # the same points as the library: every map point with a truth, points without an instance
    # as singletons (the command used to leave them out)
    from crossdomain.metrics import clustering_scores
    from crossdomain.pipelines.incremental.sequence import list_scans, poses_for, read_poses, run_sequence
    lib = run_sequence(list_scans(scans), poses_for(list_scans(scans), read_poses(scans / "poses.txt")),
                       tmp_path / "lib", truth_field="truth_instance", progress=False)
    assert (lib.map.instance_ids < 0).any()
    assert scores["nmi"] == pytest.approx(clustering_scores(lib.map.instance_ids, lib.truth)["nmi"], abs=1e-12)
    assert scores["points"] == len(cloud) and scores["unassigned_share"] == pytest.approx(
        float((cloud.fields["instance"] < 0).mean()))
    assert "instances per object" in line and "% of points in instances under 5 points" in line
    # the report shows the map by instance, with the instances and scans tables
    from crossdomain.report import report_data

    data = report_data(out)
    assert (out / "report.html").is_file() and data["points"]["total"] == len(cloud)
    assert (out / "instances_top.png").is_file()
    assert "instance" in data["points"]["attributes"]
    assert [t["title"].split(" ")[0] for t in data["tables"]] == ["Instances", "Scans", "Over-segmentation"]
    assert len(data["tables"][1]["rows"]) == 8


@pytest.mark.parametrize("extra, message", [
    (["--poses", "nope.txt"], "--poses: nope.txt: no such file"),
    (["--poses", "{scans}/poses.txt", "--ignore-labels", "a,b"], "--ignore-labels"),
    (["--poses", "{scans}/poses.txt", "--calib", "{scans}/poses.txt"], "no 'Tr:' line"),
])
def test_bad_input_is_one_line_and_exit_2(scans, tmp_path, capsys, extra, message):
    args = [a.format(scans=scans) for a in extra]
    assert main(["incremental", str(scans), *args, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_scans_without_labels_are_refused(tmp_path, capsys):
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud
    write_cloud(PointCloud(np.zeros((3, 3))), tmp_path / "a.ply")
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    assert main(["incremental", str(tmp_path), "--poses", str(tmp_path / "poses.txt"), "--out",
                 str(tmp_path / "o"), "--no-progress"]) == 2
    assert "no 'labels' field" in capsys.readouterr().err


def test_resume_after_killing_the_command_gives_the_uninterrupted_map(scans, tmp_path):
    args = [str(scans), "--poses", str(scans / "poses.txt"), "--no-progress"]
    assert main(["incremental", *args, "--out", str(tmp_path / "full")]) == 0
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[3]))
    cmd = [sys.executable, "-m", "crossdomain.cli.main", "incremental", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    head = out / "state" / "scan_000002.npz"
    deadline = time.monotonic() + 300
    while not head.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "map.ply").exists()  # killed mid-sequence
    assert main(["incremental", *args, "--out", str(out), "--resume"]) == 0
    full, resumed = read_cloud(tmp_path / "full" / "map.ply"), read_cloud(out / "map.ply")
    np.testing.assert_array_equal(full.xyz, resumed.xyz)
    np.testing.assert_array_equal(full.fields["instance"], resumed.fields["instance"])
    np.testing.assert_array_equal(full.fields["labels"], resumed.fields["labels"])
    assert (tmp_path / "full" / "instances.csv").read_text() == (out / "instances.csv").read_text()
    drop = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert drop(_rows(tmp_path / "full" / "scans.csv")) == drop(_rows(out / "scans.csv"))


def test_online_labelling_from_photos_with_a_segmenter_spec(tmp_path, capsys):
    """Scans without labels, a photo per scan and a mask folder (masks:DIR): the classes of the
    map come from the photos."""
    import json

    from crossdomain.core.camera import PinholeCamera
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.core.rigid import Rigid3
    from crossdomain.io.cameras import write_camera
    from crossdomain.io.clouds import write_cloud
    from crossdomain.io.images import write_image, write_mask

    cam = PinholeCamera(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5)
    write_camera(tmp_path / "cam.json", cam)
    cam_from_scan = Rigid3.from_matrix([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0]]).inverse()  # looks along x
    (tmp_path / "mount.json").write_text(json.dumps(cam_from_scan.to_dict()))
    mask = np.ones((30, 40), np.int32)
    mask[:, :20] = 2  # left of the photo (scan +y): class 2
    rng = np.random.default_rng(1)
    wall_pts = np.column_stack([np.full(3000, 3.0), rng.uniform(-2, 2, 3000), rng.uniform(-1.4, 1.4, 3000)])
    for folder in ("scans", "photos", "masks"):
        (tmp_path / folder).mkdir()
    for k in range(2):
        write_cloud(PointCloud(wall_pts - [0.2 * k, 0, 0]), tmp_path / "scans" / f"{k:06d}.ply")
        write_image(tmp_path / "photos" / f"{k:06d}.png", np.zeros((30, 40, 3), np.uint8))
        write_mask(tmp_path / "masks" / f"{k:06d}.png", mask)
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.2 0 1 0 0 0 0 1 0\n")
    out = tmp_path / "out"
    base = ["incremental", str(tmp_path / "scans"), "--poses", str(tmp_path / "poses.txt"), "--out", str(out),
            "--no-progress"]
    assert main([*base, "--segmenter", "masks:" + str(tmp_path / "masks"), "--classes", "background,a,b",
                 "--photos", str(tmp_path / "photos"), "--camera", str(tmp_path / "cam.json"),
                 "--cam-from-scan", str(tmp_path / "mount.json")]) == 0
    cloud = read_cloud(out / "map.ply")
    labels, y = cloud.fields["labels"], cloud.xyz[:, 1]
    assert (labels[y > 0.1] == 2).all() and (labels[y < -0.1] == 1).all()
    assert sorted(int(r["class"]) for r in _rows(out / "instances.csv")) == [1, 2]
    capsys.readouterr()
    assert main([*base, "--segmenter", "masks:x"]) == 2
    assert "online labelling also needs --photos, --camera, --cam-from-scan" in capsys.readouterr().err
    assert main([*base, "--photos", str(tmp_path)]) == 2
    assert "only used with --segmenter" in capsys.readouterr().err


def test_papers_rule_through_config(scans, tmp_path, capsys):
    """--config join_rule: paper runs Algorithm 1 as written: no smoothing, no merge."""
    (tmp_path / "paper.yaml").write_text("join_rule: paper\n")
    assert main(["incremental", str(scans), "--poses", str(scans / "poses.txt"), "--out", str(tmp_path / "p"),
                 "--config", str(tmp_path / "paper.yaml"), "--no-progress", "--no-report"]) == 0
    assert all(r["merges"] == "" for r in _rows(tmp_path / "p" / "scans.csv"))
    cloud = read_cloud(tmp_path / "p" / "map.ply")
    assert (cloud.fields["classes"] == cloud.fields["labels"]).all() and (cloud.fields["instance"] >= 0).all()
    (tmp_path / "bad.yaml").write_text("join_rule: greedy\n")
    capsys.readouterr()
    assert main(["incremental", str(scans), "--poses", str(scans / "poses.txt"), "--out", str(tmp_path / "b"),
                 "--config", str(tmp_path / "bad.yaml"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "join_rule" in err and len(err.splitlines()) == 1
