"""torchvision segmenters with untrained weights on a small image: shapes, dtypes, weight files.

Every model is built once (weights=None, weights_backbone=None); the ResNet-101 ones are the
slow part, so each model runs one forward pass on a 64x48 image.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.core.errors import FileFormatError, ValidationError  # noqa: E402
from crossdomain.segmenters import get_segmenter  # noqa: E402
from crossdomain.segmenters.classes import class_map_from_categories  # noqa: E402
from crossdomain.segmenters.maskrcnn import INSTANCE_MODELS, MaskRCNNSegmenter  # noqa: E402
from crossdomain.segmenters.tiling import Tiling  # noqa: E402
from crossdomain.segmenters.torchvision_models import (SEMANTIC_MODELS, TorchvisionSegmenter, classes_path,  # noqa: E402
                                                       replace_head, write_class_map_json)

IMAGE = np.random.default_rng(0).integers(0, 256, (48, 64, 3)).astype(np.uint8)
CLASSES = ClassMap(("background", "deck", "railing"))


@pytest.fixture(scope="module")
def lraspp():
    torch.manual_seed(0)
    return TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=None, class_map=CLASSES)


@pytest.mark.parametrize("name", SEMANTIC_MODELS)
def test_semantic_model_shapes(name):
    torch.manual_seed(0)
    seg = TorchvisionSegmenter(name, weights=None, class_map=CLASSES, return_scores=True)
    assert not seg.model.training
    out = seg.segment(IMAGE)
    assert out.scores.shape == (3, 48, 64) and out.scores.dtype == np.float32
    np.testing.assert_allclose(out.scores.sum(axis=0), 1.0, atol=1e-5)      # softmax probabilities
    assert out.labels is None and seg.class_map is CLASSES


def test_labels_and_confidence_agree_with_scores(lraspp):
    out = lraspp.segment(IMAGE)
    probs = lraspp._scores(IMAGE[None])[0]
    assert out.labels.dtype == np.int32 and out.confidence.dtype == np.float32
    np.testing.assert_array_equal(out.labels, probs.argmax(axis=0))
    np.testing.assert_allclose(out.confidence, probs.max(axis=0), rtol=1e-6)


def test_imagenet_normalisation(lraspp):
    from crossdomain.segmenters._torch import to_normalised_batch

    x = to_normalised_batch(np.full((1, 2, 2, 3), 255, np.uint8), torch.device("cpu"))
    expected = (1.0 - np.array([0.485, 0.456, 0.406])) / np.array([0.229, 0.224, 0.225])
    np.testing.assert_allclose(x[0, :, 0, 0].numpy(), expected, rtol=1e-6)


def test_batch_matches_single_and_tiles_large_images(lraspp):
    big = np.random.default_rng(1).integers(0, 256, (70, 90, 3)).astype(np.uint8)
    seg = TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=None, class_map=CLASSES,
                               tiling=Tiling(max_side_px=64, tile_px=64, overlap_px=16))
    seg.model.load_state_dict(lraspp.model.state_dict())
    outs = seg.segment_batch([IMAGE, IMAGE[::-1].copy(), big])
    assert [o.shape for o in outs] == [(48, 64), (48, 64), (70, 90)]
    np.testing.assert_array_equal(outs[0].labels, seg.segment(IMAGE).labels)
    np.testing.assert_allclose(outs[1].confidence, seg.segment(IMAGE[::-1].copy()).confidence, atol=1e-5)


@pytest.mark.parametrize("name", INSTANCE_MODELS)
def test_maskrcnn_shapes(name):
    torch.manual_seed(0)
    seg = MaskRCNNSegmenter(name, weights=None, class_map=CLASSES, score_threshold=0.0, max_instances=5)
    out = seg.segment(IMAGE)
    assert out.labels.shape == (48, 64) and out.labels.dtype == np.int32
    assert out.confidence.dtype == np.float32 and 0.0 <= out.confidence.min() <= out.confidence.max() <= 1.0
    assert 0 < len(out.instances) <= 5
    scores = [m.score for m in out.instances]
    assert scores == sorted(scores, reverse=True)
    for m in out.instances:
        assert m.mask.shape == (48, 64) and m.mask.dtype == bool and 1 <= m.label < 3
    # each labelled pixel takes the class of the best instance covering it
    expected = np.zeros((48, 64), np.int32)
    for m in reversed(out.instances):
        expected[m.mask] = m.label
    np.testing.assert_array_equal(out.labels, expected)
    if name == INSTANCE_MODELS[0]:
        seg.score_threshold = 1.0
        none = seg.segment(IMAGE)
        assert none.instances == [] and not none.labels.any()
        # a photo larger than max_side_px runs downscaled; masks come back at full size
        seg.score_threshold, seg.max_side_px = 0.0, 32
        big = seg.segment_batch([IMAGE, IMAGE])
        assert [b.labels.shape for b in big] == [(48, 64), (48, 64)]
        assert all(m.mask.shape == (48, 64) for m in big[0].instances)


def test_weights_file_round_trip_with_class_map(tmp_path, lraspp):
    weights = tmp_path / "bridge.pt"
    torch.save(lraspp.model.state_dict(), weights)
    write_class_map_json(classes_path(weights), CLASSES, model_name="lraspp_mobilenet_v3_large")
    seg = get_segmenter(f"torchvision:lraspp_mobilenet_v3_large:{weights}")
    assert seg.class_map.names == CLASSES.names and seg.name == f"torchvision:lraspp_mobilenet_v3_large:{weights}"
    np.testing.assert_array_equal(seg.segment(IMAGE).labels, lraspp.segment(IMAGE).labels)
    # without the .classes.json the names are generic, the count comes from the weights
    classes_path(weights).unlink()
    assert get_segmenter(f"torchvision:lraspp_mobilenet_v3_large:{weights}").class_map.names == ("background", "class_1", "class_2")


def test_checkpoint_dict_with_model_key_loads(tmp_path, lraspp):
    weights = tmp_path / "ckpt.pth"
    torch.save({"model": lraspp.model.state_dict(), "epoch": 3}, weights)
    seg = TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights, class_map=CLASSES)
    np.testing.assert_array_equal(seg.segment(IMAGE).labels, lraspp.segment(IMAGE).labels)


def test_weights_of_another_model_name_the_file(tmp_path, lraspp):
    weights = tmp_path / "lraspp.pt"
    torch.save(lraspp.model.state_dict(), weights)
    with pytest.raises(FileFormatError, match=rf"{weights}: not weights of torchvision deeplabv3_mobilenet_v3_large"):
        TorchvisionSegmenter("deeplabv3_mobilenet_v3_large", weights=weights)
    with pytest.raises(FileFormatError, match=rf"{weights}: holds weights for 3 classes, the class map \(class_map argument\) has 2"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights, class_map=ClassMap(("background", "deck")))
    state = lraspp.model.state_dict()
    state["classifier.cbr.0.weight"] = torch.zeros(7, 7, 1, 1)
    torch.save(state, weights)
    with pytest.raises(FileFormatError, match=rf"{weights}: weights do not fit torchvision lraspp_mobilenet_v3_large with 3 classes: .*size mismatch"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights)
    state = dict(lraspp.model.state_dict())
    state["extra.weight"] = torch.zeros(1)
    torch.save(state, weights)
    with pytest.raises(FileFormatError, match=r"1 unexpected \(e.g. \['extra.weight'\]\)"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights)


def test_non_torch_file_is_a_file_format_error(tmp_path):
    bad = tmp_path / "weights.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(FileFormatError, match=rf"{bad}: not a torch weights file"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=bad)
    torch.save([1, 2, 3], bad)
    with pytest.raises(FileFormatError, match=r"expected a state dict"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=bad)
    with pytest.raises(FileNotFoundError, match="no such weights file"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=tmp_path / "missing.pt")


def test_untrained_needs_a_class_count():
    with pytest.raises(ValidationError, match="give class_map or num_classes"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=None)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on a machine without CUDA")
def test_cuda_without_a_gpu_is_a_clear_error():
    with pytest.raises(ValidationError, match=r"device: 'cuda' requested but CUDA is not available"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", num_classes=2, device="cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_matches_cpu(lraspp):  # pragma: no cover - runs on GPU machines only
    seg = TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=None, class_map=CLASSES, device="cuda")
    seg.model.load_state_dict(lraspp.model.state_dict())
    np.testing.assert_allclose(seg.segment(IMAGE).confidence, lraspp.segment(IMAGE).confidence, atol=1e-3)


def test_pretrained_class_maps_are_unique_and_named():
    from torchvision.models import get_model_weights

    voc = class_map_from_categories(get_model_weights("deeplabv3_resnet50").DEFAULT.meta["categories"])
    assert len(voc) == 21 and voc.names[0] == "background" and voc.index("person") == 15
    coco = class_map_from_categories(get_model_weights("maskrcnn_resnet50_fpn").DEFAULT.meta["categories"])
    assert len(coco) == 91 and coco.index("person") == 1 and coco.names[12] == "unused_12"


@pytest.mark.parametrize("name", ["lraspp_mobilenet_v3_large", "deeplabv3_mobilenet_v3_large"])
def test_replace_head_gives_the_new_class_count(name):
    from crossdomain.segmenters.torchvision_models import build_semantic_model

    model = replace_head(build_semantic_model(name, num_classes=21, aux_loss=True), name, 4).eval()
    assert model.aux_classifier is None
    with torch.inference_mode():
        assert model(torch.zeros(1, 3, 32, 32))["out"].shape == (1, 4, 32, 32)


def test_checkpoints_without_batchnorm_counters_load(tmp_path, lraspp):
    """Checkpoints of frozen-BatchNorm models (torchvision's pretrained Mask R-CNN v1) have no
    num_batches_tracked entries; they must still load, and give the same output."""
    state = {k: v for k, v in lraspp.model.state_dict().items() if not k.endswith("num_batches_tracked")}
    assert len(state) < len(lraspp.model.state_dict())
    weights = tmp_path / "frozen_bn.pt"
    torch.save(state, weights)
    seg = TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights, class_map=CLASSES)
    np.testing.assert_array_equal(seg.segment(IMAGE).labels, lraspp.segment(IMAGE).labels)
    del state["classifier.cbr.0.weight"]
    torch.save(state, weights)
    with pytest.raises(FileFormatError, match=r"1 missing \(e.g. \['classifier.cbr.0.weight'\]\)"):
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=weights, class_map=CLASSES)


def test_a_text_file_as_weights_says_what_file_was_expected(tmp_path, capsys):
    from crossdomain.cli.main import main
    from crossdomain.core import PinholeCamera, Rigid3
    from crossdomain.io import write_image
    from crossdomain.io.cameras import Rig, RigView, write_rig

    write_image(tmp_path / "a.png", np.zeros((4, 6, 3), np.uint8))
    cam = PinholeCamera(width=6, height=4, fx=5.0, fy=5.0, cx=2.5, cy=1.5)
    write_rig(tmp_path / "r.json", Rig((RigView("a.png", cam, Rigid3.identity()),)))
    notes = tmp_path / "weights.txt"
    notes.write_text("learning rate 0.01\nepochs 5\n")
    with pytest.raises(FileFormatError, match="not a torch weights file; expected a PyTorch state dict") as err:
        TorchvisionSegmenter("lraspp_mobilenet_v3_large", weights=notes)
    assert "weights_only" not in str(err.value)
    code = main(["transfer", "--cloud", str(tmp_path / "c.ply"), "--rig", str(tmp_path / "r.json"),
                 "--images", str(tmp_path), "--out", str(tmp_path / "o.ply"), "--no-progress",
                 "--segmenter", f"torchvision:lraspp_mobilenet_v3_large:{notes}", "--classes", "bg,a"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "expected a PyTorch state dict" in err[0] and "weights_only" not in err[0]
