"""Fine-tuning: the loss falls on a tiny learnable task; the saved files load as a segmenter."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError  # noqa: E402
from crossdomain.segmenters import get_segmenter  # noqa: E402
from crossdomain.segmenters.datasets import LabelledImage  # noqa: E402
from crossdomain.segmenters.training import TrainConfig, confusion_matrix, finetune_samples, mean_iou  # noqa: E402

CLASSES = ClassMap(("background", "red"))
FAST = dict(model="lraspp_mobilenet_v3_large", batch_size=2, crop_px=32, lr=1e-3)


def red_squares(n: int, seed: int = 0) -> list[LabelledImage]:
    """Dark noisy photos, each with a bright red 16 px square labelled 1."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        image = rng.integers(0, 60, (40, 40, 3)).astype(np.uint8)
        labels = np.zeros((40, 40), np.int32)
        y, x = rng.integers(0, 24, 2)
        image[y:y + 16, x:x + 16, 0] = 230
        labels[y:y + 16, x:x + 16] = 1
        out.append(LabelledImage(image, labels))
    return out


def test_loss_falls_over_twenty_steps(tmp_path):
    result = finetune_samples(red_squares(4), tmp_path / "m.pt", class_map=CLASSES, progress=False,
                              config=TrainConfig(**FAST, epochs=1, steps_per_epoch=20, val_fraction=0.0))
    losses = np.array(result.step_losses)
    assert losses.shape == (20,) and np.isfinite(losses).all()
    assert losses[-5:].mean() < 0.75 * losses[:5].mean(), losses.round(3)
    assert result.epochs[0].train_loss == pytest.approx(losses.mean()) and math.isnan(result.epochs[0].val_miou)


def test_saved_files_load_as_a_segmenter(tmp_path):
    seen = []
    result = finetune_samples(red_squares(4), tmp_path / "bridge.pt", class_map=CLASSES, progress=False, on_epoch=seen.append,
                              config=TrainConfig(**FAST, epochs=2, steps_per_epoch=1, val_fraction=0.5))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bridge.classes.json", "bridge.history.json", "bridge.pt"]
    assert [s.epoch for s in seen] == [1, 2] and all(0.0 <= s.val_miou <= 1.0 for s in seen)
    mious = [s.val_miou for s in seen]
    assert result.best_epoch == 1 + max(range(2), key=lambda i: (mious[i], i))
    state = torch.load(result.weights_path, weights_only=True)
    assert state["classifier.low_classifier.weight"].shape[0] == 2 and not any(k.startswith("aux") for k in state)
    history = json.loads(result.history_path.read_text())
    assert history["train_images"] == 2 and history["val_images"] == 2 and len(history["epochs"]) == 2
    seg = get_segmenter(f"torchvision:lraspp_mobilenet_v3_large:{result.weights_path}")
    assert seg.class_map.names == ("background", "red")
    assert seg.segment(np.zeros((40, 40, 3), np.uint8)).labels.shape == (40, 40)


def test_init_from_a_local_checkpoint_replaces_the_head(tmp_path):
    from crossdomain.segmenters.torchvision_models import build_semantic_model

    five = tmp_path / "five.pt"
    torch.save(build_semantic_model("lraspp_mobilenet_v3_large", num_classes=5).state_dict(), five)
    result = finetune_samples(red_squares(2), tmp_path / "two.pt", class_map=CLASSES, progress=False,
                              config=TrainConfig(**FAST, epochs=1, steps_per_epoch=1, val_fraction=0.0, init=str(five)))
    state = torch.load(result.weights_path, weights_only=True)
    assert state["classifier.high_classifier.weight"].shape[0] == 2
    # the backbone starts from the checkpoint, not from scratch: its first conv moved by one small step only
    before = torch.load(five, weights_only=True)["backbone.0.0.weight"]
    assert torch.allclose(state["backbone.0.0.weight"], before, atol=5e-3)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(FileFormatError, match="junk.pt: not a torch weights file"):
        finetune_samples(red_squares(2), tmp_path / "x.pt", class_map=CLASSES, progress=False,
                         config=TrainConfig(**FAST, epochs=1, steps_per_epoch=1, val_fraction=0.0, init=str(tmp_path / "junk.pt")))


def test_labels_outside_the_class_map(tmp_path):
    bad = [LabelledImage(np.zeros((8, 8, 3), np.uint8), np.full((8, 8), 2, np.int32))]
    with pytest.raises(ValidationError, match=r"labels 2..2 outside -1..1 of the class map"):
        finetune_samples(bad, tmp_path / "m.pt", class_map=CLASSES, progress=False,
                         config=TrainConfig(**FAST, epochs=1, steps_per_epoch=1, val_fraction=0.0))


@pytest.mark.parametrize("kwargs,error,match", [
    ({"batch_size": 1}, ValidationError, "batch_size: expected at least 2"),
    ({"model": "unet"}, UnsupportedFormatError, "torchvision model 'unet'"),
    ({"val_fraction": 1.5}, ValidationError, "val_fraction"),
    ({"lr": 0}, ValidationError, "lr"),
])
def test_config_validation(kwargs, error, match):
    with pytest.raises(error, match=match):
        TrainConfig(**kwargs)


def test_output_path_checks(tmp_path):
    with pytest.raises(ValidationError, match="expected a .pt file name"):
        finetune_samples(red_squares(1), tmp_path / "m.pth", class_map=CLASSES, config=TrainConfig(**FAST, val_fraction=0.0))
    with pytest.raises(FileNotFoundError, match="no such folder"):
        finetune_samples(red_squares(1), tmp_path / "no" / "m.pt", class_map=CLASSES, config=TrainConfig(**FAST, val_fraction=0.0))


def test_miou():
    truth = np.array([0, 0, 1, 1, -1, 2])
    pred = np.array([0, 1, 1, 1, 2, 0])
    cm = confusion_matrix(truth, pred, 3)
    assert cm.tolist() == [[1, 1, 0], [0, 2, 0], [1, 0, 0]]
    # IoU: class 0 = 1 / (2 + 2 - 1), class 1 = 2 / (3 + 2 - 2), class 2 = 0 / 1
    assert mean_iou(cm) == pytest.approx((1 / 3 + 2 / 3 + 0) / 3)
