"""LAS/LAZ: laspy interop both ways, classification through ClassMap, intensity and colour mapping,
CRS, value ranges, and files whose header does not match their data."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from crossdomain.core import ClassMap, PointCloud
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, write_cloud

CLASSES = ClassMap(("background", "ground", "building", "vegetation"), asprs_codes=(1, 2, 6, 5))


@pytest.mark.parametrize(("ext", "version", "fmt"), [(".las", "1.4", 7), (".laz", "1.4", 7), (".las", "1.3", 2),
                                                  (".laz", "1.2", 2)])
def test_laspy_reads_our_file(tmp_path, make_cloud, ext, version, fmt):
    import laspy

    cloud = make_cloud(30, utm=True, crs="EPSG:32632")
    path = write_cloud(cloud, tmp_path / f"a{ext}", class_map=CLASSES, las_version=version)
    las = laspy.read(str(path))
    assert las.header.point_format.id == fmt and str(las.header.version) == version
    assert las.header.point_count == 30 and list(las.header.scales) == [0.001] * 3
    np.testing.assert_array_equal(las.header.offsets, np.floor(cloud.xyz.min(axis=0)))
    np.testing.assert_allclose(np.column_stack([las.x, las.y, las.z]), cloud.xyz, rtol=0, atol=0.0005 + 1e-9)
    np.testing.assert_array_equal(las.classification, CLASSES.to_asprs(cloud.fields["labels"]))
    np.testing.assert_array_equal(las.red, cloud.fields["colors"][:, 0].astype(np.uint16) * 257)
    np.testing.assert_array_equal(las.labels, cloud.fields["labels"])
    np.testing.assert_array_equal(las.instance, cloud.fields["instance"])
    np.testing.assert_array_equal(las.confidence, cloud.fields["confidence"])
    np.testing.assert_array_equal(np.column_stack([las.NormalX, las.NormalY, las.NormalZ]), cloud.fields["normals"])
    assert las.header.parse_crs().to_epsg() == 32632


def test_we_read_a_laspy_file_with_16_bit_colour_classification_and_geotiff_crs(tmp_path):
    import laspy
    import pyproj

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets, header.scales = [350000, 5600000, 0], [0.01, 0.01, 0.01]
    header.add_crs(pyproj.CRS.from_epsg(25832))
    las = laspy.LasData(header)
    a = np.array
    las.x, las.y, las.z = a([350000.01, 350001.5, 350002.0]), a([5600000.0, 5600000.25, 5600003.0]), a([1.0, 2.0, 3.0])
    las.intensity = a([0, 1000, 65535])
    las.red, las.green, las.blue = a([65535, 0, 257]), a([0, 65535, 514]), a([32896, 0, 0])
    las.classification = a([2, 6, 7])
    las.gps_time = a([1.5, 2.5, 3.5])
    las.write(str(tmp_path / "ref.las"))

    cloud = read_cloud(tmp_path / "ref.las")
    np.testing.assert_allclose(cloud.xyz, [[350000.01, 5600000.0, 1.0], [350001.5, 5600000.25, 2.0],
                                           [350002.0, 5600003.0, 3.0]], rtol=0, atol=1e-9)
    assert cloud.fields["intensity"].tolist() == [0, 1000, 65535]
    assert cloud.fields["colors"].tolist() == [[255, 0, 128], [0, 255, 0], [1, 2, 0]]
    assert cloud.fields["classification"].tolist() == [2, 6, 7] and "labels" not in cloud.fields
    assert cloud.fields["gps_time"].tolist() == [1.5, 2.5, 3.5]
    assert "user_data" not in cloud.fields  # all-zero standard dimensions of other writers are left out
    assert pyproj.CRS.from_user_input(cloud.crs).to_epsg() == 25832
    labelled = read_cloud(tmp_path / "ref.las", class_map=CLASSES)
    assert labelled.fields["labels"].tolist() == [1, 2, -1]  # code 7 is not in the map


def test_classification_round_trip_through_the_class_map(tmp_path):
    cloud = PointCloud(np.zeros((5, 3)), {"labels": [-1, 0, 1, 2, 3]})
    path = write_cloud(cloud, tmp_path / "c.las", class_map=CLASSES)
    assert read_cloud(path, class_map=CLASSES).fields["labels"].tolist() == [-1, 0, 1, 2, 3]
    assert read_cloud(path).fields["labels"].tolist() == [-1, 0, 1, 2, 3]  # the labels extra dimension
    # without a class map, classification is 0 ('never classified') and labels still survive
    import laspy
    path = write_cloud(cloud, tmp_path / "d.las")
    assert np.asarray(laspy.read(str(path)).classification).tolist() == [0] * 5
    assert read_cloud(path).fields["labels"].tolist() == [-1, 0, 1, 2, 3]


def test_intensity_mapping(tmp_path):
    import laspy

    counts = PointCloud(np.zeros((3, 3)), {"intensity": [0, 1234, 65535]})
    las = laspy.read(str(write_cloud(counts, tmp_path / "a.las")))
    assert las.intensity.tolist() == [0, 1234, 65535] and "intensity_float32" not in las.point_format.dimension_names
    normalised = np.array([0.0, 0.1234567, 1.0], np.float32)
    path = write_cloud(PointCloud(np.zeros((3, 3)), {"intensity": normalised}), tmp_path / "b.las")
    las = laspy.read(str(path))
    assert las.intensity.tolist() == [0, round(0.1234567 * 65535), 65535]
    got = read_cloud(path).fields["intensity"]
    assert got.dtype == np.float32 and got.tolist() == normalised.tolist()
    odd = np.array([-3.5, 12.25, 70000.0], np.float32)
    path = write_cloud(PointCloud(np.zeros((3, 3)), {"intensity": odd}), tmp_path / "c.las")
    assert laspy.read(str(path)).intensity.tolist() == [0, 12, 65535]
    assert read_cloud(path).fields["intensity"].tolist() == odd.tolist()


def test_fields_named_after_standard_dimensions_go_there_range_checked(tmp_path):
    import laspy

    cloud = PointCloud(np.zeros((2, 3)), {"return_number": [1, 2], "gps_time": [10.5, 11.5],
                                          "point_source_id": np.array([7, 0], np.uint16)})
    path = write_cloud(cloud, tmp_path / "a.las", las_version="1.2")
    las = laspy.read(str(path))
    assert las.header.point_format.id == 1 and np.asarray(las.return_number).tolist() == [1, 2]
    assert las.point_source_id.tolist() == [7, 0] and list(las.point_format.extra_dimension_names) == []
    got = read_cloud(path)
    assert got.fields["gps_time"].tolist() == [10.5, 11.5] and got.fields["return_number"].tolist() == [1, 2]
    with pytest.raises(ValidationError, match="'return_number'.* stores 0..15, got 1..20"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"return_number": [1, 20]}), tmp_path / "b.las")
    with pytest.raises(ValidationError, match="'classification'.* stores 0..31, got 2..40"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"classification": [2, 40]}), tmp_path / "c.las", las_version="1.2")
    big = ClassMap(("bg", "bridge"), asprs_codes=(1, 64))
    with pytest.raises(ValidationError, match="stores 0..31, got 0..64"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"labels": [1, -1]}), tmp_path / "d.las", class_map=big, las_version="1.2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.las"]


def test_scale_and_extent(tmp_path, make_cloud):
    cloud = make_cloud(50, utm=True)
    got = read_cloud(write_cloud(PointCloud(cloud.xyz), tmp_path / "cm.las", scale_m=0.01))
    error = np.abs(got.xyz - cloud.xyz).max()
    assert 0.0005 < error <= 0.005 + 1e-9
    with pytest.raises(ValidationError, match="does not fit LAS int32"):
        write_cloud(PointCloud([[0.0, 0.0, 0.0], [3e6, 0.0, 0.0]]), tmp_path / "far.las")
    with pytest.raises(ValidationError, match="scale_m"):
        write_cloud(PointCloud([[0.0, 0.0, 0.0]]), tmp_path / "zero.las", scale_m=0)
    with pytest.raises(ValidationError, match="las_version"):
        write_cloud(PointCloud([[0.0, 0.0, 0.0]]), tmp_path / "v.las", las_version="1.1")


def test_crs_without_epsg_code_needs_las_1_4(tmp_path):
    import pyproj

    custom = pyproj.CRS.from_proj4("+proj=tmerc +lat_0=0 +lon_0=7.3 +k=1 +x_0=500000 +y_0=0 +ellps=GRS80 +units=m")
    cloud = PointCloud([[1.0, 2.0, 3.0]], crs=custom.to_wkt())
    got = read_cloud(write_cloud(cloud, tmp_path / "a.las"))
    assert pyproj.CRS.from_user_input(got.crs).equals(custom, ignore_axis_order=True)
    with pytest.raises(ValidationError, match="EPSG code"):
        write_cloud(cloud, tmp_path / "b.las", las_version="1.2")
    with pytest.raises(ValidationError, match="crs"):
        write_cloud(PointCloud([[1.0, 2.0, 3.0]]), tmp_path / "c.las", crs="not a crs")


@pytest.mark.parametrize("version", ["1.2", "1.4"])
def test_header_claiming_more_points_than_the_file_holds(tmp_path, make_cloud, version):
    path = write_cloud(make_cloud(20), tmp_path / "a.las", las_version=version)
    data = bytearray(path.read_bytes())
    struct.pack_into("<I", data, 107, 25)  # legacy uint32 count; LAS 1.4 also has a uint64 one
    if version == "1.4":
        struct.pack_into("<Q", data, 247, 25)
    (tmp_path / "more.las").write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match="more.las: header says 25 points, the file holds 20"):
        read_cloud(tmp_path / "more.las")


@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_truncated_file_is_a_format_error(tmp_path, make_cloud, ext):
    path = write_cloud(make_cloud(200), tmp_path / f"a{ext}")
    data = path.read_bytes()
    (tmp_path / f"cut{ext}").write_bytes(data[: len(data) - 37])
    with pytest.raises(FileFormatError, match=f"cut{ext}"):
        read_cloud(tmp_path / f"cut{ext}")
    (tmp_path / f"tiny{ext}").write_bytes(data[:100])
    with pytest.raises(FileFormatError, match="not a readable LAS/LAZ file"):
        read_cloud(tmp_path / f"tiny{ext}")


def test_long_extra_dimension_names_are_refused(tmp_path):
    with pytest.raises(ValidationError, match="at most 32 bytes"):
        write_cloud(PointCloud(np.zeros((1, 3)), {"a" * 33: [1.0]}), tmp_path / "a.las")
