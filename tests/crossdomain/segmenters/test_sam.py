"""sam:DIR: prompts, the majority-class rule, tiny random SAM / SAM 2 folders."""

import numpy as np
import pytest

from crossdomain.core import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.segmenters.sam import Prompts, SAMConfig, mask_class, point_prompts, spread_points

CLASSES = ClassMap(("background", "deck", "railing"))


def test_prompts_validate_shapes_and_labels():
    with pytest.raises(ValidationError, match="points_px: expected shape"):
        Prompts(points_px=[1.0, 2.0], point_labels=[1])
    with pytest.raises(ValidationError, match="2 points with 1 labels"):
        Prompts(points_px=[[0, 0], [1, 1]], point_labels=[1])
    with pytest.raises(ValidationError, match=">= 0"):
        Prompts(points_px=[[0, 0]], point_labels=[-1])
    with pytest.raises(ValidationError, match="finite"):
        Prompts(boxes_px=[[0, 0, np.nan, 1]], box_labels=[1])


def test_spread_points_covers_clusters_before_repeating_one():
    rng = np.random.default_rng(0)
    clusters = np.concatenate([rng.normal(c, 1.0, (50, 2)) for c in ((0, 0), (100, 0), (0, 100), (100, 100))])
    chosen = spread_points(clusters, 4)
    assert sorted(chosen // 50) == [0, 1, 2, 3]
    np.testing.assert_array_equal(spread_points(clusters, 4), chosen)        # deterministic
    assert spread_points(clusters[:3], 8).tolist() == [0, 1, 2]


def test_point_prompts_take_the_nearest_other_class_seeds_as_negatives():
    p = Prompts(points_px=[[0, 0], [10, 0], [1, 0], [50, 0]], point_labels=[1, 1, 2, 2])
    pts, kinds, seed = point_prompts(p, points_per_class=2, negatives_per_prompt=3)
    assert pts.shape == (4, 4, 2) and kinds.shape == (4, 4)
    first = seed.tolist().index(0)                                           # the prompt of seed 0 (class 1)
    assert kinds[first].tolist() == [1, 0, 0, -10]                           # two class-2 seeds, then padding
    assert pts[first, :3].tolist() == [[0, 0], [1, 0], [50, 0]]
    one_class = Prompts(points_px=[[0, 0]], point_labels=[1])
    assert point_prompts(one_class, points_per_class=2, negatives_per_prompt=2)[1].tolist() == [[1, -10, -10]]


def test_mask_class_is_the_majority_with_ties_to_the_own_seed():
    p = Prompts(points_px=[[0, 0], [1, 0], [2, 0], [3, 0]], point_labels=[1, 2, 2, 1])
    mask = np.zeros((1, 4), bool)
    mask[0, :2] = True
    assert mask_class(mask, p, own=0) == (1, 0.5)                            # 1 vs 1: the own seed's class
    assert mask_class(mask, p, own=1) == (2, 0.5)
    mask[0, 2] = True
    assert mask_class(mask, p, own=0) == (2, 2 / 3)
    assert mask_class(np.zeros((1, 4), bool), p) == (-1, 0.0)               # a grid mask with no seed
    assert mask_class(np.zeros((1, 4), bool), p, own=3) == (1, 1.0)          # SAM left the own seed out


def test_config_checks():
    with pytest.raises(ValidationError, match="grid_min_predicted_iou"):
        SAMConfig(grid_min_predicted_iou=2.0)
    with pytest.raises(ValidationError, match="points_per_class"):
        SAMConfig(points_per_class=0)


@pytest.fixture(scope="module")
def sam_folders(tmp_path_factory):
    pytest.importorskip("transformers")
    from crossdomain.testing.hf_models import tiny_sam, tiny_sam2

    d = tmp_path_factory.mktemp("sam")
    return {"sam": tiny_sam(d / "sam"), "sam2": tiny_sam2(d / "sam2")}


def _image(h=60, w=90, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


SEEDS = Prompts(points_px=[[10, 10], [14, 18], [20, 12], [70, 45], [80, 50]], point_labels=[1, 1, 1, 2, 2])


@pytest.mark.parametrize("kind", ["sam", "sam2"])
def test_sam_segments_from_labelled_seeds(sam_folders, kind):
    from crossdomain.segmenters import get_segmenter

    seg = get_segmenter(f"sam:{sam_folders[kind]}", class_map=CLASSES)
    assert seg.model_type == kind
    out = seg.segment(_image(), SEEDS)
    assert out.labels.shape == (60, 90) and out.confidence.shape == (60, 90)
    assert set(np.unique(out.labels)) <= {-1, 1, 2} and (out.labels >= 0).any()
    assert np.all(out.confidence[out.labels < 0] == 0) and out.confidence.max() <= 1
    again = get_segmenter(f"sam:{sam_folders[kind]}", class_map=CLASSES).segment(_image(), SEEDS)
    np.testing.assert_array_equal(again.labels, out.labels)                  # deterministic
    np.testing.assert_array_equal(again.confidence, out.confidence)


def test_one_class_of_seeds_gives_only_that_class(sam_folders):
    from crossdomain.segmenters.sam import SAMSegmenter

    seg = SAMSegmenter(sam_folders["sam"], class_map=CLASSES)
    out = seg.segment(_image(), Prompts(points_px=[[30, 30], [60, 20]], point_labels=[2, 2]))
    assert set(np.unique(out.labels)) <= {-1, 2} and (out.labels == 2).any()
    boxes = seg.segment(_image(), Prompts(boxes_px=[[5, 5, 40, 30]], box_labels=[1]))
    assert set(np.unique(boxes.labels)) <= {-1, 1}


def test_grid_masks_take_the_class_of_the_seeds_inside(sam_folders):
    from crossdomain.segmenters.sam import SAMSegmenter

    seg = SAMSegmenter(sam_folders["sam"], class_map=CLASSES, config=SAMConfig(grid_points_per_side=4, grid_min_predicted_iou=0.0))
    out = seg.segment(_image(), SEEDS)
    assert set(np.unique(out.labels)) <= {-1, 1, 2}
    cols, rows = SEEDS.points_px[:, 0].astype(int), SEEDS.points_px[:, 1].astype(int)
    assert (out.labels[rows, cols] >= 0).any()
    no_seeds = seg.segment(_image(), Prompts())
    assert (no_seeds.labels == -1).all()                                     # nothing can name a grid mask


def test_overlaps_go_to_the_higher_predicted_iou_and_majority_names_each_mask(sam_folders, monkeypatch):
    """The painting rule, with SAM's masks replaced by known ones."""
    from crossdomain.segmenters.sam import SAMSegmenter

    seg = SAMSegmenter(sam_folders["sam"], class_map=CLASSES, config=SAMConfig(points_per_class=2, negatives_per_prompt=0))
    H, W = 20, 30
    left = np.zeros((H, W), bool)
    left[:, :20] = True                      # holds seeds 0, 1 (class 1) and 2 (class 2): majority class 1
    right = np.zeros((H, W), bool)
    right[:, 15:] = True                     # holds seeds 2, 3 (class 2)
    prompts = Prompts(points_px=[[2, 5], [5, 5], [17, 5], [25, 5]], point_labels=[1, 1, 2, 2])
    masks = {0: (left, 0.9), 1: (left, 0.8), 2: (right, 0.95), 3: (right, 0.7)}

    def fake_decode(image, embeddings, *, points=None, kinds=None, boxes=None):
        seeds = [int(np.flatnonzero((prompts.points_px == p[0]).all(axis=1))[0]) for p in points]
        return [masks[s][0] for s in seeds], np.array([masks[s][1] for s in seeds]), None

    monkeypatch.setattr(seg, "_decode", fake_decode)
    monkeypatch.setattr(seg, "_full_mask", lambda logits, enc: logits)
    out = seg.segment(np.zeros((H, W, 3), np.uint8), prompts)
    assert (out.labels[:, :15] == 1).all() and (out.labels[:, 15:] == 2).all()   # right (0.95) wins the overlap
    np.testing.assert_allclose(out.confidence[:, :15], 0.9 * 2 / 3)
    np.testing.assert_allclose(out.confidence[:, 15:], 0.95)


def test_sam_refuses_to_run_without_classes_or_prompts(sam_folders):
    from crossdomain.segmenters import get_segmenter

    with pytest.raises(ValidationError, match="SAM has no classes of its own"):
        get_segmenter(f"sam:{sam_folders['sam']}")
    seg = get_segmenter(f"sam:{sam_folders['sam']}", class_map=CLASSES)
    with pytest.raises(ValidationError, match="needs labelled prompts"):
        seg.segment(_image())
    with pytest.raises(ValidationError, match="outside the class map"):
        seg.segment(_image(), Prompts(points_px=[[1, 1]], point_labels=[5]))
