"""``.bin`` files of other sensors and data sets: nuScenes (5 float32), ScanNet / SUN RGB-D
(6 float32), read by name and width or by ``--bin-layout``, refused in one line when they do not
look like the layout they would be read as."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud

REAL = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "real"


def lidar_sweep(rings: int = 32, steps: int = 540, seed: int = 0) -> np.ndarray:
    """A 32-beam sweep in nuScenes' layout (x y z intensity ring) in scan order: the ground at
    -1.8 m with a bright painted line, a wall 25 m off on one side, range noise, dropped returns."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(np.linspace(-30.0, 10.0, rings))
    azimuth = np.deg2rad(np.linspace(0.0, 360.0, steps, endpoint=False))
    el, az = (a.ravel() for a in np.meshgrid(elevation, azimuth, indexing="ij"))
    ring = np.repeat(np.arange(rings), steps)
    ground = np.where(el < 0, 1.8 / np.maximum(np.sin(-el), 1e-6), np.inf)
    wall = np.where(np.cos(az) > 0.2, 25.0 / np.maximum(np.cos(az), 1e-6) / np.cos(el), np.inf)
    r = np.minimum(np.minimum(ground, wall), 70.0) + rng.normal(0, 0.02, el.size)
    keep = (r < 70.0) & (rng.random(el.size) > 0.1)
    x, y, z = r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)
    intensity = np.clip(np.rint(rng.gamma(2.0, 6.0, el.size) + 120 * (np.abs(y - 1.7) < 0.1)), 0, 255)
    sweep = np.column_stack([x, y, z, intensity, ring])[keep].astype("<f4")
    return sweep[:len(sweep) // 4 * 4]          # 20 bytes x 4k points: a whole number of 16-byte KITTI points too


def rgb_scan(n: int = 4000, unit: bool = False, seed: int = 1) -> np.ndarray:
    """An indoor scan as ScanNet (x y z r g b, colours 0..255) or SUN RGB-D (colours 0..1) store it."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(0, 6, n), rng.uniform(0, 4, n), rng.choice([0.0, 2.6], n) + rng.normal(0, 0.01, n)])
    rgb = np.clip(rng.normal(150, 40, (n, 3)).round(), 0, 255)
    return np.column_stack([xyz, rgb / 255.0 if unit else rgb]).astype("<f4")


def _cli(capsys, *args):
    capsys.readouterr()
    code = main(["info", *map(str, args)])
    return code, capsys.readouterr()


def test_a_nuscenes_sweep_is_read_by_its_name_and_width(tmp_path):
    sweep = lidar_sweep()
    sweep.tofile(tmp_path / "n015__LIDAR_TOP__1.pcd.bin")
    cloud = read_cloud(tmp_path / "n015__LIDAR_TOP__1.pcd.bin")
    assert len(cloud) == len(sweep) and len(sweep) * 20 % 16 == 0     # also a whole number of KITTI points
    np.testing.assert_array_equal(cloud.xyz, sweep[:, :3].astype(np.float64))
    np.testing.assert_array_equal(cloud.fields["intensity"], sweep[:, 3])
    assert cloud.fields["ring"].dtype == np.int32 and cloud.fields["ring"].tolist() == sweep[:, 4].astype(int).tolist()


def test_a_nuscenes_sweep_under_a_plain_bin_name_is_refused_then_read_with_bin_layout(tmp_path, capsys):
    sweep = lidar_sweep()
    sweep.tofile(tmp_path / "sweep.bin")
    code, io = _cli(capsys, tmp_path / "sweep.bin")
    assert code == 2 and len(io.err.strip().splitlines()) == 1 and not io.out
    assert "not a KITTI scan" in io.err and "every 5 float32" in io.err and "--bin-layout" in io.err
    code, io = _cli(capsys, tmp_path / "sweep.bin", "--bin-layout", "nuscenes", "--json")
    assert code == 0 and f'"points": {len(sweep)}' in io.out and '"ring": "int32"' in io.out


@pytest.mark.parametrize("unit", [False, True], ids=["scannet-0-255", "sunrgbd-0-1"])
def test_a_six_float_scan_is_refused_as_kitti_and_read_with_its_column_names(tmp_path, capsys, unit):
    scan = rgb_scan(unit=unit)
    scan.tofile(tmp_path / "scene0000_00.bin")
    code, io = _cli(capsys, tmp_path / "scene0000_00.bin")
    assert code == 2 and len(io.err.strip().splitlines()) == 1 and "not a KITTI scan" in io.err and "--bin-layout" in io.err
    scan[:-1].tofile(tmp_path / "odd.bin")                     # 24 bytes x odd count: no whole KITTI points
    code, io = _cli(capsys, tmp_path / "odd.bin")
    assert code == 2 and "6 float32 a point would fit" in io.err
    cloud = read_cloud(tmp_path / "scene0000_00.bin", bin_layout="x y z r g b")
    np.testing.assert_array_equal(cloud.xyz, scan[:, :3].astype(np.float64))
    expected = np.rint(scan[:, 3:] * (255 if unit else 1)).astype(np.uint8)
    np.testing.assert_array_equal(cloud.fields["colors"], expected)


def test_a_layout_that_does_not_fit_the_values_or_the_size_is_refused(tmp_path):
    rgb_scan(n=4000).tofile(tmp_path / "scan.bin")               # 24,000 floats: 4,800 "nuScenes points"
    with pytest.raises(FileFormatError, match="column (intensity|ring) of the nuscenes layout"):
        read_cloud(tmp_path / "scan.bin", bin_layout="nuscenes")
    lidar_sweep()[:7, :4].tofile(tmp_path / "seven.bin")
    with pytest.raises(FileFormatError, match="not a whole number of points .24 bytes each"):
        read_cloud(tmp_path / "seven.bin", bin_layout="x y z r g b")
    with pytest.raises(ValidationError, match="bin_layout: only for .bin files"):
        (tmp_path / "a.xyz").write_text("0 0 0\n")
        read_cloud(tmp_path / "a.xyz", bin_layout="kitti")


@pytest.mark.skipif(not (REAL / "nuscenes_sample_6cam_lidar").is_dir(), reason="real nuScenes sample not in ../shared/data/real")
def test_the_real_nuscenes_sweep_has_its_34688_points(tmp_path, capsys):
    [path] = (REAL / "nuscenes_sample_6cam_lidar").glob("*.pcd.bin")
    cloud = read_cloud(path)
    assert len(cloud) == 34_688 and set(np.unique(cloud.fields["ring"])) == set(range(32))
    assert 0 <= cloud.fields["intensity"].min() and cloud.fields["intensity"].max() <= 255
    (tmp_path / "sweep.bin").write_bytes(path.read_bytes())      # the case: 43,360 scrambled "KITTI" points
    code, io = _cli(capsys, tmp_path / "sweep.bin")
    assert code == 2 and "43,360" in io.err and "every 5 float32" in io.err


@pytest.mark.skipif(not (REAL / "kitti_object_000002").is_dir(), reason="real KITTI scan not in ../shared/data/real")
def test_real_kitti_scans_still_read_as_kitti():
    assert len(read_cloud(REAL / "kitti_object_000002" / "velodyne" / "000002.bin")) == 126_891
    assert len(read_cloud(REAL / "kitti_object_000008" / "000008.bin")) == 17_238
