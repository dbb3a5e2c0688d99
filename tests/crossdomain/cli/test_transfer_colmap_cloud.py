"""``crossdomain transfer --cloud`` with COLMAP reconstructions (sparse folder, fused.ply + .vis)
and 0/255 binary masks, as a user runs it."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from crossdomain.cli.main import main
from crossdomain.io import read_cloud, write_cloud, write_image
from crossdomain.io.colmap import read_colmap_cloud
from crossdomain.synthetic.occlusion import sfm_spheres_scene, write_colmap_model


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    d = tmp_path_factory.mktemp("colmap")
    scene = sfm_spheres_scene(400, views=4)
    write_colmap_model(scene, d / "sparse" / "0")
    (d / "images").mkdir()
    (d / "masks").mkdir()
    for k in range(4):
        write_image(d / "images" / f"view{k:03d}.png", np.zeros((600, 800, 3), np.uint8))
        mask = np.zeros((600, 800), np.uint8)
        mask[:, 400:] = 255                              # one foreground class, 0/255
        Image.fromarray(mask).save(d / "masks" / f"view{k:03d}.png")
    # a dense workspace: the same points fused, every point from views 0 and 2
    write_colmap_model(scene, d / "dense" / "sparse")
    cloud, _ = read_colmap_cloud(d / "sparse" / "0")
    write_cloud(cloud, d / "dense" / "fused.ply")
    words = [np.array([len(cloud)], "<u8").tobytes()] + [np.array([2, 0, 2], "<u4").tobytes()] * len(cloud)
    (d / "dense" / "fused.ply.vis").write_bytes(b"".join(words))
    return d, scene


def _run(capsys, *args):
    code = main(["transfer", *map(str, args), "--no-progress"])
    return code, capsys.readouterr()


def test_sparse_model_folder_as_cloud_uses_its_tracks(workspace, capsys, tmp_path):
    d, scene = workspace
    out = tmp_path / "labelled.ply"
    code, io = _run(capsys, "--cloud", d / "sparse" / "0", "--rig", d / "sparse" / "0", "--images", d / "images",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", "background,sphere", "--out", out)
    assert code == 0, io.err
    # what each view's tracks hold, not "92.9 % of 976 points in view hidden, 0.0 % of the image covered"
    assert io.out.count("; tracks: ") == 4 and io.out.count("points in view are observed in this photo") == 4
    assert "hidden" not in io.out and "of the image covered" not in io.out
    labelled = read_cloud(out)
    cloud, obs = read_colmap_cloud(d / "sparse" / "0")
    assert (labelled.fields["views"] == obs.track_length()).all()      # exactly the track observations
    assert (labelled.fields["labels"] >= 0).all() and set(np.unique(labelled.fields["labels"])) == {0, 1}
    assert labelled.fields["track_length"].dtype == np.int32


def test_fused_ply_with_vis_uses_both_and_zbuffer_on_request(workspace, capsys, tmp_path):
    d, _ = workspace
    args = ["--cloud", d / "dense" / "fused.ply", "--rig", d / "dense" / "sparse", "--images", d / "images",
            "--segmenter", f"masks:{d / 'masks'}", "--classes", "background,sphere"]
    code, io = _run(capsys, *args, "--out", tmp_path / "a.ply")
    assert code == 0, io.err
    assert io.out.count("coverage+tracks") == 4
    both = read_cloud(tmp_path / "a.ply").fields["views"]
    assert (both >= 2).all()                             # views 0 and 2 from the .vis, whatever the z-buffer says
    code, io = _run(capsys, *args, "--visibility", "zbuffer", "--radius-px", "1", "--out", tmp_path / "b.ply")
    assert code == 0 and io.out.count("radius 1 px") == 4


def test_tracks_without_observations_and_bad_mask_values_are_one_line_errors(workspace, capsys, tmp_path):
    d, _ = workspace
    cloud, _ = read_colmap_cloud(d / "sparse" / "0")
    write_cloud(cloud, tmp_path / "plain.ply")
    base = ["--rig", d / "sparse" / "0", "--images", d / "images", "--segmenter", f"masks:{d / 'masks'}",
            "--classes", "background,sphere", "--out", tmp_path / "x.ply"]
    for extra, message in ((["--cloud", tmp_path / "plain.ply", "--visibility", "tracks"], "carries no observations"),
                           (["--cloud", tmp_path / "plain.ply", "--mask-values", "0=background,255=tree"],
                            "--mask-values: mask values '0=background,255=tree': unknown class 'tree'")):
        code, io = _run(capsys, *extra, *base)
        lines = io.err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and message in lines[0], io.err
    assert not (tmp_path / "x.ply").exists()


def test_help_says_what_decides_visibility(capsys):
    assert main(["transfer", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(z-buffer visibility)" not in text
    assert "the tracks of a COLMAP sparse model, the default for one" in text
