"""``crossdomain info``: text and JSON summaries, and one stderr line with exit 2 on bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core import PointCloud
from crossdomain.io import read_cloud, write_cloud


@pytest.fixture
def las_file(tmp_path):
    cloud = PointCloud([[350000.0, 5600000.0, 10.0], [350010.5, 5600020.25, 12.0], [350005.0, 5600001.0, 11.0]],
                       {"intensity": [1, 2, 3], "labels": [0, 1, 1], "colors": [[1, 2, 3]] * 3}, crs="EPSG:32632")
    return write_cloud(cloud, tmp_path / "survey.laz")


def test_text_summary(las_file, capsys):
    assert main(["info", str(las_file)]) == 0
    out = capsys.readouterr().out
    assert "points: 3\n" in out
    assert "  intensity  float32\n" in out and "  colors     uint8[3]\n" in out and "  labels     int32\n" in out
    assert "bounds: min 350000.000 5600000.000 10.000\n        max 350010.500 5600020.250 12.000\n" in out
    assert "crs:    EPSG:32632 (WGS 84 / UTM zone 32N)" in out


def test_json_summary_is_one_object(las_file, capsys):
    assert main(["info", "--json", str(las_file)]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out)
    assert out.count("\n") == 1 and set(summary) == {"points", "fields", "bounds", "crs"}
    assert summary["points"] == 3
    assert summary["fields"] == {"intensity": "float32", "colors": "uint8[3]", "labels": "int32"}
    assert summary["bounds"] == [[350000.0, 5600000.0, 10.0], [350010.5, 5600020.25, 12.0]]
    assert summary["crs"] == "EPSG:32632"


def test_empty_cloud_and_no_crs(tmp_path, capsys):
    path = write_cloud(PointCloud(np.zeros((0, 3)), {"labels": np.zeros(0)}), tmp_path / "e.ply")
    assert main(["info", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out) == {"points": 0, "fields": {"labels": "int32"}, "bounds": None, "crs": None}
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "bounds: none (no points)" in out and "crs:    none" in out


def test_columns_for_text_files(tmp_path, capsys):
    (tmp_path / "rows.txt").write_text("1 2 3 7 0.5\n4 5 6 8 0.25\n")
    assert main(["info", str(tmp_path / "rows.txt")]) == 2
    assert "give --columns (e.g." in capsys.readouterr().err
    assert main(["info", "--json", "--columns", "x y z label intensity", str(tmp_path / "rows.txt")]) == 0
    assert json.loads(capsys.readouterr().out)["fields"] == {"labels": "int32", "intensity": "float32"}
    (tmp_path / "geo.csv").write_text("lat,lon,alt\n-33.4,-70.6,500\n")
    assert main(["info", "--json", str(tmp_path / "geo.csv")]) == 0
    assert json.loads(capsys.readouterr().out)["crs"] == "EPSG:32719"


def test_json_bounds_at_the_files_precision(tmp_path, capsys):
    xyz = np.array([[-0.227, 1.1, 2.3], [0.3, 4.7, -5.9]])
    write_cloud(PointCloud(xyz), tmp_path / "a.las", scale_m=0.001)
    write_cloud(PointCloud(xyz.astype(np.float32).astype(np.float64)), tmp_path / "a.ply")
    write_cloud(PointCloud(xyz + 1e-9), tmp_path / "b.ply")  # float64 in the file: kept as is
    for name, expected in (("a.las", [[-0.227, 1.1, -5.9], [0.3, 4.7, 2.3]]), ("a.ply", [[-0.227, 1.1, -5.9], [0.3, 4.7, 2.3]]),
                           ("b.ply", (xyz + 1e-9).min(axis=0).tolist())):
        assert main(["info", "--json", str(tmp_path / name)]) == 0
        bounds = json.loads(capsys.readouterr().out)["bounds"]
        assert (bounds if name != "b.ply" else bounds[0]) == expected, name


def _bad_files(tmp_path, las_file):
    data = las_file.read_bytes()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) - 20])
    (tmp_path / "junk.ply").write_text("not a ply\n")
    (tmp_path / "junk.e57").write_bytes(b"\x00" * 2048)
    (tmp_path / "cut.pcd").write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 5\n"
                                      "HEIGHT 1\nPOINTS 5\nDATA ascii\n1 2 3\n")
    (tmp_path / "cut.bin").write_bytes(b"\x00" * 10)
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    return ["cut.laz", "junk.ply", "junk.e57", "cut.pcd", "cut.bin", "a.obj", "missing.las"]


def test_bad_files_give_one_stderr_line_and_exit_2(tmp_path, las_file, capsys):
    for name in _bad_files(tmp_path, las_file):
        assert main(["info", str(tmp_path / name)]) == 2, name
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1, (name, captured.err)
        assert captured.err.startswith("crossdomain: error: ") and name in captured.err


def test_bad_files_print_nothing_else_even_from_native_libraries(tmp_path, las_file):
    import subprocess
    import sys

    names = _bad_files(tmp_path, las_file)
    code = ("import sys; from crossdomain.cli.main import main; "
            "sys.exit(max(main(['info', p]) for p in sys.argv[1:]))")
    run = subprocess.run([sys.executable, "-c", code, *[str(tmp_path / n) for n in names]],
                         capture_output=True, text=True)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == len(names), run.stderr


def test_real_fragment(real_data, capsys):
    assert main(["info", "--json", str(real_data / "open3d_rgbd_testdata" / "fragment.pcd")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 113_662
    assert summary["fields"] == {"colors": "uint8[3]", "normals": "float32[3]", "curvature": "float32"}
    assert summary["crs"] is None


def test_a_colmap_model_folder_is_what_its_points3d_file_points_to(tmp_path, capsys):
    from crossdomain.synthetic.occlusion import sfm_spheres_scene, write_colmap_model

    folder = write_colmap_model(sfm_spheres_scene(200, views=3), tmp_path / "sparse" / "0")
    assert main(["info", str(folder / "points3D.bin")]) == 2
    assert f"give the model folder {folder}" in capsys.readouterr().err
    assert main(["info", str(folder), "--json"]) == 0           # the folder it points to is read
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == len(read_cloud(folder)) > 100 and {"colors", "track_length"} <= set(summary["fields"])


def test_a_header_only_lat_lon_csv_has_no_crs(tmp_path, capsys):
    (tmp_path / "road.csv").write_text("lat,lon,alt,intensity\n")
    assert main(["info", str(tmp_path / "road.csv"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 0 and summary["crs"] is None       # no UTM zone for no positions


def test_an_organised_pcd_says_what_it_dropped_in_one_warning_line(tmp_path, capsys):
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 2\n"
              "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n")
    rows = ["0 0 1", "nan nan nan", "1 0 1", "0 1 1", "1 1 1", "nan nan nan"]
    (tmp_path / "organised.pcd").write_text(header + "\n".join(rows) + "\n")
    assert main(["info", str(tmp_path / "organised.pcd")]) == 0
    io = capsys.readouterr()
    assert "points: 4" in io.out
    assert io.err.splitlines() == [f"crossdomain: warning: {tmp_path / 'organised.pcd'}: dropped 2 of 6 points with NaN "
                                   "or inf coordinates (missing returns of an organised cloud)"]
