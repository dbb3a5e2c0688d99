"""SPEC strings: errors list the registered kinds; remapping; plug-ins; no torch at import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import UnsupportedFormatError, ValidationError
from crossdomain.segmenters import get_segmenter, list_segmenters, register_segmenter
from crossdomain.segmenters.registry import unregister_segmenter
from crossdomain.segmenters.callable import CallableSegmenter

KINDS = "hf, masks, pixel-rf, python, sam, torchvision"


@pytest.mark.parametrize("spec", ["", "masks", "masks:", "segformer:b0", "TORCHVISION:fcn_resnet50:pretrained", ":x"])
def test_bad_specs_list_the_kinds(spec):
    with pytest.raises(ValidationError, match=rf"segmenter spec {spec!r}: .*KIND one of {KINDS}"):
        get_segmenter(spec)


def test_non_string_spec():
    with pytest.raises(ValidationError, match="expected a string KIND:ARGUMENT, got int"):
        get_segmenter(3)  # type: ignore[arg-type]


def test_torchvision_spec_errors():
    with pytest.raises(ValidationError, match=r"unknown model 'resnet18'; expected one of \['deeplabv3_resnet50'"):
        get_segmenter("torchvision:resnet18:random")
    with pytest.raises(ValidationError, match=r"torchvision:fcn_resnet50: say which weights: .*:pretrained .*:random"):
        get_segmenter("torchvision:fcn_resnet50")
    with pytest.raises(ValidationError, match="device: expected 'cpu', 'cuda' or 'cuda:N', got 'tpu'"):
        get_segmenter("torchvision:fcn_resnet50:random", device="tpu")


def test_torchvision_random_spec_builds_untrained_model():
    pytest.importorskip("torch")
    seg = get_segmenter("torchvision:lraspp_mobilenet_v3_large:random")
    assert len(seg.class_map) == 21 and seg.segment(np.zeros((32, 40, 3), np.uint8)).labels.shape == (32, 40)


def test_list_segmenters_has_help():
    kinds = list_segmenters()
    assert {"hf", "masks", "pixel-rf", "python", "sam", "torchvision"} <= set(kinds)
    assert kinds["masks"].startswith("masks:DIR")


@pytest.fixture
def stripes():
    """A plug-in kind 'test-stripes' (labels = column index % 5), removed afterwards."""
    voc_like = ClassMap(("background", "person", "car", "bus", "dog"))
    register_segmenter("test-stripes", help="labels = column index % 5")(
        lambda arg, *, device, class_map, tiling: CallableSegmenter(
            lambda im: np.tile(np.arange(im.shape[1]) % 5, (im.shape[0], 1)).astype(np.int32), class_map=voc_like))
    yield
    unregister_segmenter("test-stripes")


def test_remap_to_the_users_classes(stripes):
    mine = ClassMap(("background", "worker", "vehicle"))
    seg = get_segmenter("test-stripes:x", remap_to=mine, remap={"person": "worker", "car": "vehicle", "bus": "vehicle"})
    assert seg.class_map is mine and seg.name == "test-stripes:x"
    assert seg.segment(np.zeros((1, 6, 3), np.uint8)).labels.tolist() == [[0, 1, 2, 2, 0, 0]]
    with pytest.raises(ValidationError, match="remap: target class 'truck' is not one of"):
        get_segmenter("test-stripes:x", remap_to=mine, remap={"car": "truck"})
    with pytest.raises(ValidationError, match="remap: source class 'cat' is not one of the segmenter's classes"):
        get_segmenter("test-stripes:x", remap_to=mine, remap={"cat": "worker"})
    with pytest.raises(ValidationError, match="give remap_to"):
        get_segmenter("test-stripes:x", remap={"car": "vehicle"})


def test_register_rejects_bad_kinds():
    with pytest.raises(ValidationError, match="without ':'"):
        register_segmenter("a:b", help="")


def test_importing_segmenters_loads_no_torch_or_sklearn():
    code = ("import sys, crossdomain.segmenters as s; s.get_segmenter; s.list_segmenters(); "
            "import crossdomain.segmenters.torchvision_models, crossdomain.segmenters.training, crossdomain.cli.train; "
            "print(sorted(m for m in ('torch', 'torchvision', 'sklearn') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_unknown_model_name_is_unsupported():
    from crossdomain.segmenters.torchvision_models import TorchvisionSegmenter
    with pytest.raises(UnsupportedFormatError, match="torchvision model 'unet'"):
        TorchvisionSegmenter("unet", num_classes=2)


def test_every_builtin_kind_gives_a_full_segmenter(tmp_path):
    from crossdomain.segmenters import Segmenter
    from crossdomain.segmenters.pixel_rf import train_pixel_classifier

    (tmp_path / "classes.txt").write_text("background\nx\n")
    image = np.zeros((4, 4, 3), np.uint8)
    image[:, 2:] = 255
    labels = np.array([[0, 0, 1, 1]] * 4)
    rf = train_pixel_classifier([image], [labels], class_map=ClassMap(("background", "x")), n_estimators=2)
    rf.save(tmp_path / "rf.joblib")
    for spec in (f"masks:{tmp_path}", f"pixel-rf:{tmp_path / 'rf.joblib'}", "python:numpy:zeros_like"):
        seg = get_segmenter(spec, class_map=ClassMap(("background", "x")))
        assert isinstance(seg, Segmenter) and seg.device == "cpu" and seg.name == spec
