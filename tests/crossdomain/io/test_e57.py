"""E57: several scans with poses merged into the world frame, pye57 interop, double precision."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud, Rigid3
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, write_cloud


def _pye57_scan(e57, points_in_scan, world_from_scan: Rigid3, intensity):
    e57.write_scan_raw({"cartesianX": points_in_scan[:, 0], "cartesianY": points_in_scan[:, 1],
                        "cartesianZ": points_in_scan[:, 2], "intensity": intensity},
                       rotation=world_from_scan.quaternion_wxyz(), translation=world_from_scan.translation)


def test_scans_are_merged_in_the_world_frame_with_their_index(tmp_path):
    import pye57

    rng = np.random.default_rng(3)
    scans = [rng.uniform(-5, 5, (6, 3)), rng.uniform(-5, 5, (4, 3))]
    poses = [Rigid3.from_rotvec([0, 0, 0.3], translation=[10, 20, 1]),
             Rigid3.from_rotvec([0.1, -0.2, 1.2], translation=[-3, 4, 0.5])]
    intensities = [rng.random(6).astype(np.float32), rng.random(4).astype(np.float32)]
    e57 = pye57.E57(str(tmp_path / "two.e57"), mode="w")
    for points, pose, inten in zip(scans, poses, intensities):
        _pye57_scan(e57, points, pose, inten)
    e57.close()

    cloud = read_cloud(tmp_path / "two.e57")
    # pye57 stores the points in single precision: compare against what it stored
    stored = [p.astype(np.float32).astype(np.float64) for p in scans]
    want = np.concatenate([pose.apply(p) for pose, p in zip(poses, stored)])
    np.testing.assert_allclose(cloud.xyz, want, rtol=0, atol=1e-9)
    assert cloud.fields["scan_index"].tolist() == [0] * 6 + [1] * 4
    np.testing.assert_allclose(cloud.fields["intensity"], np.concatenate(intensities), rtol=1e-6)


def test_pye57_reads_our_file_in_double_precision(tmp_path, make_cloud):
    import pye57

    cloud = make_cloud(40, utm=True, crs="EPSG:32632")
    cloud = PointCloud(cloud.xyz, {k: cloud.fields[k] for k in ("intensity", "colors")}, cloud.crs)
    path = write_cloud(cloud, tmp_path / "ours.e57")
    e57 = pye57.E57(str(path))
    data = e57.read_scan(0, intensity=True, colors=True, ignore_missing_fields=True)
    np.testing.assert_array_equal(np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]]),
                                  cloud.xyz)
    np.testing.assert_array_equal(data["intensity"], cloud.fields["intensity"])
    np.testing.assert_array_equal(data["colorRed"], cloud.fields["colors"][:, 0])
    assert "PROJCRS" in e57.root["coordinateMetadata"].value()
    e57.close()


def test_pye57s_own_writer_loses_survey_precision_which_is_why_we_write_doubles(tmp_path, make_cloud):
    import pye57

    xyz = make_cloud(40, utm=True).xyz
    e57 = pye57.E57(str(tmp_path / "single.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2]})
    e57.close()
    theirs = read_cloud(tmp_path / "single.e57").xyz
    ours = read_cloud(write_cloud(PointCloud(xyz), tmp_path / "double.e57")).xyz
    assert np.abs(theirs - xyz).max() > 0.005 and np.abs(ours - xyz).max() == 0.0


def test_scan_index_values_become_scans_numbered_in_order(tmp_path):
    import pye57

    cloud = PointCloud(np.arange(15.0).reshape(5, 3), {"scan_index": [7, 3, 7, 3, 3]})
    path = write_cloud(cloud, tmp_path / "s.e57")
    assert pye57.E57(str(path)).scan_count == 2
    got = read_cloud(path)
    assert got.fields["scan_index"].tolist() == [0, 0, 0, 1, 1]
    np.testing.assert_array_equal(got.xyz, cloud.xyz[[1, 3, 4, 0, 2]])
    with pytest.raises(ValidationError, match="scan_index"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"scan_index": [0, -1]}), tmp_path / "bad.e57")
    with pytest.raises(ValidationError, match="row_index"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"row_index": [0, -1]}), tmp_path / "bad.e57")


def test_an_empty_scan_keeps_its_fields(tmp_path):
    cloud = PointCloud(np.zeros((0, 3)), {"intensity": np.zeros(0), "colors": np.zeros((0, 3))})
    got = read_cloud(write_cloud(cloud, tmp_path / "e.e57"))
    assert len(got) == 0 and set(got.fields) == {"intensity", "colors", "scan_index"}


def test_bad_files_are_format_errors(tmp_path, make_cloud):
    (tmp_path / "junk.e57").write_bytes(b"not an e57 file" * 100)
    with pytest.raises(FileFormatError, match="junk.e57: not a readable E57 file"):
        read_cloud(tmp_path / "junk.e57")
    data = write_cloud(PointCloud(make_cloud(100).xyz), tmp_path / "a.e57").read_bytes()
    (tmp_path / "cut.e57").write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match="cut.e57"):
        read_cloud(tmp_path / "cut.e57")
