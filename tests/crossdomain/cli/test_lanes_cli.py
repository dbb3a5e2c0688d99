"""``crossdomain lanes``: a user's run on rows of lat/lon/alt/intensity and on a LAS file, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core import PointCloud
from crossdomain.io import read_cloud, write_cloud
from crossdomain.synthetic.road import RoadConfig, make_road, write_road_rows


@pytest.fixture(scope="module")
def scene():
    return make_road(RoadConfig(n_markings=3, length_m=30.0, density_per_m2=100.0, seed=11))


def test_latlon_rows_end_to_end(scene, tmp_path, capsys):
    rows = write_road_rows(scene, tmp_path / "road.txt")
    # a header-less file named by --columns, as `crossdomain info --columns` reads it
    body = rows.read_text().split("\n", 1)[1]
    plain = tmp_path / "rows.txt"
    plain.write_text(body.replace(",", " "))
    out = tmp_path / "out"
    assert main(["lanes", str(plain), "--columns", "lat lon alt intensity", "--out", str(out), "--no-progress"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("3 lanes, ") and lines[0].endswith(
        " intensity 0-100 (auto), threshold " + lines[0].rsplit("threshold ", 1)[1])
    assert f" of {len(scene.cloud):,} points kept, " in lines[0] and lines[0].endswith(" (relative)")
    assert lines[1] == f"{out / 'report.html'}: report"
    assert sorted(p.name for p in out.iterdir()) == ["lanes.geojson", "lanes.json", "lanes_bev.png", "lanes_cloud.txt",
                                                     "lanes_config.yaml", "lanes_voxels.ply", "report.html", "run.json"]
    from crossdomain.report import report_data

    data = report_data(out)   # the voxels by lane and stage, the lanes table, the picture
    lane = np.frombuffer(__import__("base64").b64decode(data["points"]["attributes"]["lane"]["data"]), np.int32)
    assert set(np.unique(lane)) == {-1, 0, 1, 2} and data["classes"]["names"][2] == "lane marking"
    assert len(data["tables"][0]["rows"]) == 3 and data["pictures"][0]["file"] == "lanes_bev.png"
    doc = json.loads((out / "lanes.geojson").read_text())
    lon, lat = np.array(doc["features"][0]["geometry"]["coordinates"])[:, :2].T
    assert abs(lat.mean() - 50.7) < 1e-3 and abs(lon.mean() - 7.1) < 1e-3
    header = (out / "lanes_cloud.txt").read_text().split("\n", 1)[0]
    assert header == "lat lon alt intensity lane"
    table = np.loadtxt(out / "lanes_cloud.txt", skiprows=1)
    assert table.shape == (len(scene.cloud), 5) and set(np.unique(table[:, 4]).astype(int)) == {-1, 0, 1, 2}


def test_las_with_crs_and_options(scene, tmp_path, capsys):
    cloud = PointCloud(scene.cloud.xyz + [350000.0, 5600000.0, 100.0],
                       {"intensity": (scene.cloud.fields["intensity"] * 65535).astype(np.uint16)}, "EPSG:32632")
    path = write_cloud(cloud, tmp_path / "road.laz")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("road_tile_m: 0.0\ndirection: pca\n")
    out = tmp_path / "out"
    assert main(["lanes", str(path), "--out", str(out), "--config", str(cfg), "--intensity-threshold", "otsu",
                 "--no-progress"]) == 0
    assert capsys.readouterr().out.startswith("3 lanes, ")
    used = (out / "lanes_config.yaml").read_text()
    assert "road_tile_m: 0.0" in used and "direction: pca" in used and "intensity_threshold: otsu" in used
    report = json.loads((out / "lanes.json").read_text())
    assert report["intensity"]["full_scale"] == 65535.0 and report["intensity"]["full_scale_source"] == "auto"
    assert report["intensity"]["threshold_mode"] == "otsu"
    assert all(isinstance(r["reason"], str) and r["reason"] for r in report["rejected"])
    assert set(report["off_surface_bright_voxels"]) == {"above the local surface", "off the continuous surface"}
    doc = json.loads((out / "lanes.geojson").read_text())
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::32632"
    back = read_cloud(out / "lanes_cloud.laz")
    assert back.crs is not None and set(np.unique(back.fields["lane"])) == {-1, 0, 1, 2}


def test_zero_lanes_exit_zero_with_a_note(tmp_path, capsys):
    scene = make_road(RoadConfig(n_markings=3, length_m=20.0, paint=False, density_per_m2=100.0, seed=12))
    dim = PointCloud(scene.cloud.xyz, {"intensity": scene.cloud.fields["intensity"] * 0.5})  # all below 0.5
    path = write_cloud(dim, tmp_path / "bare.ply")
    out = tmp_path / "out"
    assert main(["lanes", str(path), "--out", str(out), "--no-progress", "--intensity-threshold", "0.5"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("0 lanes, ") and captured.out.splitlines()[0].endswith("threshold 0.5 (absolute)")
    assert captured.err.startswith("note: no road point above the intensity threshold 0.5")
    assert json.loads((out / "lanes.geojson").read_text()) == {"type": "FeatureCollection", "features": []}


@pytest.mark.parametrize("args, word", [(["--intensity-threshold", "2"], "intensity_threshold"),
                                        (["--direction", "radon"], "direction"),
                                        (["--voxel-size-m", "-1"], "voxel_size_m")])
def test_bad_options_are_one_line_exit_2(scene, tmp_path, capsys, args, word):
    path = write_cloud(scene.cloud, tmp_path / "road.ply")
    assert main(["lanes", str(path), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and word.replace("_", "-") in err.replace("_", "-")


def test_bad_inputs_are_one_line_exit_2(tmp_path, capsys):
    assert main(["lanes", str(tmp_path / "missing.ply"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.ply" in capsys.readouterr().err
    path = write_cloud(PointCloud(np.zeros((5, 3))), tmp_path / "bare.ply")
    assert main(["lanes", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "intensity" in capsys.readouterr().err
    assert main(["lanes", str(path)]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["csv", "ply"])
def test_empty_csv_and_zero_point_ply_give_an_empty_result_exit_0(tmp_path, capsys, kind):
    """A CSV with only its header and a PLY with 0 vertices used to stop with numpy's "cannot
    reshape array of size 0"."""
    if kind == "csv":
        path = tmp_path / "empty.csv"
        path.write_text("lat,lon,alt,intensity\n")
    else:
        path = write_cloud(PointCloud(np.zeros((0, 3)), {"intensity": np.zeros(0, np.float32)}), tmp_path / "empty.ply")
    out = tmp_path / "out"
    assert main(["lanes", str(path), "--out", str(out), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("0 lanes, 0 of 0 points kept")
    assert captured.err.strip() == "note: the cloud has no points"
    assert json.loads((out / "lanes.geojson").read_text()) == {"type": "FeatureCollection", "features": []}
    doc = json.loads((out / "lanes.json").read_text())
    assert doc["count"] == 0 and doc["points"]["input"] == 0 and doc["lanes"] == []
