"""``crossdomain transfer`` keeps what the user's files hold: the LAS grid and classes of the
input, labels under the name ``labels``, resumed votes only on their own cloud, and one-line
messages for files that are not what the flag expects."""

import numpy as np
import pytest

from crossdomain.io import read_cloud, write_cloud

from .test_transfer_cli import CLASSES, _run, survey  # noqa: F401  (the module fixture)


def _args(d, out, *extra):
    return ["--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
            "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", out, *extra]


def _scan_las(scene, path):
    """The survey's cloud as a scanner's LAS 1.2 file: 0.1 mm grid, format 3, ASPRS ground/building."""
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    xyz = scene.cloud.xyz
    header.offsets, header.scales = np.floor(xyz.min(axis=0)) - 1.0, [0.0001] * 3
    header.vlrs.append(laspy.VLR(user_id="ScannerCo", record_id=7, description="station", record_data=b"st 3"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.classification = np.where(xyz[:, 2] < np.median(xyz[:, 2]), 2, 6).astype(np.uint8)
    las.write(str(path))
    back = laspy.read(str(path))
    return np.column_stack([back.x, back.y, back.z]), np.asarray(back.classification)


def test_las_re_export_keeps_grid_format_vlrs_and_input_classes(survey, capsys, tmp_path):  # noqa: F811
    import laspy

    d, scene = survey
    stored, classes_in = _scan_las(scene, tmp_path / "scan.las")
    args = _args(d, tmp_path / "out.las")
    args[1] = tmp_path / "scan.las"
    code, io = _run(capsys, *args)
    assert code == 0, io.err
    las = laspy.read(str(tmp_path / "out.las"))
    assert las.header.point_format.id == 3 and str(las.header.version) == "1.2"
    assert list(las.header.scales) == [0.0001] * 3
    np.testing.assert_array_equal(np.column_stack([las.x, las.y, las.z]), stored)  # not a point moved
    assert [bytes(v.record_data) for v in las.header.vlrs if v.user_id == "ScannerCo"] == [b"st 3"]
    np.testing.assert_array_equal(las["classification_in"], classes_in)
    labels = np.asarray(las["labels"])  # the name README, --help and info use
    assert (labels >= 0).sum() > 100
    np.testing.assert_array_equal(read_cloud(tmp_path / "out.las").fields["labels"], labels)


def test_resumed_votes_report_their_views_and_refuse_another_cloud(survey, capsys, tmp_path):  # noqa: F811
    d, scene = survey
    votes = tmp_path / "votes.npz"
    code, io = _run(capsys, *_args(d, tmp_path / "a.ply", "--votes", votes))
    assert code == 0, io.err
    n = len(scene.views)
    assert f"{n} views" in io.out and "resumed from" not in io.out
    code, io = _run(capsys, *_args(d, tmp_path / "b.ply", "--votes", votes))
    assert code == 0 and f", {n} views ({n} of them resumed from --votes)" in io.out, io.out
    # the same points in another order: refused in one line, nothing written
    order = np.random.default_rng(0).permutation(len(scene.cloud))
    write_cloud(scene.cloud[order], tmp_path / "shuffled.ply")
    args = _args(d, tmp_path / "c.ply", "--votes", votes)
    args[1] = tmp_path / "shuffled.ply"
    code, io = _run(capsys, *args)
    lines = io.err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and f"--votes {votes}: its votes were cast on another cloud" in lines[0]
    assert not (tmp_path / "c.ply").exists()


@pytest.mark.parametrize(("name", "content", "message"), [
    ("votes.txt", None, "--votes: expected a vote table file ending in .npz"),
    ("votes.npz", "x y z\n1 2 3\n", "not a vote table; expected a vote table (.npz) written by"),
])
def test_votes_that_are_not_a_vote_table_say_what_was_expected(survey, capsys, tmp_path, name, content,  # noqa: F811
                                                               message):
    d, _ = survey
    if content is not None:
        (tmp_path / name).write_text(content)
    code, io = _run(capsys, *_args(d, tmp_path / "x.ply", "--votes", tmp_path / name))
    lines = io.err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0] and "pickle" not in io.err, io.err


def test_min_votes_is_a_count_of_views(survey, capsys, tmp_path):  # noqa: F811
    d, _ = survey
    code, _ = _run(capsys, *_args(d, tmp_path / "one.ply"))
    assert code == 0
    code, io = _run(capsys, *_args(d, tmp_path / "two.ply", "--min-votes", "2"))
    assert code == 0, io.err
    one, two = (read_cloud(tmp_path / f"{k}.ply").fields for k in ("one", "two"))
    labelled = two["labels"] >= 0
    assert 0 < labelled.sum() < (one["labels"] >= 0).sum()
    assert (two["views"][labelled] >= 2).all()
    code, io = _run(capsys, *_args(d, tmp_path / "zero.ply", "--min-votes", "0"))
    assert code == 2 and "--min-votes" in io.err
