"""The demo scene's idealised masks projected: with the exact visibility, and with the automatic rule.

The photos and masks are ray cast from the scene's analytic surfaces (crossdomain.synthetic.raycast):
each mask is what an ideal segmenter gives. With the exact visibility of the points
(``BridgeScene.visible``) the masks projected are right but for the pixels a surface covers only
partly. The automatic z-buffer rule estimates that visibility from the points alone; its
remaining errors are boundary leaks (points hidden within about a pixel of a nearer silhouette,
which its samples leave uncovered) and the views of scan position 3, 0.8 m in front of a column
whose samples (6.5 cm apart) lie about 19 px apart there, more than the rule's largest gap (16 px).

Runs the default demo scene (275,174 points, 12 photos of 320x240): about 4 s to build, 3 s for
the exact visibility, a few seconds of transfer.
"""

import numpy as np
import pytest

from crossdomain.geometry import project_points
from crossdomain.metrics import segmentation_scores
from crossdomain.pipelines.demo import DemoConfig
from crossdomain.synthetic.bridge import make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig, transfer_labels


@pytest.fixture(scope="module")
def scene():
    return make_bridge_scene(DemoConfig().scene)


def _scores(scene, votes):
    cm, truth = scene.class_map, scene.cloud.fields["labels"].astype(np.int64)
    seen = votes.sum(axis=1) > 0
    labels = np.where(seen, votes.argmax(axis=1), -1)
    return segmentation_scores(labels, truth, num_classes=len(cm), class_names=cm.names,
                               mean_over=list(range(1, len(cm))), seen=seen)


def _min_precision(s, scene):
    return min(s["per_class"][c]["precision"] for c in scene.class_map.names[1:])


@pytest.fixture(scope="module")
def automatic(scene):
    cm = scene.class_map
    res = transfer_labels(scene.cloud, scene.views, PrecomputedSegmentations(cm, {v.name: v.mask for v in scene.views}),
                          config=TransferConfig(), progress=False)
    return res


def test_ground_truth_masks_with_exact_visibility_on_the_default_scene(scene):
    votes = np.zeros((len(scene.cloud), len(scene.class_map)))
    for k, v in enumerate(scene.views):
        rows = np.flatnonzero(scene.visible(k))
        proj = project_points(v.camera, v.cam_from_world, scene.cloud.xyz[rows])
        np.add.at(votes, (rows, v.mask[proj.rows, proj.cols]), 1.0)
    s = _scores(scene, votes)
    assert s["mean"]["precision"] >= 0.99                    # measured: 0.995
    assert _min_precision(s, scene) >= 0.97                  # measured: 0.986 (abutment)


def test_ground_truth_masks_with_the_automatic_rule_on_the_default_scene(scene, automatic):
    res = automatic
    cm, truth = scene.class_map, scene.cloud.fields["labels"].astype(np.int64)
    s = segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                            mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)
    assert s["mean"]["precision"] >= 0.95                    # measured: 0.956
    assert _min_precision(s, scene) >= 0.85                  # measured: 0.857 (column)
    assert s["mean"]["recall"] >= 0.60                       # measured: 0.605
    # without the three photos next to the column the rule's boundary leaks remain
    near = [v for v in scene.views if v.scan_index != 3]
    res = transfer_labels(scene.cloud, near, PrecomputedSegmentations(cm, {v.name: v.mask for v in near}),
                          config=TransferConfig(), progress=False)
    s = segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                            mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)
    assert s["mean"]["precision"] >= 0.975                   # measured: 0.981
    assert _min_precision(s, scene) >= 0.95                  # measured: 0.957 (column)


@pytest.mark.xfail(strict=True, reason="issue 12's target for the automatic rule, not reached: boundary leaks "
                                       "and a column sampled sparser than the rule's largest gap (module docstring)")
def test_issue_target_for_the_automatic_rule(scene, automatic):
    res = automatic
    cm, truth = scene.class_map, scene.cloud.fields["labels"].astype(np.int64)
    s = segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                            mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)
    assert s["mean"]["precision"] >= 0.99 and _min_precision(s, scene) >= 0.97
