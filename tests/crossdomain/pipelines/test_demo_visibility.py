"""The demo scene's idealised masks projected: with the exact visibility, and with the automatic rule.

The photos and masks are ray cast from the scene's analytic surfaces (crossdomain.synthetic.raycast):
each mask is what an ideal segmenter gives. With the exact visibility of the points
(``BridgeScene.visible``) the masks projected are right but for the pixels a surface covers only
partly. The automatic z-buffer rule estimates that visibility from the points alone (with the
cloud's normals: the tangent-plane margin test, the crease test and the own-pixel slope
allowance of crossdomain.transfer.visibility). Its leaks at creases, where a nearer surface
meets the hidden one (ground behind a column's or an abutment's foot, the deck's underside
behind a column's top), are closed by the crease test: the nearer surface's samples there lie
within tol(d) of the hidden point's tangent plane, but the hidden point lies behind theirs.
What is left is mostly wrong labels of truly visible points in pixels a surface covers only
partly (the exact visibility has them too) and the deck's and the columns' silhouettes. The
three photos of scan position 3, 0.8 m in front of a column whose samples (6.5 cm apart) lie
about 19 px apart there, are closed at scale 32 and leak no more than the others.

Runs the default demo scene (275,174 points, 12 photos of 320x240): about 4 s to build, 3 s for
the exact visibility, a few seconds of transfer.
"""

import numpy as np
import pytest

from crossdomain.geometry import project_points
from crossdomain.metrics import segmentation_scores
from crossdomain.pipelines.bridge.demo import DemoConfig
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
    assert s["mean"]["precision"] >= 0.99                    # measured: 0.991
    assert _min_precision(s, scene) >= 0.975                 # measured: 0.980 (abutment)
    assert s["mean"]["recall"] >= 0.60                       # measured: 0.611
    # without the three photos next to the column: the same crease leaks
    near = [v for v in scene.views if v.scan_index != 3]
    res = transfer_labels(scene.cloud, near, PrecomputedSegmentations(cm, {v.name: v.mask for v in near}),
                          config=TransferConfig(), progress=False)
    s = segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                            mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)
    assert s["mean"]["precision"] >= 0.99                    # measured: 0.991
    assert _min_precision(s, scene) >= 0.975                 # measured: 0.980 (abutment)


def test_issue_target_for_the_automatic_rule(scene, automatic):
    """Issue 12's target, with the cloud's normals: mean precision >= 0.99, no class below 0.97."""
    res = automatic
    cm, truth = scene.class_map, scene.cloud.fields["labels"].astype(np.int64)
    s = segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                            mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)
    assert s["mean"]["precision"] >= 0.99 and _min_precision(s, scene) >= 0.97   # measured: 0.991, 0.980
