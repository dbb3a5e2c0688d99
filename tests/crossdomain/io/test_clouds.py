"""read_cloud / write_cloud over every format: round trips, survey coordinates, CRS, bad input."""

from __future__ import annotations

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crossdomain.core import PointCloud
from crossdomain.core.errors import UnsupportedFormatError, ValidationError
from crossdomain.io import SUPPORTED_EXTENSIONS, read_cloud, write_cloud

ALL = ("colors", "normals", "intensity", "labels", "instance", "confidence", "scan_index",
       "row_index", "column_index", "ring", "uv")
KEPT = {
    ".ply": ALL, ".pcd": ALL, ".las": ALL, ".laz": ALL, ".xyz": ALL, ".csv": ALL, ".txt": ALL,
    ".e57": ("intensity", "colors", "row_index", "column_index", "scan_index"),
    ".pts": ("intensity", "colors"),
    ".bin": ("intensity", "labels", "instance"),
}
CASES = [(".ply", {}), (".ply", {"binary": False}), (".pcd", {}), (".pcd", {"binary": False}),
         (".las", {}), (".las", {"las_version": "1.2"}), (".laz", {}), (".e57", {}), (".xyz", {}),
         (".csv", {}), (".txt", {"delimiter": "\t"}), (".pts", {}), (".bin", {})]


def _subset(cloud: PointCloud, ext: str) -> PointCloud:
    fields = {k: cloud.fields[k] for k in KEPT[ext]}
    if ext == ".bin":
        fields["labels"] = np.clip(fields["labels"], 0, None)  # SemanticKITTI ids are >= 0
    return PointCloud(cloud.xyz, fields)


@pytest.mark.parametrize("n", [0, 1, 40])
@pytest.mark.parametrize(("ext", "options"), CASES, ids=[f"{e}{'-' + '-'.join(map(str, o.values())) if o else ''}"
                                                         for e, o in CASES])
def test_roundtrip_keeps_every_field_the_format_holds(tmp_path, make_cloud, fields_equal, ext, options, n):
    cloud = _subset(make_cloud(n), ext)
    got = read_cloud(write_cloud(cloud, tmp_path / f"c{ext}", **options))
    assert len(got) == n and got.xyz.dtype == np.float64
    if ext in (".las", ".laz"):
        np.testing.assert_allclose(got.xyz, cloud.xyz, rtol=0, atol=0.0005 + 1e-9)  # 1 mm scale
    else:
        np.testing.assert_array_equal(got.xyz, cloud.xyz)
    kept = () if (ext == ".pts" and n == 0) else KEPT[ext]  # PTS has no header to name columns by
    assert set(got.fields) == set(kept)
    if ext == ".pcd" and options.get("binary") is False:  # Open3D writes 10 significant digits
        np.testing.assert_allclose(got.fields["uv"], cloud.fields["uv"], rtol=1e-9, atol=0)
        kept = tuple(k for k in kept if k != "uv")
    fields_equal(got, cloud, kept)


@pytest.mark.parametrize(("ext", "options"), [(".ply", {}), (".ply", {"binary": False}), (".pcd", {}),
                                              (".las", {}), (".laz", {}), (".e57", {}), (".xyz", {}), (".csv", {})])
def test_survey_coordinates_come_back_to_the_millimetre(tmp_path, make_cloud, ext, options):
    cloud = make_cloud(200, utm=True)
    assert cloud.xyz[:, 1].min() > 5.6e6
    got = read_cloud(write_cloud(PointCloud(cloud.xyz), tmp_path / f"utm{ext}", **options))
    error = np.abs(got.xyz - cloud.xyz).max()
    if ext in (".las", ".laz"):
        assert error <= 0.0005 + 1e-9
    else:  # doubles (or 17 digits of text) throughout
        assert error == 0.0


def test_ascii_pcd_keeps_ten_digits_which_is_still_the_millimetre_at_utm_sizes(tmp_path, make_cloud):
    cloud = make_cloud(200, utm=True)
    got = read_cloud(write_cloud(PointCloud(cloud.xyz), tmp_path / "utm.pcd", binary=False))
    error = np.abs(got.xyz - cloud.xyz).max()
    assert 0 < error <= 0.0005 + 1e-9


def test_kitti_refuses_survey_coordinates_that_float32_would_move(tmp_path, make_cloud):
    with pytest.raises(ValidationError, match="float32"):
        write_cloud(PointCloud(make_cloud(5, utm=True).xyz), tmp_path / "utm.bin")
    assert not (tmp_path / "utm.bin").exists()


