"""Files written or edited by other tools (laspy, Open3D, plyfile, pye57) and our files read by
them: nothing may be dropped, reordered, wrapped or rescaled on the way.

Each writer is checked against its reference reader on survey coordinates, every field dtype
the format stores, NaN fields and (N, K) fields."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import ClassMap, PointCloud
from crossdomain.core.errors import ValidationError
from crossdomain.io import read_cloud, write_cloud

from .conftest import UTM_OFFSET

#: Every numeric dtype, with values at the ends of its range.
ALL_DTYPES = ("u1", "i1", "u2", "i2", "u4", "i4", "u8", "i8", "f4", "f8")


def typed_fields(n: int, dtypes=ALL_DTYPES, *, seed: int = 0) -> dict[str, np.ndarray]:
    """One field per dtype (``f_u1`` ...) holding both ends of the range, NaN in the floats,
    and (N, K) fields ``probs`` (float32, 3 columns) and ``scores`` (float64, 4 columns)."""
    rng = np.random.default_rng(seed)
    fields = {}
    for dt in map(np.dtype, dtypes):
        if dt.kind == "f":
            v = rng.normal(0, 1e3, n).astype(dt)
            v[1] = np.nan
            v[2] = np.finfo(dt).max
        else:
            info = np.iinfo(dt)
            v = rng.integers(max(info.min, -1000), min(info.max, 1000), n).astype(dt)
            v[1], v[2] = info.min, info.max
        fields[f"f_{dt.str[1:]}"] = v
    fields["probs"] = rng.random((n, 3)).astype(np.float32)
    fields["probs"][3, 1] = np.nan
    fields["scores"] = rng.random((n, 4))
    return fields


def survey_xyz(n: int, *, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(0, 300, (n, 3)), 3) + UTM_OFFSET


def assert_same(got: np.ndarray, want: np.ndarray, name: str) -> None:
    assert got.shape == want.shape, (name, got.shape, want.shape)
    assert got.dtype == want.dtype, (name, got.dtype, want.dtype)
    np.testing.assert_array_equal(got, want, err_msg=name)  # NaN == NaN here


# ---------------------------------------------------------------- LAS / laspy


def test_las_fields_added_by_laspy_are_read(tmp_path):
    import laspy

    cloud = PointCloud(survey_xyz(6), {"intensity": np.arange(6, dtype=np.float32) * 100})
    path = write_cloud(cloud, tmp_path / "ours.las")
    las = laspy.read(str(path))
    las.classification = np.array([2, 2, 6, 6, 5, 2], np.uint8)
    las.gps_time = np.linspace(1000.5, 1005.5, 6)
    las.write(str(tmp_path / "edited.las"))  # laspy keeps our VLR, as LAStools and CloudCompare do
    got = read_cloud(tmp_path / "edited.las")
    assert got.fields["classification"].tolist() == [2, 2, 6, 6, 5, 2]
    np.testing.assert_array_equal(got.fields["gps_time"], np.linspace(1000.5, 1005.5, 6))
    np.testing.assert_array_equal(got.fields["intensity"], cloud.fields["intensity"])


def test_las_labels_dimension_is_named_labels(tmp_path):
    import laspy

    cloud = PointCloud(np.zeros((3, 3)), {"labels": [-1, 0, 2]})
    las = laspy.read(str(write_cloud(cloud, tmp_path / "a.las")))
    assert las["labels"].tolist() == [-1, 0, 2]
    assert "label" not in las.point_format.extra_dimension_names
    assert read_cloud(tmp_path / "a.las").fields["labels"].tolist() == [-1, 0, 2]


def _scan_0p1mm(path, *, user_vlr=True):
    """A laspy file as a survey tool writes it: 0.1 mm scale, format 3 (LAS 1.2), ASPRS classes."""
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets, header.scales = [350000.0, 5600000.0, 100.0], [0.0001] * 3
    if user_vlr:
        header.vlrs.append(laspy.VLR(user_id="ScannerCo", record_id=42, description="scan meta",
                                     record_data=b"station 7"))
    las = laspy.LasData(header)
    xyz = np.array([[350000.12345, 5600000.54321, 100.00005], [350010.98765, 5600003.00015, 101.23455],
                    [350005.55555, 5600001.11115, 100.77775]])
    las.x, las.y, las.z = xyz.T
    las.classification = np.array([2, 6, 6], np.uint8)
    las.gps_time = np.array([1.0, 2.0, 3.0])
    las.red = las.green = las.blue = np.array([0, 32896, 65535], np.uint16)
    las.write(str(path))
    return np.column_stack([laspy.read(str(path)).x, laspy.read(str(path)).y, laspy.read(str(path)).z])


def test_las_template_keeps_scales_offsets_format_vlrs_and_the_input_classes(tmp_path):
    import laspy

    stored = _scan_0p1mm(tmp_path / "in.las")
    cloud = read_cloud(tmp_path / "in.las")
    cloud.set_field("labels", np.array([1, 2, -1], np.int32))
    classes = ClassMap(("background", "deck", "railing"), asprs_codes=(1, 10, 14))
    path = write_cloud(cloud, tmp_path / "out.las", class_map=classes, las_template=tmp_path / "in.las")
    las = laspy.read(str(path))
    assert las.header.point_format.id == 3 and str(las.header.version) == "1.2"
    assert list(las.header.scales) == [0.0001] * 3 and list(las.header.offsets) == [350000.0, 5600000.0, 100.0]
    np.testing.assert_array_equal(np.column_stack([las.x, las.y, las.z]), stored)  # no point moved
    assert [(v.user_id, v.record_id, bytes(v.record_data)) for v in las.header.vlrs
            if v.user_id == "ScannerCo"] == [("ScannerCo", 42, b"station 7")]
    assert np.asarray(las.classification).tolist() == [10, 14, 0]  # -1: never classified
    assert np.asarray(las["classification_in"]).tolist() == [2, 6, 6]
    got = read_cloud(path)
    assert got.fields["classification_in"].tolist() == [2, 6, 6] and got.fields["labels"].tolist() == [1, 2, -1]
    np.testing.assert_array_equal(got.fields["gps_time"], [1.0, 2.0, 3.0])
    # a cloud that does not fit the template's int32 grid is refused, not wrapped
    far = PointCloud(stored + [300000.0, 0.0, 0.0])
    with pytest.raises(ValidationError, match="las_template"):
        write_cloud(far, tmp_path / "far.las", las_template=tmp_path / "in.las")


def test_laspy_reads_every_field_dtype_and_nan_and_wide_fields(tmp_path):
    import laspy

    xyz = survey_xyz(40)
    fields = typed_fields(40)
    path = write_cloud(PointCloud(xyz, fields), tmp_path / "a.laz")
    las = laspy.read(str(path))
    np.testing.assert_allclose(np.column_stack([las.x, las.y, las.z]), xyz, rtol=0, atol=0.0005 + 1e-9)
    for name, values in fields.items():
        cols = [name] if values.ndim == 1 else [f"{name}_{k}" for k in range(values.shape[1])]
        ref = np.column_stack([np.asarray(las[c]) for c in cols]) if values.ndim == 2 else np.asarray(las[name])
        assert_same(ref, values, name)
    got = read_cloud(path)
    for name, values in fields.items():
        assert_same(got.fields[name], values, name)


# ---------------------------------------------------------------- PCD / Open3D


def test_pcd_wide_fields_come_back_in_column_order(tmp_path):
    import open3d as o3d

    fields = {"probs": np.arange(30, dtype=np.float32).reshape(10, 3),
              "scores": np.arange(40, dtype=np.float64).reshape(10, 4) / 7, "w": np.ones(10, np.float32)}
    got = read_cloud(write_cloud(PointCloud(np.zeros((10, 3)) + [1.0, 2.0, 3.0], fields), tmp_path / "a.pcd"))
    for name, values in fields.items():
        assert_same(got.fields[name], values, name)
    # a file Open3D wrote itself, columns name_0 .. in its hash order
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.zeros((10, 3), np.float32)))
    for k in range(4):
        pc.point[f"scores_{k}"] = o3d.core.Tensor(fields["scores"][:, k:k + 1].copy())
    o3d.t.io.write_point_cloud(str(tmp_path / "o3d.pcd"), pc)
    assert_same(read_cloud(tmp_path / "o3d.pcd").fields["scores"], fields["scores"], "scores")


def test_large_unsigned_labels_keep_their_value(tmp_path):
    import open3d as o3d

    packed = (np.array([0, 1, 70000, 40000], np.uint32) << 16) | np.array([1, 2, 3, 40], np.uint32)
    assert packed.max() > 2 ** 31
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.zeros((4, 3), np.float32)))
    pc.point["label"] = o3d.core.Tensor(packed.reshape(-1, 1))
    o3d.t.io.write_point_cloud(str(tmp_path / "pcl.pcd"), pc)
    with pytest.warns(UserWarning, match="beyond int32"):
        got = read_cloud(tmp_path / "pcl.pcd")
    assert "labels" not in got.fields
    assert_same(got.fields["label"], packed, "label")
    small = np.array([0, 1, 7, 3], np.uint32)  # PCL labels that fit stay the labels field
    pc.point["label"] = o3d.core.Tensor(small.reshape(-1, 1))
    o3d.t.io.write_point_cloud(str(tmp_path / "small.pcd"), pc)
    assert_same(read_cloud(tmp_path / "small.pcd").fields["labels"], small.astype(np.int32), "labels")


def test_open3d_reads_every_field_dtype_and_nan_and_wide_fields(tmp_path):
    import open3d as o3d

    xyz = survey_xyz(30)
    fields = typed_fields(30)
    path = write_cloud(PointCloud(xyz, fields), tmp_path / "a.pcd")
    t = o3d.t.io.read_point_cloud(str(path))
    assert_same(t.point["positions"].numpy(), xyz, "positions")
    for name, values in fields.items():
        if values.ndim == 1:
            assert_same(t.point[name].numpy().ravel(), values, name)
        else:
            ref = np.column_stack([t.point[f"{name}_{k}"].numpy().ravel() for k in range(values.shape[1])])
            assert_same(ref, values, name)
    got = read_cloud(path)
    assert_same(got.xyz, xyz, "xyz")
    for name, values in fields.items():
        assert_same(got.fields[name], values, name)


# ---------------------------------------------------------------- PLY / plyfile


def _float_colour_ply(path, rgb):
    import plyfile

    table = np.empty(len(rgb), [("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "f4"), ("green", "f4"),
                                ("blue", "f4")])
    for k, c in enumerate("xyz"):
        table[c] = k
    for k, c in enumerate(("red", "green", "blue")):
        table[c] = np.asarray(rgb, np.float32)[:, k]
    plyfile.PlyData([plyfile.PlyElement.describe(table, "vertex")]).write(str(path))


def test_float_colours_are_0_to_1_even_when_whole_numbers(tmp_path):
    _float_colour_ply(tmp_path / "classes.ply", [[1, 1, 1], [1, 0, 0], [0, 0, 0]])  # white, red, black
    assert read_cloud(tmp_path / "classes.ply").fields["colors"].tolist() == [[255, 255, 255], [255, 0, 0], [0, 0, 0]]
    _float_colour_ply(tmp_path / "mixed.ply", [[1, 1, 1], [0.5, 0, 0]])  # one 0.5 changes nothing else
    assert read_cloud(tmp_path / "mixed.ply").fields["colors"].tolist() == [[255, 255, 255], [128, 0, 0]]
    _float_colour_ply(tmp_path / "wide.ply", [[255, 128, 0], [3, 2, 1]])  # floats beyond 1: 0..255
    assert read_cloud(tmp_path / "wide.ply").fields["colors"].tolist() == [[255, 128, 0], [3, 2, 1]]


def test_plyfile_reads_every_field_dtype_and_nan_and_wide_fields(tmp_path):
    import plyfile

    xyz = survey_xyz(30)
    fields = typed_fields(30, ("u1", "i1", "u2", "i2", "u4", "i4", "f4", "f8"))
    fields["labels"] = np.array([-1, 0, 3] * 10, np.int32)
    for binary in (True, False):
        path = write_cloud(PointCloud(xyz, fields), tmp_path / f"a{binary}.ply", binary=binary)
        vertex = plyfile.PlyData.read(str(path))["vertex"].data
        assert_same(np.column_stack([vertex[c] for c in "xyz"]), xyz, "xyz")
        for name, values in fields.items():
            col = "scalar_label" if name == "labels" else f"scalar_{name}"
            ref = vertex[col] if values.ndim == 1 else \
                np.column_stack([vertex[f"{col}_{k}"] for k in range(values.shape[1])])
            assert_same(ref, values, name)
        got = read_cloud(path)
        assert_same(got.xyz, xyz, "xyz")
        for name, values in fields.items():
            assert_same(got.fields[name], values, name)


def test_large_unsigned_ply_labels_keep_their_value(tmp_path):
    import plyfile

    table = np.zeros(2, [("x", "f4"), ("y", "f4"), ("z", "f4"), ("scalar_label", "u4")])
    table["scalar_label"] = [3, 2 ** 32 - 1]
    plyfile.PlyData([plyfile.PlyElement.describe(table, "vertex")]).write(str(tmp_path / "a.ply"))
    with pytest.warns(UserWarning, match="beyond int32"):
        got = read_cloud(tmp_path / "a.ply")
    assert got.fields["label"].tolist() == [3, 2 ** 32 - 1] and "labels" not in got.fields


# ---------------------------------------------------------------- E57 / pye57


def test_pye57_reads_our_file_with_large_indices_and_we_read_it_back(tmp_path):
    import pye57

    n = 20
    rng = np.random.default_rng(3)
    xyz = survey_xyz(n)
    fields = {"intensity": rng.random(n).astype(np.float32), "colors": rng.integers(0, 256, (n, 3)).astype(np.uint8),
              "row_index": rng.integers(0, 5000, n).astype(np.int32),
              "column_index": rng.integers(60000, 200000, n).astype(np.int32)}  # beyond 16 bits
    path = write_cloud(PointCloud(xyz, fields), tmp_path / "a.e57")
    e57 = pye57.E57(str(path))
    raw = e57.read_scan(0, intensity=True, colors=True, transform=False, ignore_missing_fields=True)  # pye57 reads indices as uint16
    points = e57.get_header(0).points
    rows = {c: np.zeros(n, np.longlong) for c in ("rowIndex", "columnIndex")}  # so libE57 itself reads those
    buffers = pye57.libe57.VectorSourceDestBuffer()
    for c, v in rows.items():
        buffers.append(pye57.libe57.SourceDestBuffer(e57.image_file, c, v, n, True, True))
    reader = points.reader(buffers)
    assert reader.read() == n
    reader.close()
    e57.close()
    assert_same(rows["rowIndex"], fields["row_index"].astype(np.int64), "rowIndex")
    assert_same(rows["columnIndex"], fields["column_index"].astype(np.int64), "columnIndex")
    assert_same(np.column_stack([raw[c] for c in ("cartesianX", "cartesianY", "cartesianZ")]), xyz, "xyz")
    assert_same(raw["intensity"], fields["intensity"], "intensity")
    assert_same(np.column_stack([raw[c] for c in ("colorRed", "colorGreen", "colorBlue")]), fields["colors"], "colors")
    got = read_cloud(path)
    assert_same(got.xyz, xyz, "xyz")
    for name, values in fields.items():
        assert_same(got.fields[name], values, name)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_e57_refuses_non_finite_intensity_with_a_validation_error(tmp_path, bad):
    cloud = PointCloud(np.zeros((3, 3)), {"intensity": np.array([0.5, bad, 0.1], np.float32)})
    with pytest.raises(ValidationError, match="intensity"):
        write_cloud(cloud, tmp_path / "a.e57")
    assert not (tmp_path / "a.e57").exists()


def test_las_template_format_gains_rgb_only_when_the_cloud_has_colours(tmp_path):
    import laspy

    header = laspy.LasHeader(point_format=1, version="1.2")
    header.offsets, header.scales = [0.0, 0.0, 0.0], [0.0001] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]]).T
    las.write(str(tmp_path / "t.las"))
    plain = PointCloud([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    coloured = PointCloud(plain.xyz, {"colors": np.array([[255, 0, 0], [0, 0, 255]], np.uint8)})
    path = write_cloud(plain, tmp_path / "a.las", las_template=tmp_path / "t.las")
    assert laspy.read(str(path)).header.point_format.id == 1
    path = write_cloud(coloured, tmp_path / "b.las", las_template=tmp_path / "t.las")
    assert laspy.read(str(path)).header.point_format.id == 3
    assert read_cloud(path).fields["colors"].tolist() == [[255, 0, 0], [0, 0, 255]]
    with pytest.raises(ValidationError, match="las_template: .*missing.las is not a readable LAS/LAZ file"):
        write_cloud(plain, tmp_path / "c.las", las_template=tmp_path / "missing.las")
