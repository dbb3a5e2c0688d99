"""``crossdomain train``: a tiny run end to end, and bad input as one line + exit code 2."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.io.images import write_image, write_mask  # noqa: E402


@pytest.fixture
def dataset(tmp_path):
    photos, masks = tmp_path / "photos", tmp_path / "masks"
    photos.mkdir(), masks.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        image = rng.integers(0, 60, (36, 36, 3)).astype(np.uint8)
        labels = np.zeros((36, 36), np.int32)
        image[4:20, 8:24, 0] = 230
        labels[4:20, 8:24] = 1
        write_image(photos / f"IMG_{k}.png", image)
        write_mask(masks / f"IMG_{k}.png", labels)
    (tmp_path / "classes.txt").write_text("background\nred\n")
    return tmp_path


def args(d, *extra):
    return ["train", "--images", str(d / "photos"), "--masks", str(d / "masks"), "--classes", str(d / "classes.txt"),
            "--out", str(d / "model.pt"), "--model", "lraspp_mobilenet_v3_large", "--epochs", "2", "--steps-per-epoch", "1",
            "--batch-size", "2", "--crop", "32", "--lr", "1e-3", "--no-progress", *extra]


def test_train_smoke(dataset, capsys):
    assert main(args(dataset)) == 0
    out = capsys.readouterr().out
    assert "epoch 1/2  loss " in out and "epoch 2/2  loss " in out and "val mIoU " in out
    assert f"--segmenter torchvision:lraspp_mobilenet_v3_large:{dataset / 'model.pt'}" in out
    assert (dataset / "model.pt").is_file() and (dataset / "model.classes.json").is_file()
    assert main(["train", "--help"]) == 0
    assert "torchvision:MODEL:OUT" in capsys.readouterr().out


@pytest.mark.parametrize("change,match", [
    (lambda d: ["--images", str(d / "nowhere")], "nowhere: no such folder"),
    (lambda d: ["--masks", str(d / "photos" / "..")], "no mask for 3 of 3 images"),
    (lambda d: ["--classes", str(d / "none.txt")], "none.txt: no such class map file"),
    (lambda d: ["--device", "gpu"], "device: expected 'cpu', 'cuda' or 'cuda:N'"),
    (lambda d: ["--model", "unet"], "Invalid value for '--model'"),
])
def test_bad_input_exits_2(dataset, capsys, change, match):
    assert main(args(dataset, *change(dataset))) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("crossdomain: error:") and match in err and "\n" not in err
    assert not (dataset / "model.pt").exists()
