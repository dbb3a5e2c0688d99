"""KITTI .bin scans and SemanticKITTI .label files: bit layout, label lookup, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io import read_cloud, read_kitti_label, write_cloud, write_kitti_label


def test_label_bits_low_semantic_high_instance(tmp_path):
    path = write_kitti_label(tmp_path / "a.label", np.array([10, 40, 252, 0]), np.array([1, 0, 65535, 7]))
    raw = np.fromfile(path, dtype="<u4")
    assert raw.tolist() == [10 | 1 << 16, 40, 252 | 65535 << 16, 7 << 16]
    semantic, instance = read_kitti_label(path)
    assert semantic.dtype == instance.dtype == np.int32
    assert semantic.tolist() == [10, 40, 252, 0] and instance.tolist() == [1, 0, 65535, 7]
    np.array([0x00030028, 0xFFFF0001], dtype="<u4").tofile(tmp_path / "b.label")
    assert [a.tolist() for a in read_kitti_label(tmp_path / "b.label")] == [[40, 1], [3, 65535]]


def test_bin_layout_is_float32_xyz_reflectance(tmp_path):
    table = np.array([[1.5, -2.25, 0.125, 0.5], [10.0, 20.0, -1.0, 0.0]], dtype="<f4")
    table.tofile(tmp_path / "000000.bin")
    cloud = read_cloud(tmp_path / "000000.bin")
    assert cloud.xyz.tolist() == [[1.5, -2.25, 0.125], [10, 20, -1]] and cloud.fields["intensity"].tolist() == [0.5, 0]
    assert set(cloud.fields) == {"intensity"}
    write_cloud(cloud, tmp_path / "copy.bin")
    assert (tmp_path / "copy.bin").read_bytes() == table.tobytes() and not (tmp_path / "copy.label").exists()


def test_labels_are_found_beside_the_scan_or_in_semantickitti_layout(tmp_path):
    velodyne = tmp_path / "sequences" / "00" / "velodyne"
    labels = tmp_path / "sequences" / "00" / "labels"
    velodyne.mkdir(parents=True)
    labels.mkdir()
    np.zeros((3, 4), "<f4").tofile(velodyne / "000000.bin")
    write_kitti_label(labels / "000000.label", np.array([40, 48, 40]), np.array([0, 0, 2]))
    cloud = read_cloud(velodyne / "000000.bin")
    assert cloud.fields["labels"].tolist() == [40, 48, 40] and cloud.fields["instance"].tolist() == [0, 0, 2]
    write_kitti_label(velodyne / "000000.label", np.array([1, 2, 3]))  # beside the scan wins
    assert read_cloud(velodyne / "000000.bin").fields["labels"].tolist() == [1, 2, 3]
    explicit = read_cloud(velodyne / "000000.bin", label_path=labels / "000000.label")
    assert explicit.fields["labels"].tolist() == [40, 48, 40]
    with pytest.raises(FileNotFoundError, match="other.label"):
        read_cloud(velodyne / "000000.bin", label_path=labels / "other.label")


def test_bad_sizes_are_format_errors(tmp_path):
    np.zeros(4 * 3 + 2, "<f4").tofile(tmp_path / "cut.bin")
    with pytest.raises(FileFormatError, match="cut.bin: 56 bytes is not a whole number of points \\(16 bytes"):
        read_cloud(tmp_path / "cut.bin")
    np.zeros((3, 4), "<f4").tofile(tmp_path / "a.bin")
    write_kitti_label(tmp_path / "a.label", np.array([1, 2]))
    with pytest.raises(FileFormatError, match="holds 2 labels, the scan a.bin has 3 points"):
        read_cloud(tmp_path / "a.bin")
    (tmp_path / "odd.label").write_bytes(b"\x00" * 6)
    with pytest.raises(FileFormatError, match="6 bytes"):
        read_kitti_label(tmp_path / "odd.label")


def test_labels_outside_sixteen_bits_are_refused(tmp_path):
    with pytest.raises(ValidationError, match="'unlabeled' is 0"):
        write_cloud(PointCloud(np.zeros((2, 3)), {"labels": [-1, 3]}), tmp_path / "a.bin")
    with pytest.raises(ValidationError, match="instance: SemanticKITTI stores 0..65535, got 0..70000"):
        write_kitti_label(tmp_path / "b.label", np.array([1, 2]), np.array([0, 70000]))
    with pytest.raises(ValidationError, match="instance: expected shape"):
        write_kitti_label(tmp_path / "b.label", np.array([1, 2]), np.array([0]))
    assert not list(tmp_path.iterdir())


def test_a_stale_label_file_beside_the_scan_is_warned_about(tmp_path):
    write_kitti_label(tmp_path / "a.label", np.array([5]))
    with pytest.warns(UserWarning, match="older label file"):
        write_cloud(PointCloud([[0.0, 0.0, 0.0]]), tmp_path / "a.bin")
