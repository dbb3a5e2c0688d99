"""``crossdomain transfer`` on inputs a new user tries: an empty cloud, output folders that do
not exist yet, bad output paths; what ``--help`` and the per-view lines say."""

import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.io import write_cloud

from .test_transfer_cli import CLASSES, _run, survey  # noqa: F401  (the module fixture)


def _args(d, cloud, out, *extra):
    return ["--cloud", cloud, "--rig", d / "rig.json", "--images", d / "photos",
            "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", out, *extra]


@pytest.mark.parametrize("name,extra", [("empty.ply", []), ("empty.las", ["--tile-size", "4"])])
def test_an_empty_cloud_is_one_line_and_exit_2_before_anything_is_written(survey, capsys, tmp_path, name,  # noqa: F811
                                                                          extra):
    d, _ = survey
    write_cloud(PointCloud(np.zeros((0, 3))), tmp_path / name)
    out = tmp_path / "run" / "labelled.las"
    out.parent.mkdir()
    with _no_warnings():
        code, io = _run(capsys, *_args(d, tmp_path / name, out, *extra))
    assert code == 2 and not io.out
    assert io.err == f"crossdomain: error: --cloud: {tmp_path / name} holds no points; nothing to label (nothing written)\n"
    assert list(out.parent.iterdir()) == []


class _no_warnings:
    """Fail on any warning raised inside (the empty cloud printed 40 UserWarnings before)."""

    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings(record=True)
        self.caught = self._catch.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        self._catch.__exit__(*exc)
        assert not self.caught, [str(w.message) for w in self.caught]


def test_out_in_a_new_folder_is_created_like_lanes_and_incremental_do(survey, capsys, tmp_path):  # noqa: F811
    d, scene = survey
    out = tmp_path / "runs" / "today" / "labelled.ply"
    code, io = _run(capsys, *_args(d, d / "cloud.ply", out, "--votes", tmp_path / "tables" / "votes.npz"))
    assert code == 0, io.err
    assert out.is_file() and (tmp_path / "tables" / "votes.npz").is_file() and out.with_suffix(".run.json").is_file()


def test_a_bad_output_path_is_one_line_without_errno_and_writes_nothing(survey, capsys, tmp_path):  # noqa: F811
    d, _ = survey
    (tmp_path / "taken").write_text("a file")
    for out, message in ((tmp_path / "taken" / "labelled.ply", f"--out: {tmp_path / 'taken'} is a file, not a folder"),
                         (tmp_path, f"--out: {tmp_path} is a folder; expected a file path")):
        code, io = _run(capsys, *_args(d, d / "cloud.ply", out))
        assert code == 2 and io.err == f"crossdomain: error: {message}\n" and "Errno" not in io.err
    code, io = _run(capsys, *_args(d, d / "cloud.ply", tmp_path / "ok.ply", "--metrics", tmp_path / "taken" / "m.json"))
    assert code == 2 and io.err.startswith("crossdomain: error: --metrics:") and not (tmp_path / "ok.ply").exists()


def test_no_progress_bars_when_stderr_is_no_terminal(survey, capsys, tmp_path):  # noqa: F811
    from crossdomain.cli.main import main

    d, _ = survey
    code = main(["transfer", *map(str, _args(d, d / "cloud.ply", tmp_path / "a.ply", "--no-report"))])
    io = capsys.readouterr()
    assert code == 0 and io.err == ""                  # progress is on by default; a log gets no bars
