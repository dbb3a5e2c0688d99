"""Each bad input a new user meets is one line on stderr and exit code 2, in the CLI's own terms."""

from __future__ import annotations

import sys
import urllib.error

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core import PinholeCamera, PointCloud, Rigid3
from crossdomain.io import write_cloud, write_image, write_mask
from crossdomain.io.cameras import Rig, RigView, write_rig


@pytest.fixture
def survey(tmp_path):
    """One 16x12 photo of a 5-point cloud, its mask, a rig file: enough to reach each check."""
    cam = PinholeCamera(width=16, height=12, fx=10.0, fy=10.0, cx=7.5, cy=5.5)
    write_rig(tmp_path / "rig.json", Rig((RigView("a.png", cam, Rigid3.identity()),)))
    (tmp_path / "photos").mkdir()
    (tmp_path / "masks").mkdir()
    write_image(tmp_path / "photos" / "a.png", np.full((12, 16, 3), 90, np.uint8))
    write_mask(tmp_path / "masks" / "a.png", np.ones((12, 16), np.int32))
    write_cloud(PointCloud([[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.0, 0.1, 2.0], [0.2, 0.1, 2.0], [0.1, 0.2, 2.0]]),
                tmp_path / "cloud.ply")
    return tmp_path


def transfer_args(d, *extra, segmenter=None):
    return ["transfer", "--cloud", str(d / "cloud.ply"), "--rig", str(d / "rig.json"), "--images", str(d / "photos"),
            "--segmenter", segmenter or f"masks:{d / 'masks'}", "--out", str(d / "out.ply"), "--no-progress", *extra]


def one_line_exit_2(capsys, argv) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_transfer_works_on_the_fixture(survey, capsys):
    assert main(transfer_args(survey, "--classes", "background,thing")) == 0, capsys.readouterr().err


def test_messages_name_flags_not_python_parameters(survey, capsys):
    line = one_line_exit_2(capsys, transfer_args(survey))  # masks without a class list
    assert "--classes" in line and "class_map" not in line
    line = one_line_exit_2(capsys, transfer_args(survey, "--classes", "background,thing", "--min-agreement", "1.5"))
    assert line.startswith("crossdomain: error: --min-agreement:") and "min_agreement" not in line
    table = survey / "five.txt"
    table.write_text("1 2 3 4 5\n6 7 8 9 10\n")
    line = one_line_exit_2(capsys, ["info", str(table)])
    assert "give --columns (e.g." in line and "columns=" not in line


def test_missing_and_folder_clouds(survey, capsys, tmp_path):
    assert one_line_exit_2(capsys, ["info", str(tmp_path / "nope.las")]) == \
        f"crossdomain: error: {tmp_path / 'nope.las'}: no such file"
    (tmp_path / "somedir").mkdir()
    (tmp_path / "dir.ply").mkdir()
    for folder in ("somedir", "dir.ply"):
        line = one_line_exit_2(capsys, [*transfer_args(survey, "--classes", "background,thing")[:1], "--cloud",
                                        str(tmp_path / folder), *transfer_args(survey, "--classes", "background,thing")[3:]])
        assert f"{tmp_path / folder}: is a folder, expected a point-cloud file" in line
        assert "Errno" not in line and "(none)" not in line


def test_demo_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    assert one_line_exit_2(capsys, ["demo", "--small", "--out", str(f)]) == \
        f"crossdomain: error: --out: {f} is a file; give a folder (new or empty)"
    assert f.read_text() == "x"


def test_colmap_model_files_are_not_clouds(tmp_path, capsys):
    import pycolmap

    rec = pycolmap.Reconstruction()
    rec.add_point3D(np.array([1.0, 2.0, 3.0]), pycolmap.Track(), np.array([10, 20, 30], np.uint8))
    model = tmp_path / "sparse" / "0"
    model.mkdir(parents=True)
    rec.write_binary(str(model))
    rec.write_text(str(model))
    for name in ("points3D.bin", "points3D.txt", "cameras.bin"):
        line = one_line_exit_2(capsys, ["info", str(model / name)])
        assert line == (f"crossdomain: error: {model / name}: a file of the COLMAP model in {model}, not a point cloud "
                        f"on its own; give the model folder {model}")


def test_kitti_bin_must_hold_finite_float32_points(tmp_path, capsys):
    scan = np.array([[1.0, 2.0, 3.0, 0.5], [np.nan, 1.0, 1.0, 0.2], [1.0, np.inf, 1.0, 0.1]], np.float32)
    scan.tofile(tmp_path / "bad.bin")
    line = one_line_exit_2(capsys, ["info", str(tmp_path / "bad.bin")])
    assert "2 of 3 points hold NaN or infinite values; not a KITTI scan" in line
    scan[:, :2].tofile(tmp_path / "short.bin")  # 24 bytes
    assert "24 bytes is not a whole number of points" in one_line_exit_2(capsys, ["info", str(tmp_path / "short.bin")])
    scan[:1].tofile(tmp_path / "good.bin")
    assert main(["info", str(tmp_path / "good.bin")]) == 0


