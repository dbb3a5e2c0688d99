"""The demo scene's idealised masks projected with the automatic visibility rule.

The demo's photos and masks are rendered from the cloud itself with a 2-px square splat at any
depth, so every silhouette in a mask is 2 px wider than the cloud's samples; a rule that adds
only the samples' own margin (half a gap, about 1 px on the columns) leaves a thin band of
background points behind each silhouette labelled with the occluder. The renderer's own
radius (2) gives 0.999 precision; these are the automatic rule's figures.
"""

import numpy as np

from crossdomain.metrics import segmentation_scores
from crossdomain.pipelines.demo import DemoConfig
from crossdomain.synthetic.bridge import make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig, transfer_labels


def test_ground_truth_masks_projected_on_the_default_scene():
    scene = make_bridge_scene(DemoConfig().scene)
    cm, truth = scene.class_map, scene.cloud.fields["labels"].astype(np.int64)
    masks = PrecomputedSegmentations(cm, {v.name: v.mask for v in scene.views})

    def score(config):
        res = transfer_labels(scene.cloud, scene.views, masks, config=config, progress=False)
        return segmentation_scores(res.cloud.fields["labels"], truth, num_classes=len(cm), class_names=cm.names,
                                   mean_over=list(range(1, len(cm))), seen=res.cloud.fields["views"] > 0)

    auto = score(TransferConfig())
    assert auto["mean"]["precision"] >= 0.97
    assert min(auto["per_class"][c]["precision"] for c in cm.names[1:]) >= 0.92
    assert auto["mean"]["recall"] >= 0.63                   # the old per-view radius: 0.602
    renderer = score(TransferConfig(radius_px=2))           # the masks' own splat
    assert renderer["mean"]["precision"] >= 0.99
    assert min(renderer["per_class"][c]["precision"] for c in cm.names[1:]) >= 0.97
