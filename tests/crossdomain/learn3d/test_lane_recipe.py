"""The learned lane segmenter's recipe on a real ``crossdomain lanes`` output: its ``lane`` field
(-1 off lane) is the training label, marking / not marking, and the model reads intensity."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.io import read_cloud, write_cloud  # noqa: E402
from crossdomain.learn3d.weights import load_model  # noqa: E402
from crossdomain.synthetic.road import RoadConfig, make_road  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_train3d_learns_from_the_lanes_pipelines_output(tmp_path, capsys):
    scene = make_road(RoadConfig(n_markings=3, length_m=20.0, density_per_m2=60.0, clutter=False, seed=11))
    write_cloud(scene.cloud, tmp_path / "road.ply")
    assert main(["lanes", str(tmp_path / "road.ply"), "--out", str(tmp_path / "lanes"), "--no-progress"]) == 0
    lanes = read_cloud(tmp_path / "lanes" / "lanes_cloud.ply")
    on_lane = lanes.fields["lane"] >= 0
    assert on_lane.any() and (~on_lane).any()
    # the pipeline's labels are paint: most points it puts on a lane are painted in the truth
    assert (scene.marking[on_lane] >= 0).mean() > 0.7

    capsys.readouterr()
    assert main(["train3d", str(tmp_path / "lanes" / "lanes_cloud.ply"), "--label-field", "lane", "--binary",
                 "--classes", "road,marking", "--features", "intensity", "--arch", "pointnet",
                 "--out", str(tmp_path / "lanes3d.pt"), "--epochs", "1", "--steps-per-epoch", "2", "--width", "0.125",
                 "--points", "64", "--block-size", "4", "--batch-size", "2", "--no-progress"]) == 0, capsys.readouterr().err
    history = json.loads((tmp_path / "lanes3d.history.json").read_text())
    assert history["labelled_points"] == len(lanes)          # every point labelled: -1 is 'road', not 'unknown'
    assert history["config"]["label_field"] == "lane" and history["config"]["binary_labels"] is True
    net, info = load_model(tmp_path / "lanes3d.pt")
    assert info.class_map.names == ("road", "marking") and info.arch == "pointnet"
    assert [f.name for f in info.features] == ["intensity"]
    # without --binary the lane ids would be classes and -1 unlabelled: refused as 3 lanes != 2 classes
    code = main(["train3d", str(tmp_path / "lanes" / "lanes_cloud.ply"), "--label-field", "lane",
                 "--classes", "road,marking", "--out", str(tmp_path / "x.pt"), "--no-progress"])
    assert code == 2 and "label 2 outside the 2 classes" in capsys.readouterr().err
    assert np.unique(lanes.fields["lane"]).tolist() == [-1, 0, 1, 2]