def test_prelabel_help_points_at_the_layouts_above(capsys):
    assert main(["prelabel-rgbd", "--help"]) == 0
    out = capsys.readouterr().out
    assert "see below" not in out and "Dataset layout (listed above)" in out
    assert out.index("Layouts (--format)") < out.index("--format [")


@pytest.mark.parametrize("command", ["transfer", "prelabel-rgbd"])
def test_help_documents_the_torchvision_specs_the_cli_accepts(command, capsys):
    assert main([command, "--help"]) == 0
    out = "".join(capsys.readouterr().out.split())  # help wraps anywhere
    assert "torchvision:NAME:WEIGHTS_FILE|pretrained|random" in out and "NAME[" not in out


def test_torchvision_spec_without_weights_says_which_forms(survey, capsys):
    pytest.importorskip("torchvision")
    line = one_line_exit_2(capsys, transfer_args(survey, segmenter="torchvision:lraspp_mobilenet_v3_large"))
    for form in (":PATH", ":pretrained", ":random"):
        assert f"torchvision:lraspp_mobilenet_v3_large{form}" in line


def test_without_torch_a_torchvision_spec_names_the_extra(survey, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # as if not installed: import torch raises ImportError
    monkeypatch.setitem(sys.modules, "torchvision", None)
    line = one_line_exit_2(capsys, transfer_args(survey, segmenter="torchvision:deeplabv3_resnet50:random"))
    assert line == ("crossdomain: error: segmenter spec torchvision:deeplabv3_resnet50:random needs PyTorch and "
                    "torchvision (torch is not installed): pip install 'crossdomain[torch]'")


@pytest.fixture
def offline_torch_cache(tmp_path, monkeypatch):
    """An empty torch cache and no network."""
    torch_hub = pytest.importorskip("torch.hub")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch-home"))

    def no_network(url, *args, **kwargs):
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    monkeypatch.setattr(torch_hub, "download_url_to_file", no_network)
    return tmp_path / "torch-home" / "hub" / "checkpoints"


def test_pretrained_weights_offline_say_where_they_belong(survey, capsys, offline_torch_cache):
    from torchvision.models import get_model_weights

    url = get_model_weights("lraspp_mobilenet_v3_large").DEFAULT.url
    line = one_line_exit_2(capsys, transfer_args(survey, segmenter="torchvision:lraspp_mobilenet_v3_large:pretrained"))
    assert f"not in the local torch cache ({offline_torch_cache / url.rsplit('/', 1)[1]})" in line
    assert "Temporary failure in name resolution" in line and "give a local weights file instead of 'pretrained'" in line


def test_train_init_pretrained_offline(tmp_path, capsys, offline_torch_cache):
    (tmp_path / "photos").mkdir()
    (tmp_path / "masks").mkdir()
    for k in range(3):
        write_image(tmp_path / "photos" / f"{k}.png", np.full((32, 32, 3), 40 * k, np.uint8))
        write_mask(tmp_path / "masks" / f"{k}.png", np.eye(32, dtype=np.int32))
    (tmp_path / "classes.txt").write_text("background\nline\n")
    line = one_line_exit_2(capsys, ["train", "--images", str(tmp_path / "photos"), "--masks", str(tmp_path / "masks"),
                                    "--classes", str(tmp_path / "classes.txt"), "--out", str(tmp_path / "m.pt"),
                                    "--model", "lraspp_mobilenet_v3_large", "--init", "pretrained", "--epochs", "1",
                                    "--crop", "32", "--no-progress"])
    assert "pretrained weights of lraspp_mobilenet_v3_large are not in the local torch cache" in line


def test_a_text_file_as_weights_says_what_was_expected(survey, capsys):
    pytest.importorskip("torch")
    weights = survey / "notes.pt"
    weights.write_text("hello\n")
    line = one_line_exit_2(capsys, transfer_args(survey, segmenter=f"torchvision:lraspp_mobilenet_v3_large:{weights}"))
    assert line.startswith(f"crossdomain: error: {weights}: not a torch weights file; expected a PyTorch state dict "
                           "saved with torch.save")
    assert "weights_only" not in line and "(101)" not in line


@pytest.mark.parametrize("command", ["train3d", "predict3d"])
def test_without_torch_the_3d_network_commands_name_the_extra(tmp_path, capsys, monkeypatch, command):
    monkeypatch.setitem(sys.modules, "torch", None)
    monkeypatch.setitem(sys.modules, "torchvision", None)
    (tmp_path / "c.ply").write_text("")
    args = [command, str(tmp_path / "c.ply"), "--out", str(tmp_path / "m.pt")]
    if command == "predict3d":
        args += ["--model", str(tmp_path / "m.pt")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"crossdomain: error: crossdomain {command} needs PyTorch and torchvision (torch is not installed): "
                   "pip install 'crossdomain[torch]'")
