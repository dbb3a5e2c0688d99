"""The bridge workflow with the Python API, from files on disk to a labelled, scored cloud.

Run: python examples/bridge_from_photos.py [OUT_DIR]

Part 1 stands in for your own survey: it writes the built-in synthetic bridge as a user would
have it — a LAS cloud, photos, a rig file (camera + pose per photo) and hand-drawn masks for two
photos. Part 2 is what you run on your own data: read the files, train a pixel classifier on the
two masks, label the cloud through every photo, refine in 3D and score each stage.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import crossdomain
from crossdomain.io import read_cloud, read_image, read_mask, write_cloud, write_image, write_mask
from crossdomain.io.cameras import Rig, RigView, read_rig, write_rig
from crossdomain.metrics import segmentation_scores
from crossdomain.pipelines.bridge import BridgeConfig, run_bridge, small_demo_config
from crossdomain.segmenters.pixel_rf import train_pixel_classifier
from crossdomain.synthetic.bridge import BRIDGE_CLASSES, BridgeSceneConfig, make_bridge_scene


def write_survey(folder: Path, scene_config: BridgeSceneConfig) -> None:
    """Part 1: a survey on disk (cloud.las with ground truth, photos/, masks/, rig.json)."""
    scene = make_bridge_scene(scene_config)
    (folder / "photos").mkdir(parents=True, exist_ok=True)
    (folder / "masks").mkdir(exist_ok=True)
    write_cloud(scene.cloud, folder / "cloud.las", class_map=BRIDGE_CLASSES)
    views = []
    for i, v in enumerate(scene.views):
        write_image(folder / "photos" / f"{v.name}.png", v.image)
        if i in (1, len(scene.views) // 2 + 1):  # the two photos someone annotated by hand
            write_mask(folder / "masks" / f"{v.name}.png", v.mask, palette=BRIDGE_CLASSES.colors)
        views.append(RigView(f"{v.name}.png", v.camera, v.cam_from_world))
    write_rig(folder / "rig.json", Rig(tuple(views)))


def label_survey(folder: Path, out: Path) -> dict:
    """Part 2: label the survey's cloud from its photos."""
    cloud = read_cloud(folder / "cloud.las", class_map=BRIDGE_CLASSES)  # classification -> labels
    truth = cloud.fields.pop("labels")                                    # keep it for scoring only
    rig = read_rig(folder / "rig.json", images_dir=folder / "photos")
    masks = sorted((folder / "masks").glob("*.png"))
    segmenter = train_pixel_classifier([read_image(folder / "photos" / m.name) for m in masks],
                                       [read_mask(m) for m in masks], class_map=BRIDGE_CLASSES)
    segmenter.save(out / "pixel_rf.joblib")  # reusable: --segmenter pixel-rf:pixel_rf.joblib
    config = BridgeConfig()  # the paper's rules; thin classes are protected (filter_max_class_share)
    result = run_bridge(cloud, rig.views, segmenter, images=folder / "photos", config=config)
    write_cloud(result.cloud, out / "labelled.las", class_map=BRIDGE_CLASSES)
    components = list(range(1, len(BRIDGE_CLASSES)))
    seen = result.cloud.fields["views"] > 0
    return {stage: segmentation_scores(labels, truth, num_classes=len(BRIDGE_CLASSES),
                                       class_names=BRIDGE_CLASSES.names, mean_over=components, seen=seen)
            for stage, labels in result.stages.items()}


def main(out_dir: str = "bridge-example", small: bool = False) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scene_config = small_demo_config().scene if small else BridgeSceneConfig()
    write_survey(out / "survey", scene_config)
    scores = label_survey(out / "survey", out)
    print(f"crossdomain {crossdomain.__version__}: {out / 'labelled.las'}")
    for stage, s in scores.items():
        print(f"{stage:>15}: mIoU {s['miou']:.3f}  mean recall {s['mean']['recall']:.3f}  "
              f"mean precision {s['mean']['precision']:.3f}")
    return scores


if __name__ == "__main__":
    main(*(sys.argv[1:2] or ["bridge-example"]))
