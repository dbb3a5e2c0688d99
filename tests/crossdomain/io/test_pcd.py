"""PCD: Open3D interop both ways, PCL-style headers, empty clouds, NaN points, truncated files."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.pcd import read_pcd_header


def test_open3d_reads_our_file(tmp_path, make_cloud):
    import open3d as o3d

    cloud = make_cloud(25)  # float32 coordinates: the legacy reader only reads those
    path = write_cloud(cloud, tmp_path / "a.pcd")
    legacy = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(np.asarray(legacy.points), cloud.xyz)
    np.testing.assert_array_equal(np.asarray(legacy.normals), cloud.fields["normals"])
    cloud = make_cloud(25, utm=True)
    path = write_cloud(cloud, tmp_path / "utm.pcd")
    tensor = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(tensor.point["positions"].numpy(), cloud.xyz)
    np.testing.assert_array_equal(tensor.point["label"].numpy().ravel(), cloud.fields["labels"])
    np.testing.assert_array_equal(tensor.point["intensity"].numpy().ravel(), cloud.fields["intensity"])
    np.testing.assert_array_equal(tensor.point["colors"].numpy(), cloud.fields["colors"])
    header = read_pcd_header(path)
    assert header.fields[:6] == ("x", "y", "z", "normal_x", "normal_y", "normal_z") and "label" in header.fields


def test_survey_coordinates_with_normals_stay_readable(tmp_path, make_cloud):
    # Open3D writes normals of another dtype than the coordinates into a file it cannot read back.
    cloud = make_cloud(10, utm=True)
    cloud = PointCloud(cloud.xyz, {"normals": cloud.fields["normals"]})
    got = read_cloud(write_cloud(cloud, tmp_path / "n.pcd"))
    np.testing.assert_array_equal(got.xyz, cloud.xyz)
    assert got.fields["normals"].dtype == np.float32
    np.testing.assert_array_equal(got.fields["normals"], cloud.fields["normals"])


@pytest.mark.parametrize("compressed", [False, True])
def test_we_read_open3d_files(tmp_path, compressed):
    import open3d as o3d

    rng = np.random.default_rng(2)
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(rng.random((6, 3)).astype(np.float32)))
    pc.point.intensity = o3d.core.Tensor(rng.random((6, 1)).astype(np.float32))
    pc.point.curvature = o3d.core.Tensor(rng.random((6, 1)).astype(np.float32))
    pc.point.colors = o3d.core.Tensor(rng.integers(0, 256, (6, 3)).astype(np.uint8))
    o3d.t.io.write_point_cloud(str(tmp_path / "o.pcd"), pc, compressed=compressed)
    cloud = read_cloud(tmp_path / "o.pcd")
    np.testing.assert_array_equal(cloud.xyz, pc.point.positions.numpy())
    np.testing.assert_array_equal(cloud.fields["intensity"], pc.point.intensity.numpy().ravel())
    np.testing.assert_array_equal(cloud.fields["curvature"], pc.point.curvature.numpy().ravel())
    np.testing.assert_array_equal(cloud.fields["colors"], pc.point.colors.numpy())


_PCL_HEADER = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity label\n"
               "SIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
               "POINTS {n}\nDATA ascii\n")


def test_reads_a_pcl_style_ascii_file(tmp_path):
    (tmp_path / "pcl.pcd").write_text(_PCL_HEADER.format(n=2) + "1 2 3 0.5 7\n4 5 6 0.25 1\n")
    cloud = read_cloud(tmp_path / "pcl.pcd")
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert cloud.fields["labels"].dtype == np.int32 and cloud.fields["labels"].tolist() == [7, 1]
    assert cloud.fields["intensity"].tolist() == [0.5, 0.25]


def test_an_empty_pcl_file_keeps_its_fields(tmp_path):
    (tmp_path / "e.pcd").write_text(_PCL_HEADER.format(n=0))
    cloud = read_cloud(tmp_path / "e.pcd")
    assert len(cloud) == 0 and set(cloud.fields) == {"intensity", "labels"}
    assert cloud.fields["labels"].dtype == np.int32


def test_nan_points_of_an_organised_cloud_are_dropped_with_a_warning(tmp_path):
    (tmp_path / "nan.pcd").write_text(_PCL_HEADER.format(n=3) + "1 2 3 0.5 7\nnan nan nan 0 0\n4 5 6 0.25 1\n")
    with pytest.warns(UserWarning, match="dropped 1 of 3 points"):
        cloud = read_cloud(tmp_path / "nan.pcd")
    assert cloud.xyz.tolist() == [[1, 2, 3], [4, 5, 6]] and cloud.fields["labels"].tolist() == [7, 1]


def test_truncated_binary_file_names_both_sizes(tmp_path, make_cloud):
    path = write_cloud(make_cloud(10), tmp_path / "a.pcd")
    data = path.read_bytes()
    (tmp_path / "cut.pcd").write_bytes(data[:-5])
    header = read_pcd_header(path)
    row = sum(np.dtype(d).itemsize for d in header.dtypes)
    with pytest.raises(FileFormatError, match=f"header says 10 points \\({10 * row} bytes of binary data\\), "
                                              f"the file holds {10 * row - 5} bytes"):
        read_cloud(tmp_path / "cut.pcd")


def test_bad_headers_are_format_errors(tmp_path):
    (tmp_path / "junk.pcd").write_text("hello\nworld\n")
    with pytest.raises(FileFormatError, match="not a PCD file"):
        read_cloud(tmp_path / "junk.pcd")
    (tmp_path / "size.pcd").write_text(_PCL_HEADER.format(n=1).replace("SIZE 4 4 4 4 4", "SIZE 4 4 4 4 3") + "1 2 3 4 5\n")
    with pytest.raises(FileFormatError, match="invalid POINTS/WIDTH/SIZE/TYPE/COUNT"):
        read_cloud(tmp_path / "size.pcd")
    (tmp_path / "ascii.pcd").write_text(_PCL_HEADER.format(n=3) + "1 2 3 4 5\n")
    with pytest.raises(FileFormatError, match="header says 3 points, the file holds 1 data lines"):
        read_cloud(tmp_path / "ascii.pcd")


def test_field_names_that_clash_with_pcd_columns_are_refused(tmp_path):
    with pytest.raises(ValidationError, match="'rgb'"):
        write_cloud(PointCloud(np.zeros((1, 3)), {"rgb": [1.0]}), tmp_path / "a.pcd")
    assert not list(tmp_path.iterdir())
