"""Text clouds: column specs, headers, delimiters, PTS, geographic input, writing, bad rows."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.text import utm_crs


@pytest.mark.parametrize("sep", [" ", ",", "\t", ";", ", ", "  "])
def test_delimiters_are_sniffed(tmp_path, sep):
    (tmp_path / "a.txt").write_text(f"1{sep}2{sep}3{sep}0.5\n4{sep}5{sep}6{sep}0.25\n")
    cloud = read_cloud(tmp_path / "a.txt")
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]] and cloud.fields["intensity"].tolist() == [0.5, 0.25]


def test_column_spec_names_fields_and_skips_columns(tmp_path):
    (tmp_path / "a.xyz").write_text("9 1 2 3 200 100 0 5 0.75\n9 4 5 6 0 0 255 -1 0.5\n")
    cloud = read_cloud(tmp_path / "a.xyz", columns="_ x y z r g b class quality")
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert cloud.fields["colors"].tolist() == [[200, 100, 0], [0, 0, 255]]
    assert cloud.fields["labels"].dtype == np.int32 and cloud.fields["labels"].tolist() == [5, -1]
    assert cloud.fields["quality"].dtype == np.float64 and cloud.fields["quality"].tolist() == [0.75, 0.5]
    assert read_cloud(tmp_path / "a.xyz", columns=["_", "x", "y", "z", "r", "g", "b", "label", "q"]) \
        .fields["labels"].tolist() == [5, -1]


def test_header_lines_comments_and_skip_rows(tmp_path):
    (tmp_path / "cc.txt").write_text("//X,Y,Z,R,G,B,Intensity\n1,2,3,10,20,30,0.5\n")
    cloud = read_cloud(tmp_path / "cc.txt")
    assert cloud.fields["colors"].tolist() == [[10, 20, 30]] and cloud.fields["intensity"].tolist() == [0.5]
    (tmp_path / "b.csv").write_text("exported by some scanner\nversion 3\n# a comment\n\nx;y;z;nx;ny;nz\n"
                                    "1;2;3;0;0;1\n# another\n4;5;6;1;0;0\n")
    cloud = read_cloud(tmp_path / "b.csv", skip_rows=2)
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]] and cloud.fields["normals"].tolist() == [[0, 0, 1], [1, 0, 0]]


def test_pts_count_line_and_default_columns(tmp_path):
    (tmp_path / "a.pts").write_text("2\n1 2 3 -100 10 20 30\n4 5 6 2000 40 50 60\n")
    cloud = read_cloud(tmp_path / "a.pts")
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert cloud.fields["intensity"].tolist() == [-100, 2000] and cloud.fields["colors"].tolist() == [[10, 20, 30], [40, 50, 60]]
    written = write_cloud(cloud, tmp_path / "b.pts").read_text().splitlines()
    assert written == ["2", "1 2 3 -100 10 20 30", "4 5 6 2000 40 50 60"]


def test_unit_range_colours_are_scaled(tmp_path):
    (tmp_path / "a.xyz").write_text("0 0 0 1.0 0.5 0.0\n")
    assert read_cloud(tmp_path / "a.xyz").fields["colors"].tolist() == [[255, 128, 0]]


def test_lat_lon_alt_is_projected_to_the_utm_zone_of_the_data(tmp_path):
    import pyproj

    (tmp_path / "lane.csv").write_text("lat,lon,alt,intensity\n50.7000,7.1000,60.5,0.9\n50.7010,7.1000,60.7,0.1\n")
    cloud = read_cloud(tmp_path / "lane.csv")
    assert cloud.crs == "EPSG:32632"
    east, north = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(7.1, 50.7)
    np.testing.assert_allclose(cloud.xyz[0], [east, north, 60.5], rtol=0, atol=1e-6)
    geod = pyproj.Geod(ellps="WGS84")
    _, _, distance_m = geod.inv(7.1, 50.7, 7.1, 50.701)
    assert abs(np.linalg.norm(cloud.xyz[1, :2] - cloud.xyz[0, :2]) - distance_m) < 0.2  # UTM scale ~0.9996
    assert cloud.fields["intensity"].tolist() == pytest.approx([0.9, 0.1])
    got = read_cloud(tmp_path / "lane.csv", crs="EPSG:25832")
    assert got.crs == "EPSG:25832" and abs(got.xyz[0, 0] - east) < 2.0  # ETRS89 vs WGS 84: same zone 32


def test_southern_and_western_utm_zones():
    assert utm_crs(np.array([-70.6]), np.array([-33.4])) == "EPSG:32719"
    assert utm_crs(np.array([179.9]), np.array([0.0])) == "EPSG:32660"
    assert utm_crs(np.array([-180.0]), np.array([10.0])) == "EPSG:32601"


def test_written_header_and_crs_comment(tmp_path):
    cloud = PointCloud([[1.5, 2.0, 3.0]], {"colors": [[1, 2, 3]], "labels": [4], "uv": [[0.5, 0.25]]}, crs="EPSG:32632")
    lines = write_cloud(cloud, tmp_path / "a.csv").read_text().splitlines()
    assert lines[0].startswith("# crs: PROJCRS[") and "\n" not in lines[0]
    assert lines[1:] == ["x,y,z,r,g,b,label,uv_0,uv_1", "1.5,2,3,1,2,3,4,0.5,0.25"]
    got = read_cloud(tmp_path / "a.csv")
    assert got.fields["uv"].tolist() == [[0.5, 0.25]] and got.fields["labels"].tolist() == [4]


def test_bad_rows_are_format_errors(tmp_path):
    (tmp_path / "ragged.xyz").write_text("1 2 3\n4 5\n")
    with pytest.raises(FileFormatError, match="ragged.xyz: not a table of numbers.*number of columns changed"):
        read_cloud(tmp_path / "ragged.xyz")
    (tmp_path / "word.xyz").write_text("1 2 3\n4 five 6\n")
    with pytest.raises(FileFormatError, match="could not convert string 'five'"):
        read_cloud(tmp_path / "word.xyz")
    (tmp_path / "five.xyz").write_text("1 2 3 4 5\n")
    with pytest.raises(FileFormatError, match="5 columns and no header: give columns="):
        read_cloud(tmp_path / "five.xyz")
    with pytest.raises(FileFormatError, match="the file has 5"):
        read_cloud(tmp_path / "five.xyz", columns="x y z")
    with pytest.raises(ValidationError, match="expected x y z or lat lon alt"):
        read_cloud(tmp_path / "five.xyz", columns="a b c d e")
    (tmp_path / "swap.csv").write_text("lat,lon,alt\n7.1,150.7,1\n95.0,7.1,1\n")
    with pytest.raises(FileFormatError, match="swapped"):
        read_cloud(tmp_path / "swap.csv")


def test_header_only_file_is_an_empty_cloud_with_fields(tmp_path):
    (tmp_path / "e.csv").write_text("x,y,z,intensity,label\n")
    cloud = read_cloud(tmp_path / "e.csv")
    assert len(cloud) == 0 and set(cloud.fields) == {"intensity", "labels"}
    (tmp_path / "blank.xyz").write_text("")
    assert len(read_cloud(tmp_path / "blank.xyz")) == 0
