"""hf:DIR segmenters: tiny random SegFormer / Mask2Former folders made with save_pretrained."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("transformers")

from crossdomain.core import ClassMap  # noqa: E402
from crossdomain.core.errors import FileFormatError, MissingDependencyError, UnsupportedFormatError, ValidationError  # noqa: E402
from crossdomain.segmenters import Tiling, get_segmenter  # noqa: E402
from crossdomain.segmenters.hf import HFSemanticSegmenter  # noqa: E402
from crossdomain.testing.hf_models import tiny_mask2former, tiny_sam, tiny_segformer  # noqa: E402

ADE_LIKE = {0: "wall", 1: "building", 2: "sky"}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    d = tmp_path_factory.mktemp("hf")
    return {"segformer": tiny_segformer(d / "segformer", ADE_LIKE),
            "mask2former": tiny_mask2former(d / "mask2former", {0: "person", 1: "car"}),
            "sam": tiny_sam(d / "sam")}


def _image(h=45, w=61, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_segformer_classes_come_from_id2label_with_background_in_front(folders):
    seg = get_segmenter(f"hf:{folders['segformer']}")
    assert isinstance(seg, HFSemanticSegmenter)
    assert seg.class_map.names == ("background", "wall", "building", "sky")
    out = seg.segment(_image())
    assert out.labels.shape == (45, 61) and out.labels.dtype == np.int32
    assert set(np.unique(out.labels)) <= {1, 2, 3}                     # the model never says background
    assert out.confidence.min() >= 1 / 3 - 1e-6 and out.confidence.max() <= 1


def test_segformer_labels_are_transformers_own_argmax(folders):
    """Our labels minus the background offset are what transformers' post-processing gives."""
    import torch
    from transformers import AutoImageProcessor, SegformerForSemanticSegmentation

    image = _image()
    model = SegformerForSemanticSegmentation.from_pretrained(str(folders["segformer"]), local_files_only=True).eval()
    processor = AutoImageProcessor.from_pretrained(str(folders["segformer"]), local_files_only=True)
    with torch.inference_mode():
        outputs = model(**processor(images=[image], return_tensors="pt"))
    expected = processor.post_process_semantic_segmentation(outputs, target_sizes=[image.shape[:2]])[0].numpy()
    ours = get_segmenter(f"hf:{folders['segformer']}").segment(image).labels
    np.testing.assert_array_equal(ours - 1, expected)


def test_segformer_scores_are_probabilities_with_a_zero_background(folders):
    seg = HFSemanticSegmenter(folders["segformer"], return_scores=True)
    scores = seg.segment(_image()).scores
    assert scores.shape == (4, 45, 61)
    np.testing.assert_array_equal(scores[0], 0.0)
    np.testing.assert_allclose(scores.sum(axis=0), 1.0, atol=1e-5)


def test_segformer_is_deterministic(folders):
    a = get_segmenter(f"hf:{folders['segformer']}").segment(_image(seed=3))
    b = get_segmenter(f"hf:{folders['segformer']}").segment(_image(seed=3))
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.confidence, b.confidence)


def test_segformer_tiles_large_photos(folders):
    """Pixels only the first tile covers get exactly that tile's result."""
    image = _image(40, 100, seed=1)
    tiling = Tiling(max_side_px=40, tile_px=40, overlap_px=10)
    tiled = get_segmenter(f"hf:{folders['segformer']}", tiling=tiling).segment(image)
    first = get_segmenter(f"hf:{folders['segformer']}").segment(np.ascontiguousarray(image[:, :40]))
    assert tiled.labels.shape == (40, 100)
    np.testing.assert_array_equal(tiled.labels[:, :30], first.labels[:, :30])
    np.testing.assert_allclose(tiled.confidence[:, :30], first.confidence[:, :30], atol=1e-6)


def test_remap_sums_the_scores_of_merged_classes_before_the_argmax(folders):
    """wall + building -> abutment: a pixel is abutment where wall + building outscore sky, not
    only where one of them alone won (the argmax of the model's own classes)."""
    spec = f"hf:{folders['segformer']}"
    image = _image(seed=2)
    own = HFSemanticSegmenter(folders["segformer"], return_scores=True).segment(image).scores   # bg, wall, building, sky
    mine = ClassMap(("background", "abutment", "sky"))
    merged = get_segmenter(spec, remap_to=mine, remap={"wall": "abutment", "building": "abutment"})
    assert merged.class_map == mine
    sums = np.stack([own[0], own[1] + own[2], own[3]])
    out = merged.segment(image)
    np.testing.assert_array_equal(out.labels, np.argmax(sums, axis=0))
    np.testing.assert_allclose(out.confidence, sums.max(axis=0), atol=1e-6)
    argmax_then_remap = np.array([0, 1, 1, 2])[np.argmax(own, axis=0)]
    assert (out.labels != argmax_then_remap).sum() > 50              # sky won alone, lost to wall + building
    assert [seg.labels.tolist() for seg in merged.segment_batch([image, image[:20]])] == \
        [out.labels.tolist(), merged.segment(image[:20]).labels.tolist()]
    only_sky = get_segmenter(spec, remap_to=ClassMap(("background", "sky"))).segment(image).labels
    np.testing.assert_array_equal(only_sky, (own[3] > own[:3].sum(axis=0)).astype(np.int32))


