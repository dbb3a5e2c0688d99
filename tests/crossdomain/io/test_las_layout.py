"""A LAS/LAZ file's layout survives every writer: a LAS 1.4 survey at 0.1 mm with its CRS as WKT
in an EVLR and standard GPS time, through ``read_cloud -> write_cloud``, ``las_template`` and the
streamed writer (``--tile-size``, streamed ``predict3d``)."""

from __future__ import annotations

import laspy
import numpy as np
import pyproj
import pytest
from laspy.vlrs.vlrlist import VLRList

from crossdomain.core import PointCloud
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.las_stream import stream_las_fields

CRS = pyproj.CRS.from_epsg(25832)


def survey_las(path, n=500, seed=0):
    """LAS 1.4 format 6 at 0.1 mm, a WKT CRS in an EVLR (none in the VLRs), standard (adjusted)
    GPS time, a VLR of another tool; points of a scan line on an irregular sampling."""
    rng = np.random.default_rng(seed)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.0001, 0.0001, 0.0001])
    header.offsets = np.array([350_000.0, 5_600_000.0, 0.0])
    header.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
    header.global_encoding.wkt = True
    header.vlrs.append(laspy.VLR(user_id="SurveyTool", record_id=7, description="project", record_data=b"bridge 12"))
    header.evlrs = VLRList([laspy.vlrs.known.WktCoordinateSystemVlr(CRS.to_wkt())])
    las = laspy.LasData(header)
    t = np.sort(rng.uniform(0, 60, n))
    las.x = 350_100 + 30 * np.cos(t / 9) + rng.normal(0, 0.003, n)
    las.y = 5_600_200 + 30 * np.sin(t / 9) + rng.normal(0, 0.003, n)
    las.z = 12 + 0.2 * np.sin(t) + rng.normal(0, 0.001, n)
    las.gps_time = 1.3e9 + t          # standard GPS time minus 1e9, not seconds of a week
    las.intensity = rng.integers(0, 4000, n).astype(np.uint16)
    las.write(str(path))
    return laspy.read(str(path))


def _assert_same_layout(original, path):
    out = laspy.read(str(path))
    np.testing.assert_array_equal(out.X, original.X)                      # not one point moved on the grid
    np.testing.assert_array_equal(out.Y, original.Y)
    np.testing.assert_array_equal(out.Z, original.Z)
    assert list(out.header.scales) == [0.0001] * 3 and list(out.header.offsets) == [350_000, 5_600_000, 0]
    assert out.header.point_format.id == 6 and str(out.header.version) == "1.4"
    assert out.header.global_encoding.gps_time_type == laspy.header.GpsTimeType.STANDARD
    np.testing.assert_array_equal(out.gps_time, original.gps_time)
    assert [type(v).__name__ for v in out.header.evlrs] == ["WktCoordinateSystemVlr"]
    assert not any(type(v).__name__ == "WktCoordinateSystemVlr" for v in out.header.vlrs)   # the CRS stays in the EVLR
    assert out.header.parse_crs() == CRS
    assert [bytes(v.record_data) for v in out.header.vlrs if v.user_id == "SurveyTool"] == [b"bridge 12"]
    return out


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_read_cloud_then_write_cloud_keeps_the_grid_evlrs_and_gps_time_type(tmp_path, ext):
    original = survey_las(tmp_path / "scan.las")
    cloud = read_cloud(tmp_path / "scan.las")
    assert cloud.file_layout.scales == (0.0001,) * 3
    cloud.set_field("labels", np.arange(len(cloud), dtype=np.int32) % 3)
    write_cloud(cloud[np.arange(len(cloud))], tmp_path / f"out.{ext}")       # a subset keeps the layout too
    out = _assert_same_layout(original, tmp_path / f"out.{ext}")
    assert out["labels"].tolist() == (np.arange(len(cloud)) % 3).tolist()


def test_a_given_scale_writes_a_new_grid(tmp_path):
    survey_las(tmp_path / "scan.las")
    cloud = read_cloud(tmp_path / "scan.las")
    write_cloud(cloud, tmp_path / "mm.las", scale_m=0.001)
    out = laspy.read(str(tmp_path / "mm.las"))
    assert list(out.header.scales) == [0.001] * 3 and out.header.parse_crs() == CRS


def test_las_template_keeps_the_evlrs_and_gps_time_type(tmp_path):
    original = survey_las(tmp_path / "scan.las")
    cloud = read_cloud(tmp_path / "scan.las")
    plain = PointCloud(cloud.xyz, cloud.fields, cloud.crs)                   # no layout of its own
    write_cloud(plain, tmp_path / "out.las", las_template=tmp_path / "scan.las")
    _assert_same_layout(original, tmp_path / "out.las")


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_the_streamed_writer_keeps_the_evlrs_and_gps_time_type(tmp_path, ext):
    original = survey_las(tmp_path / "scan.las")
    labels = np.arange(len(original.points), dtype=np.int32) % 4
    chunks = [{"labels": labels[i:i + 128]} for i in range(0, len(labels), 128)]
    stream_las_fields(tmp_path / "scan.las", tmp_path / f"out.{ext}", chunks, fields={"labels": "i4"}, chunk_points=128)
    out = _assert_same_layout(original, tmp_path / f"out.{ext}")
    assert out["labels"].tolist() == labels.tolist()
