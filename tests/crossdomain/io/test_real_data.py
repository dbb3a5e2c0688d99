"""Real recordings (skipped when ../shared/data/real is absent): PCL/Open3D PCD, KITTI, SemanticKITTI."""

from __future__ import annotations

import numpy as np

from crossdomain.io import read_cloud, write_cloud

#: SemanticKITTI's raw class ids (semantic-kitti.yaml, "labels").
SEMANTICKITTI_IDS = {0, 1, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52, 60, 70, 71, 72,
                     80, 81, 99, 252, 253, 254, 255, 256, 257, 258, 259}


def test_open3d_fragment_pcd_with_normals_and_curvature(real_data, tmp_path):
    import open3d as o3d

    path = real_data / "open3d_rgbd_testdata" / "fragment.pcd"
    cloud = read_cloud(path)
    assert len(cloud) == 113_662
    assert set(cloud.fields) == {"colors", "normals", "curvature"}
    reference = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(cloud.xyz, np.asarray(reference.points))
    np.testing.assert_allclose(cloud.fields["normals"], np.asarray(reference.normals), rtol=0, atol=1e-7)
    np.testing.assert_array_equal(cloud.fields["colors"], np.round(np.asarray(reference.colors) * 255).astype(np.uint8))
    np.testing.assert_allclose(np.linalg.norm(cloud.fields["normals"], axis=1), 1.0, atol=1e-3)
    # and through our own formats without loss
    for name in ("f.ply", "f.las"):
        again = read_cloud(write_cloud(cloud, tmp_path / name))
        atol = 0.0005 + 1e-9 if name.endswith(".las") else 0
        np.testing.assert_allclose(again.xyz, cloud.xyz, rtol=0, atol=atol)
        np.testing.assert_array_equal(again.fields["curvature"], cloud.fields["curvature"])


def test_kitti_object_scan(real_data):
    path = real_data / "kitti_object_000008" / "000008.bin"
    cloud = read_cloud(path)
    assert len(cloud) == path.stat().st_size // 16 == 17_238
    raw = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    np.testing.assert_array_equal(cloud.xyz, raw[:, :3])
    intensity = cloud.fields["intensity"]
    assert 0.0 <= intensity.min() and intensity.max() <= 1.0  # KITTI reflectance
    assert cloud.xyz[:, 0].min() > 0  # camera-cropped scan: everything in front of the car


def test_semantickitti_scan_with_labels_in_the_dataset_layout(real_data):
    scan = real_data / "semantickitti_open3dml_samples" / "raw_format_tiny_mmdet3d" / "sequences" / "00" / "velodyne" / "000000.bin"
    cloud = read_cloud(scan)
    assert len(cloud) == 50 and set(cloud.fields) == {"intensity", "labels", "instance"}
    assert set(np.unique(cloud.fields["labels"]).tolist()) <= SEMANTICKITTI_IDS
    assert len(np.unique(cloud.fields["labels"])) > 1
    raw = np.fromfile(scan.parents[1] / "labels" / "000000.label", dtype="<u4")
    np.testing.assert_array_equal(cloud.fields["labels"] + (cloud.fields["instance"] << 16), raw.astype(np.int64))