def test_class_map_renames_or_points_to_remap(folders):
    spec = f"hf:{folders['segformer']}"
    renamed = get_segmenter(spec, class_map=ClassMap(("background", "a", "b", "c")))
    assert renamed.class_map.names == ("background", "a", "b", "c")
    with pytest.raises(ValidationError, match="has 4 classes .*remap"):
        get_segmenter(spec, class_map=ClassMap(("background", "a")))


def test_mask2former_gives_instances_and_labels_by_the_highest_score(folders):
    from crossdomain.segmenters.hf import HFMaskSegmenter

    seg = get_segmenter(f"hf:{folders['mask2former']}")
    assert isinstance(seg, HFMaskSegmenter) and seg.class_map.names == ("background", "person", "car")
    seg.score_threshold = 0.0                                          # random weights: keep every query
    image = _image(50, 70)
    out = seg.segment(image)
    assert out.labels.shape == (50, 70) and out.instances
    scores = [m.score for m in out.instances]
    assert scores == sorted(scores, reverse=True)                      # highest first
    expected = np.zeros((50, 70), np.int32)
    for inst in reversed(out.instances):                               # the best writes last
        assert inst.mask.shape == (50, 70) and inst.label in (1, 2)
        expected[inst.mask] = inst.label
    np.testing.assert_array_equal(out.labels, expected)
    again = get_segmenter(f"hf:{folders['mask2former']}")
    again.score_threshold = 0.0
    np.testing.assert_array_equal(again.segment(image).labels, out.labels)


def test_mask2former_instance_scores_are_the_class_probabilities(folders):
    import torch

    seg = get_segmenter(f"hf:{folders['mask2former']}")
    seg.score_threshold = 0.0
    image = _image(50, 70)
    with torch.inference_mode():
        out = seg.model(**seg.processor(images=[image], return_tensors="pt"))
    probs = out.class_queries_logits[0].softmax(-1)
    score, label = probs.max(-1)
    kept = label < probs.shape[-1] - 1
    got = sorted(m.score for m in seg.segment(image).instances)
    np.testing.assert_allclose(got, sorted(score[kept].tolist()), rtol=1e-6)


def test_oneformer_runs_its_panoptic_task(tmp_path):
    from crossdomain.segmenters.hf import HFMaskSegmenter
    from crossdomain.testing.hf_models import tiny_oneformer

    seg = get_segmenter(f"hf:{tiny_oneformer(tmp_path / 'oneformer', {0: 'person', 1: 'car'})}")
    assert isinstance(seg, HFMaskSegmenter) and seg.model_type == "oneformer"
    assert seg.class_map.names == ("background", "person", "car")
    seg.score_threshold = 0.0
    out = seg.segment(_image(50, 70))
    assert out.labels.shape == (50, 70) and set(np.unique(out.labels)) <= {0, 1, 2}
    expected = np.zeros((50, 70), np.int32)
    for inst in reversed(out.instances):
        expected[inst.mask] = inst.label
    np.testing.assert_array_equal(out.labels, expected)


def test_wrong_folders_say_what_is_wrong(folders, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such model folder"):
        get_segmenter(f"hf:{tmp_path / 'nope'}")
    with pytest.raises(FileFormatError, match="no config.json"):
        get_segmenter(f"hf:{tmp_path}")
    with pytest.raises(UnsupportedFormatError, match="'sam' model, which is used as sam:DIR"):
        get_segmenter(f"hf:{folders['sam']}")
    with pytest.raises(UnsupportedFormatError, match="'segformer' model, which is used as hf:DIR"):
        get_segmenter(f"sam:{folders['segformer']}", class_map=ClassMap(("background", "a")))
    other = tmp_path / "bert"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"model_type": "bert"}))
    (other / "model.safetensors").write_bytes(b"")
    (other / "preprocessor_config.json").write_text("{}")
    with pytest.raises(UnsupportedFormatError, match="model type 'bert' is not a segmentation model"):
        get_segmenter(f"hf:{other}")
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("config.json", "preprocessor_config.json"):
        (broken / name).write_text((folders["segformer"] / name).read_text())
    (broken / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(FileFormatError, match="cannot load the segformer model"):
        get_segmenter(f"hf:{broken}")


def test_missing_extra_is_one_clear_error(folders, monkeypatch):
    monkeypatch.setitem(sys.modules, "transformers", None)             # import transformers raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'crossdomain\[hf\]'"):
        get_segmenter(f"hf:{folders['segformer']}")


def test_cuda_without_a_gpu_is_refused(folders):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(ValidationError, match="CUDA is not available"):
        get_segmenter(f"hf:{folders['segformer']}", device="cuda")


def test_importing_the_modules_loads_neither_torch_nor_transformers():
    code = ("import sys, crossdomain.segmenters.hf, crossdomain.segmenters.sam, crossdomain.transfer.prompts; "
            "print(sorted(m for m in ('torch', 'transformers') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
