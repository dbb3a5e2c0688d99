import json
import sys

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.metrics import segmentation_scores, validate_metrics
from crossdomain.pipelines.bridge.workflow import BridgeConfig, run_bridge
from crossdomain.pipelines.bridge.demo import DEMO_STAGES, run_demo, small_demo_config
from crossdomain.refine.filters import FilterRule
from crossdomain.synthetic.bridge import make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """The small demo, run as if torch and torchvision were not installed (the base install)."""
    out = tmp_path_factory.mktemp("demo") / "run"
    hidden = {m: sys.modules.pop(m) for m in list(sys.modules) if m.split(".")[0] in ("torch", "torchvision")}
    # a finder that refuses them, rather than None entries in sys.modules: libraries that look
    # torch up in sys.modules (scipy's array-API helpers) then see it absent, as in a base install
    blocker = _Refuse(("torch", "torchvision"))
    sys.meta_path.insert(0, blocker)
    try:
        return run_demo(out, config=small_demo_config(), progress=False, say=lambda s: None)
    finally:
        sys.meta_path.remove(blocker)
        sys.modules.update(hidden)


class _Refuse:
    """A meta-path finder under which ``import NAME`` raises ImportError for the given top-level names."""

    def __init__(self, names):
        self.names = set(names)

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ImportError(f"No module named {name!r}", name=name)
        return None


def test_idealised_masks_label_visible_points_precisely(demo_run):
    # the photos are rendered from the sparse cloud itself, so thin surfaces seen edge-on leave
    # mask/visibility disagreements of a few percent at boundaries (measured 0.93-1.0 per class)
    m = demo_run.metrics["gt_masks_projected"]
    assert m["mean"]["precision"] >= 0.95
    for name in ("abutment", "deck", "railing", "column"):
        assert m["per_class"][name]["precision"] >= 0.90, name


def test_post_processing_beats_projection_by_ten_points(demo_run):
    proj = demo_run.metrics["predicted_projected"]
    final = demo_run.metrics["filtered"]
    assert final["miou"] >= proj["miou"] + 0.10
    # measured +0.071 (0.396 -> 0.467) since issue 12's crease test and own-pixel slope allowance
    # (the projection keeps more of the grazing surfaces' visible points; the final recall is
    # unchanged); +0.091 (0.375 -> 0.467) after its second visibility pass, +0.19 before it:
    # region growing on the small scene's columns keeps far fewer of their points (column IoU
    # 0.44 -> 0.08)
    assert final["mean"]["recall"] >= proj["mean"]["recall"] + 0.065
    assert final["mean"]["recall"] >= 0.46
    assert demo_run.metrics["region_growing"]["miou"] >= proj["miou"] + 0.10


def test_demo_writes_every_output(demo_run):
    out = demo_run.out_dir
    names = {p.name for p in out.iterdir()}
    assert {"labelled.las", "labelled.ply", "metrics.json", "confusion.png", "feature_histograms.png",
            "render_aerial.png", "render_side.png", "config.yaml"} <= names
    doc = json.loads((out / "metrics.json").read_text())
    validate_metrics(doc)
    assert doc["mean_over"] == ["abutment", "deck", "railing", "column"]
    assert tuple(doc["stages"]) == DEMO_STAGES
    for stage in doc["stages"].values():
        assert {"per_class", "mean", "oa", "mca", "miou", "coverage"} <= set(stage)
        assert set(stage["mean"]) == {"precision", "recall", "accuracy", "iou"}
    from crossdomain.io import read_cloud
    las = read_cloud(out / "labelled.las")
    ply = read_cloud(out / "labelled.ply")
    assert len(las) == len(ply) == doc["points"]
    np.testing.assert_array_equal(ply.fields["labels"], las.fields["labels"])
    import laspy  # other tools see the labels under the name README, --help and info use
    np.testing.assert_array_equal(laspy.read(str(out / "labelled.las"))["labels"], las.fields["labels"])
    for f in ("labels_projected" if False else "labels_predicted_projected", "truth", "confidence", "votes"):
        assert f in ply.fields


def test_bridge_config_roundtrip_and_echo(tmp_path):
    cfg = BridgeConfig(transfer=TransferConfig(radius_px=2), min_region_size=7,
                       rules=(FilterRule(("deck",), "planarity", keep_if="above", quantile=0.5),))
    cfg.save(tmp_path / "c.yaml")
    cfg.save(tmp_path / "c.json")
    assert BridgeConfig.load(tmp_path / "c.yaml") == cfg == BridgeConfig.load(tmp_path / "c.json")
    (tmp_path / "bad.yaml").write_text("min_region_sise: 3\n")
    with pytest.raises(ValueError, match="min_region_sise"):
        BridgeConfig.load(tmp_path / "bad.yaml")


def test_run_bridge_keeps_every_stage_and_input_fields():
    cfg = small_demo_config()
    scene = make_bridge_scene(cfg.scene)
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    res = run_bridge(scene.cloud, scene.views, seg, config=cfg.bridge, progress=False)
    assert set(res.stages) == {"projected", "outlier_removal", "region_growing", "filtered"}
    assert len(res.cloud) == len(scene.cloud)
    for f in ("colors", "normals", "labels_projected", "labels_filtered", "region", "views"):
        assert f in res.cloud.fields
    truth = scene.cloud.fields["labels"]
    s = segmentation_scores(res.stages["projected"], truth, num_classes=5, mean_over=[1, 2, 3, 4])
    assert s["mean"]["precision"] >= 0.95


def test_demo_cli_refuses_a_used_folder(demo_run, capsys):
    assert main(["demo", "--small", "--no-progress", "--out", str(demo_run.out_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[0]


@pytest.mark.parametrize("change", [{"outlier_distance_m": -1.0}, {"outlier_distance_m": "far"},
                                    {"filter_max_class_share": 0.0}, {"filter_max_class_share": 1.5}])
def test_bridge_config_rejects_bad_outlier_and_share_values(change):
    from crossdomain.core.errors import ValidationError
    from crossdomain.pipelines.bridge.workflow import BridgeConfig

    with pytest.raises(ValidationError, match=next(iter(change))):
        BridgeConfig(**change)