@pytest.mark.parametrize("ext", [".ply", ".las", ".laz", ".e57", ".xyz", ".csv"])
def test_crs_survives_the_round_trip(tmp_path, ext):
    import pyproj

    cloud = PointCloud([[350000.0, 5600000.0, 10.0]], crs="EPSG:32632")
    got = read_cloud(write_cloud(cloud, tmp_path / f"c{ext}"))
    assert pyproj.CRS.from_user_input(got.crs) == pyproj.CRS.from_epsg(32632)
    # an explicit crs= overrides the cloud's
    got = read_cloud(write_cloud(cloud, tmp_path / f"d{ext}", crs="EPSG:25832"))
    assert pyproj.CRS.from_user_input(got.crs).to_epsg() == 25832


@pytest.mark.parametrize("ext", [".pcd", ".bin", ".pts"])
def test_formats_without_a_crs_slot_read_back_none(tmp_path, ext):
    cloud = PointCloud([[1.0, 2.0, 3.0]], crs="EPSG:32632")
    assert read_cloud(write_cloud(cloud, tmp_path / f"c{ext}")).crs is None


def test_extension_is_case_insensitive(tmp_path):
    cloud = PointCloud([[1.0, 2.0, 3.0]], {"labels": [3]})
    assert read_cloud(write_cloud(cloud, tmp_path / "A.PLY")).fields["labels"].tolist() == [3]
    assert read_cloud(write_cloud(cloud, tmp_path / "B.LaZ")).fields["labels"].tolist() == [3]


