"""COLMAP reconstructions as clouds: sparse model folders with their tracks, fused.ply + .vis."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import FileFormatError
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.clouds import read_cloud_observations
from crossdomain.io.colmap import read_colmap_cloud, read_fused_cloud
from crossdomain.synthetic.occlusion import sfm_spheres_scene, write_colmap_model


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    scene = sfm_spheres_scene(400, views=4)
    folder = write_colmap_model(scene, tmp_path_factory.mktemp("sfm") / "sparse" / "0")
    return scene, folder


def _write_vis(path, per_point):
    words = [np.array([len(per_point)], "<u8").tobytes()]
    for p in per_point:
        words.append(np.array([len(p), *p], "<u4").tobytes())
    path.write_bytes(b"".join(words))


def test_sparse_model_folder_is_a_cloud_with_its_tracks(model):
    scene, folder = model
    cloud, obs = read_colmap_cloud(folder)
    tracked = scene.visible.any(0)
    np.testing.assert_allclose(cloud.xyz, scene.points[tracked])     # point3D ids follow the points
    assert cloud.fields["colors"].dtype == np.uint8 and (cloud.fields["colors"] == 128).all()
    np.testing.assert_array_equal(cloud.fields["track_length"], scene.visible[:, tracked].sum(0))
    assert np.isnan(cloud.fields["reprojection_error"]).all()        # never bundle-adjusted
    assert obs.kind == "tracks" and obs.image_names == tuple(f"view{k:03d}.png" for k in range(4))
    for k in range(4):
        np.testing.assert_array_equal(obs.points_of(f"view{k:03d}.png"), np.flatnonzero(scene.visible[k, tracked]))
    same = read_cloud(folder)
    np.testing.assert_array_equal(same.xyz, cloud.xyz)
    assert read_cloud_observations(folder)[1].kind == "tracks"


def test_fused_ply_with_its_vis(model, tmp_path):
    scene, folder = model
    dense = tmp_path / "dense"
    write_colmap_model(scene, dense / "sparse")
    cloud, _ = read_colmap_cloud(folder)
    write_cloud(cloud, dense / "fused.ply")
    per_point = [[1, 3], [], [0, 1, 2, 3]] + [[2]] * (len(cloud) - 3)
    _write_vis(dense / "fused.ply.vis", per_point)
    fused, obs = read_fused_cloud(dense / "fused.ply")
    assert len(fused) == len(cloud) and obs.kind == "vis"
    assert obs.points_of("view001.png").tolist() == [0, 2] and obs.track_length()[:3].tolist() == [2, 0, 4]
    assert read_cloud_observations(dense / "fused.ply")[1].kind == "vis"
    # without .vis: a plain cloud
    (dense / "fused.ply.vis").unlink()
    assert read_cloud_observations(dense / "fused.ply")[1] is None


@pytest.mark.parametrize("damage,message", [
    (lambda b: b[:-2], "not a visibility file"),
    (lambda b: b[:-4], "truncated at point"),
    (lambda b: b + b"\0\0\0\0", "trailing bytes"),
    (lambda b: np.array([5], "<u8").tobytes() + b[8:], "holds 5 points"),
])
def test_broken_vis_files_are_named(model, tmp_path, damage, message):
    scene, folder = model
    cloud, _ = read_colmap_cloud(folder)
    write_colmap_model(scene, tmp_path / "sparse")
    write_cloud(cloud, tmp_path / "fused.ply")
    _write_vis(tmp_path / "fused.ply.vis", [[0]] * len(cloud))
    vis = tmp_path / "fused.ply.vis"
    vis.write_bytes(damage(vis.read_bytes()))
    with pytest.raises(FileFormatError, match=message):
        read_fused_cloud(tmp_path / "fused.ply")


def test_vis_needs_the_workspace_model_and_indices_within_it(model, tmp_path):
    scene, folder = model
    cloud, _ = read_colmap_cloud(folder)
    write_cloud(cloud, tmp_path / "fused.ply")
    _write_vis(tmp_path / "fused.ply.vis", [[9]] * len(cloud))
    with pytest.raises(FileFormatError, match="sparse model; none at"):
        read_fused_cloud(tmp_path / "fused.ply")
    write_colmap_model(scene, tmp_path / "sparse")
    with pytest.raises(FileFormatError, match="image index 9 but .* has 4 registered images"):
        read_fused_cloud(tmp_path / "fused.ply")
