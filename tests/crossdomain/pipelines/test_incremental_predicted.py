"""End to end with predicted classes: each street scan labelled by label transfer from photos
segmented by a pixel random forest trained on another street, then the instance map, scored."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.pipelines.incremental import IncrementalConfig, InstanceMap, instance_scores, label_scan
from crossdomain.synthetic.corridor import CORRIDOR_CLASSES
from crossdomain.synthetic.corridor_photos import corridor_photos
from crossdomain.synthetic.street import street_sequence

CAMERA = PinholeCamera(width=160, height=96, fx=56.0, fy=56.0, cx=79.5, cy=47.5)  # 110 degrees wide
HEADINGS = (0.0, 90.0, 180.0, -90.0)


@pytest.fixture(scope="module")
def transferred():
    from crossdomain.segmenters.pixel_rf import train_pixel_classifier

    other = street_sequence(n_scans=3, step_m=6.0, azimuth_step_deg=1.0, seed=11)  # never mapped
    views = corridor_photos(other, camera=CAMERA, headings_deg=HEADINGS, seed=1)
    forest = train_pixel_classifier([v.image for v in views], [v.mask for v in views],
                                    class_map=ClassMap(CORRIDOR_CLASSES[:3]), n_estimators=10, max_pixels_per_class=3000)
    seq = street_sequence(n_scans=10, azimuth_step_deg=0.4, seed=7, length_m=40.0, n_boxes=12, touching_pairs=1)
    predicted = []
    for k in range(len(seq)):
        labels = np.full(len(seq.points_in_scan[k]), -1, np.int32)
        for v in corridor_photos(seq, scan_indices=[k], camera=CAMERA, headings_deg=HEADINGS, seed=k):
            got = label_scan(seq.points_in_scan[k], v.image, camera=CAMERA,
                             cam_from_scan=v.cam_from_world @ seq.world_from_scan[k], segmenter=forest, name=v.name)
            labels = np.where(labels < 0, got, labels)
        predicted.append(labels)
    return seq, predicted


def run(seq, labels, config=IncrementalConfig()):
    m = InstanceMap(config)
    truth = []
    for k in range(len(seq)):
        r = m.add_scan(seq.points_in_scan[k], labels[k], seq.world_from_scan[k])
        truth.append(seq.instance[k][r.new_rows])
    return instance_scores(m.instance_ids, np.concatenate(truth), m.classes)


def test_transferred_labels_are_a_segmenters_not_the_truth(transferred):
    seq, predicted = transferred
    labels, truth = np.concatenate(predicted), np.concatenate(seq.labels)
    seen = labels >= 0
    accuracy = float((labels[seen] == truth[seen]).mean())
    assert 0.85 < seen.mean() < 0.97 and 0.9 < accuracy < 0.995  # measured: 89 % seen, 97 % right


def test_map_from_transferred_labels(transferred):
    seq, predicted = transferred
    ours, clean = run(seq, predicted), run(seq, seq.labels)
    paper = run(seq, predicted, IncrementalConfig(join_rule="paper"))
    # measured: NMI 0.89 / 21 instances for 15 objects (clean classes 0.93 / 19)
    assert ours["nmi"] >= 0.85 and ours["instances_per_object"] <= 1.5
    assert ours["instances"] <= 1.2 * clean["instances"] and ours["small_instances"] == 0
    assert paper["instances"] > 10 * ours["instances"] and paper["nmi"] < ours["nmi"] - 0.1
