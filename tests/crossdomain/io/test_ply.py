"""PLY: CloudCompare's scalar-field names, double coordinates, Open3D/plyfile interop, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.ply import read_ply, write_ply


def _write_raw(path, dtype, rows, *, text=False, byte_order="<", comments=()):
    import plyfile

    table = np.array(rows, dtype=dtype)
    plyfile.PlyData([plyfile.PlyElement.describe(table, "vertex")], text=text, byte_order=byte_order,
                    comments=list(comments)).write(str(path))


def test_reads_a_cloudcompare_style_file(tmp_path):
    path = tmp_path / "cc.ply"
    dtype = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
             ("nx", "f4"), ("ny", "f4"), ("nz", "f4"), ("scalar_Intensity", "f4"), ("scalar_label", "f4"),
             ("scalar_Scalar_field", "f4")]
    _write_raw(path, dtype, [(0, 1, 2, 10, 20, 30, 0, 0, 1, 0.25, 3, 7.5), (3, 4, 5, 40, 50, 60, 1, 0, 0, 0.5, 0, -1)],
               comments=["Author: CloudCompare (TM)"])
    cloud = read_cloud(path)
    assert set(cloud.fields) == {"colors", "normals", "intensity", "labels", "Scalar_field"}
    assert cloud.fields["labels"].dtype == np.int32 and cloud.fields["labels"].tolist() == [3, 0]
    assert cloud.fields["intensity"].tolist() == [0.25, 0.5]
    assert cloud.fields["colors"].tolist() == [[10, 20, 30], [40, 50, 60]]
    assert cloud.fields["Scalar_field"].tolist() == [7.5, -1.0]
    assert cloud.xyz.tolist() == [[0, 1, 2], [3, 4, 5]]


def test_our_header_uses_cloudcompare_names_and_doubles_only_when_needed(tmp_path):
    import plyfile

    small = PointCloud([[0.5, 1.0, 2.0]], {"labels": [2], "intensity": [0.5], "colors": [[1, 2, 3]],
                                           "normals": [[0, 0, 1]]})
    props = {p.name: p.val_dtype for p in plyfile.PlyData.read(str(write_ply(small, tmp_path / "a.ply")))
             ["vertex"].properties}
    assert props == {"x": "f4", "y": "f4", "z": "f4", "red": "u1", "green": "u1", "blue": "u1",
                     "nx": "f4", "ny": "f4", "nz": "f4", "scalar_label": "i4", "scalar_intensity": "f4"}
    utm = PointCloud([[350000.123, 5600000.456, 100.0]])
    props = {p.name: p.val_dtype for p in plyfile.PlyData.read(str(write_ply(utm, tmp_path / "b.ply")))
             ["vertex"].properties}
    assert props == {"x": "f8", "y": "f8", "z": "f8"}


@pytest.mark.parametrize("binary", [True, False])
def test_open3d_reads_our_file(tmp_path, make_cloud, binary):
    import open3d as o3d

    cloud = make_cloud(30, utm=True)
    path = write_cloud(cloud, tmp_path / "a.ply", binary=binary)
    legacy = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(np.asarray(legacy.points), cloud.xyz)
    np.testing.assert_array_equal(np.round(np.asarray(legacy.colors) * 255).astype(np.uint8), cloud.fields["colors"])
    np.testing.assert_allclose(np.asarray(legacy.normals), cloud.fields["normals"], atol=1e-7)
    tensor = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(tensor.point["scalar_label"].numpy().ravel(), cloud.fields["labels"])


def test_we_read_open3d_and_plyfile_files(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(1)
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(rng.random((4, 3))))
    pc.point.intensity = o3d.core.Tensor(rng.random((4, 1)).astype(np.float32))
    pc.point.normals = o3d.core.Tensor(rng.random((4, 3)))
    pc.point.colors = o3d.core.Tensor(rng.integers(0, 256, (4, 3)).astype(np.uint8))
    o3d.t.io.write_point_cloud(str(tmp_path / "o3d.ply"), pc)
    cloud = read_cloud(tmp_path / "o3d.ply")
    np.testing.assert_array_equal(cloud.xyz, pc.point.positions.numpy())
    np.testing.assert_array_equal(cloud.fields["intensity"], pc.point.intensity.numpy().ravel())
    np.testing.assert_array_equal(cloud.fields["colors"], pc.point.colors.numpy())
    np.testing.assert_allclose(cloud.fields["normals"], pc.point.normals.numpy(), rtol=1e-7)
    # big-endian binary, 16-bit colours, a plain integer `label` property
    _write_raw(tmp_path / "be.ply", [("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u2"), ("green", "u2"),
                                    ("blue", "u2"), ("label", "u1")],
               [(1, 2, 3, 65535, 257, 0, 9)], byte_order=">")
    cloud = read_cloud(tmp_path / "be.ply")
    assert cloud.fields["colors"].tolist() == [[255, 1, 0]] and cloud.fields["labels"].tolist() == [9]


def test_a_label_property_with_fractions_stays_a_float_field(tmp_path):
    _write_raw(tmp_path / "f.ply", [("x", "f4"), ("y", "f4"), ("z", "f4"), ("scalar_label", "f4")],
               [(0, 0, 0, 0.5), (1, 1, 1, 2.0)])
    cloud = read_cloud(tmp_path / "f.ply")
    assert "labels" not in cloud.fields and cloud.fields["label"].tolist() == [0.5, 2.0]


def test_wide_integer_fields_are_narrowed_without_changing_values(tmp_path):
    cloud = PointCloud(np.zeros((3, 3)), {"small": np.array([-5, 0, 7], np.int64),
                                          "big": np.array([0, 2 ** 40, -3], np.int64),
                                          "flag": np.array([True, False, True])})
    got = read_ply(write_ply(cloud, tmp_path / "w.ply"))
    assert got.fields["small"].dtype == np.int32 and got.fields["small"].tolist() == [-5, 0, 7]
    assert got.fields["big"].dtype == np.float64 and got.fields["big"].tolist() == [0, 2 ** 40, -3]
    assert got.fields["flag"].tolist() == [1, 0, 1]


def test_fields_plyfile_cannot_store_are_named(tmp_path):
    with pytest.raises(ValidationError, match="scalar_huge': PLY cannot store dtype int64"):
        write_ply(PointCloud(np.zeros((1, 3)), {"huge": np.array([2 ** 60], np.int64)}), tmp_path / "a.ply")
    with pytest.raises(ValidationError, match="'two words'"):
        write_ply(PointCloud(np.zeros((1, 3)), {"two words": [1.0]}), tmp_path / "a.ply")
    with pytest.raises(ValidationError, match="scalar_when': PLY cannot store dtype <U5"):
        write_ply(PointCloud(np.zeros((1, 3)), {"when": np.array(["today"])}), tmp_path / "a.ply")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_file_is_a_format_error(tmp_path, make_cloud, binary):
    path = write_cloud(make_cloud(20), tmp_path / "a.ply", binary=binary)
    data = path.read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) - 50])
    with pytest.raises(FileFormatError, match="cut.ply: not a readable PLY file .*row"):
        read_cloud(tmp_path / "cut.ply")
    (tmp_path / "head.ply").write_bytes(data[:60])
    with pytest.raises(FileFormatError, match="head.ply"):
        read_cloud(tmp_path / "head.ply")


def test_files_without_vertices_or_coordinates_are_format_errors(tmp_path):
    (tmp_path / "junk.ply").write_text("this is not a ply file\n")
    with pytest.raises(FileFormatError, match="expected 'ply'"):
        read_cloud(tmp_path / "junk.ply")
    (tmp_path / "face.ply").write_text("ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
                                       "end_header\n")
    with pytest.raises(FileFormatError, match="no 'vertex' element"):
        read_cloud(tmp_path / "face.ply")
    _write_raw(tmp_path / "xz.ply", [("x", "f4"), ("z", "f4")], [(1, 2)])
    with pytest.raises(FileFormatError, match=r"lacks properties \['y'\]"):
        read_cloud(tmp_path / "xz.ply")