def test_unknown_extension_lists_the_supported_ones(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    for call in (lambda: read_cloud(tmp_path / "a.obj"), lambda: write_cloud(PointCloud([[0, 0, 0]]), tmp_path / "b.obj")):
        with pytest.raises(UnsupportedFormatError) as info:
            call()
        assert "'.obj'" in str(info.value) and all(e in str(info.value) for e in SUPPORTED_EXTENSIONS)
    (tmp_path / "noext").write_text("0 0 0\n")
    with pytest.raises(UnsupportedFormatError, match="none"):
        read_cloud(tmp_path / "noext")
    with pytest.raises(FileNotFoundError, match="nothing: no such file"):  # missing beats unknown extension
        read_cloud(tmp_path / "nothing")
    with pytest.raises(IsADirectoryError, match="is a folder, expected a point-cloud file"):
        read_cloud(tmp_path)


@pytest.mark.parametrize("ext", sorted(set(SUPPORTED_EXTENSIONS)))
def test_missing_file_names_the_path(tmp_path, ext):
    with pytest.raises(FileNotFoundError) as info:
        read_cloud(tmp_path / f"missing{ext}")
    assert f"missing{ext}" in str(info.value)


def test_a_folder_is_not_a_cloud(tmp_path):
    (tmp_path / "d.ply").mkdir()
    with pytest.raises(IsADirectoryError):
        read_cloud(tmp_path / "d.ply")


def test_writer_rechecks_a_cloud_edited_in_place(tmp_path):
    cloud = PointCloud([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    cloud.xyz[1, 2] = np.nan
    with pytest.raises(ValidationError, match="NaN or inf"):
        write_cloud(cloud, tmp_path / "a.ply")
    cloud = PointCloud([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    cloud.fields["intensity"] = np.zeros(3)  # bypasses set_field
    with pytest.raises(ValidationError, match="expected 2 rows"):
        write_cloud(cloud, tmp_path / "a.las")
    with pytest.raises(ValidationError, match="PointCloud"):
        write_cloud(np.zeros((2, 3)), tmp_path / "a.las")
    assert not list(tmp_path.iterdir())


def test_nan_and_inf_coordinates_are_rejected_when_reading_text(tmp_path):
    (tmp_path / "a.xyz").write_text("0 0 0\n1 nan 1\n")
    (tmp_path / "b.xyz").write_text("0 0 0\n1 1 inf\n")
    for name in ("a.xyz", "b.xyz"):
        with pytest.raises(ValidationError, match="1 of 2 points have NaN or inf coordinates"):
            read_cloud(tmp_path / name)


def test_failed_write_keeps_the_old_file_and_leaves_no_partial_one(tmp_path, monkeypatch):
    import plyfile

    path = write_cloud(PointCloud([[1.0, 2.0, 3.0]]), tmp_path / "a.ply")
    before = path.read_bytes()

    def broken(self, stream):
        with open(stream, "wb") as f:
            f.write(b"ply\nformat")
        raise OSError("disk full")

    monkeypatch.setattr(plyfile.PlyData, "write", broken)
    with pytest.raises(OSError, match="disk full"):
        write_cloud(PointCloud([[4.0, 5.0, 6.0]]), path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["a.ply"]


def test_fields_a_format_cannot_hold_are_named_in_a_warning(tmp_path, make_cloud):
    cloud = make_cloud(3)
    for ext, lost in ((".e57", "labels"), (".bin", "normals"), (".pts", "labels")):
        with pytest.warns(UserWarning, match=lost):
            write_cloud(cloud if ext != ".bin" else _without_negative_labels(cloud), tmp_path / f"c{ext}")


def _without_negative_labels(cloud: PointCloud) -> PointCloud:
    out = cloud.copy()
    out.set_field("labels", np.clip(out.fields["labels"], 0, None))
    return out


def test_top_level_api_reexports_read_and_write():
    import crossdomain

    assert crossdomain.read_cloud is read_cloud and crossdomain.write_cloud is write_cloud


def test_importing_crossdomain_io_loads_no_format_library():
    import subprocess
    import sys

    code = ("import sys, crossdomain, crossdomain.io; from crossdomain.io import read_cloud, write_cloud; "
            "print(sorted(m for m in ('laspy', 'open3d', 'pye57', 'plyfile', 'pyproj', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_crs_follows_subsets_copies_and_concatenation():
    a = PointCloud([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], {"labels": [1, 2]}, crs="EPSG:32632")
    assert a[np.array([False, True])].crs == a.copy().crs == "EPSG:32632"
    assert PointCloud.concatenate([a, PointCloud([[2.0, 2.0, 2.0]], {"labels": [3]})]).crs == "EPSG:32632"
    with pytest.raises(ValidationError, match="one CRS"):
        PointCloud.concatenate([a, PointCloud([[2.0, 2.0, 2.0]], crs="EPSG:25832")])
    with pytest.raises(ValidationError, match="crs"):
        PointCloud([[0.0, 0.0, 0.0]], crs=32632)
    assert PointCloud([[0.0, 0.0, 0.0]]).crs is None and "crs" not in repr(PointCloud([[0.0, 0.0, 0.0]]))


_DTYPES = ["u1", "i1", "u2", "i2", "i4", "u4", "f4", "f8"]


@st.composite
def _clouds(draw):
    n = draw(st.integers(0, 6))
    xyz = draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(-1e6, 1e6, allow_nan=False)))
    names = draw(st.lists(st.sampled_from(["a", "beta", "flag", "range_m", "id"]), max_size=3, unique=True))
    fields = {}
    for name in names:
        dtype = np.dtype(draw(st.sampled_from(_DTYPES)))
        if dtype.kind == "f":
            elements = st.floats(-1e30 if dtype.itemsize == 8 else -1e6, 1e30 if dtype.itemsize == 8 else 1e6,
                                 allow_nan=False, width=8 * dtype.itemsize)
        else:
            info = np.iinfo(dtype)
            elements = st.integers(int(info.min), int(info.max))
        fields[name] = draw(hnp.arrays(dtype, (n,), elements=elements))
    return PointCloud(xyz, fields)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cloud=_clouds())
@pytest.mark.parametrize(("ext", "options"), [(".ply", {}), (".ply", {"binary": False}), (".pcd", {}),
                                              (".las", {}), (".csv", {})])
def test_any_numeric_fields_survive_exactly(tmp_path, ext, options, cloud):
    got = read_cloud(write_cloud(cloud, tmp_path / f"h{ext}", **options))
    if ext == ".las":
        np.testing.assert_allclose(got.xyz, cloud.xyz, rtol=0, atol=0.0005 + 1e-6)
    else:
        np.testing.assert_array_equal(got.xyz, cloud.xyz)
    assert set(got.fields) == set(cloud.fields)
    for name, values in cloud.fields.items():
        if ext == ".csv":  # text columns come back as float64, equal to the field at its own dtype
            assert got.fields[name].dtype == np.float64
            np.testing.assert_array_equal(got.fields[name].astype(values.dtype), values, err_msg=name)
        else:
            assert got.fields[name].dtype == values.dtype, name
            np.testing.assert_array_equal(got.fields[name], values, err_msg=name)
