"""The synthetic VLP-16 corridor sequence: sensor geometry, ground truth, poses."""

from __future__ import annotations

import numpy as np

from crossdomain.synthetic.corridor import (CORRIDOR_CLASSES, GROUND, VLP16_ELEVATIONS_DEG, WALL, cast_rays,
                                            corridor_boxes, corridor_sequence, vlp16_directions)


def test_vlp16_beams():
    d = vlp16_directions(azimuth_step_deg=0.2)
    assert d.shape == (16 * 1800, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    elevations = np.unique(np.round(np.degrees(np.arcsin(d[:, 2])), 9))
    np.testing.assert_allclose(elevations, np.arange(-15, 16, 2))
    assert VLP16_ELEVATIONS_DEG[0] == -15 and VLP16_ELEVATIONS_DEG[-1] == 15


def test_rays_hit_the_nearest_box():
    boxes = corridor_boxes(10.0)
    down = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    r, label, inst = cast_rays(np.array([1.0, 0.0, 1.0]), down, boxes)
    np.testing.assert_allclose(r, [1.0, 2.0, 2.0 - 0.0], atol=1e-9)  # ground at z 0, wall at y 2, slab at z 3
    assert label.tolist() == [GROUND, WALL, CORRIDOR_CLASSES.index("slab")]


def test_sequence_ground_truth_and_poses():
    seq = corridor_sequence(n_scans=3, step_m=1.0, azimuth_step_deg=1.0, range_noise_m=0.0)
    assert len(seq) == 3 and [t.translation[0] for t in seq.world_from_scan] == [0.0, 1.0, 2.0]
    boxes = {b.instance: b for b in seq.boxes}
    for pts, lab, inst, pose in zip(seq.points_in_scan, seq.labels, seq.instance, seq.world_from_scan):
        assert pts.shape == (len(lab), 3) and len(pts) <= 16 * 360
        world = pose.apply(pts)
        lo = np.array([boxes[i].lo for i in inst])
        hi = np.array([boxes[i].hi for i in inst])
        assert ((world >= lo - 1e-6) & (world <= hi + 1e-6)).all()  # each point on its own box
        assert (lab == np.array([boxes[i].label for i in inst])).all()
    assert set(np.concatenate(seq.labels).tolist()) >= {0, GROUND, WALL, 3, 5, 6, 7}


def test_random_geometry_differs_per_seed_and_objects_of_one_class_never_touch():
    from crossdomain.synthetic.corridor import random_corridor_boxes

    layouts = [random_corridor_boxes(60.0, seed=s) for s in (0, 1, 2)]
    for boxes in layouts:
        classes = {b.label for b in boxes}
        assert classes >= set(range(len(CORRIDOR_CLASSES))) - {CORRIDOR_CLASSES.index("girder")}
        for i, a in enumerate(boxes):
            assert all(lo < hi for lo, hi in zip(a.lo, a.hi))
            for b in boxes[i + 1:]:
                if a.label == b.label:  # overlap (or contact) on every axis means touching
                    assert not all(a.lo[k] <= b.hi[k] and b.lo[k] <= a.hi[k] for k in range(3)), (a, b)
    walls = [sorted(round(b.lo[0], 3) for b in boxes if b.label == WALL) for boxes in layouts]
    assert walls[0] != walls[1] != walls[2]  # positions differ between seeds
    spans = np.diff(sorted(b.lo[0] for b in layouts[0] if b.label == CORRIDOR_CLASSES.index("beam")))
    assert spans.std() > 0.5  # and the spacing within one corridor: nothing repeats
    assert layouts[0] == random_corridor_boxes(60.0, seed=0)  # one seed, one layout
    seq = corridor_sequence(n_scans=2, azimuth_step_deg=4.0, geometry_seed=5)
    assert seq.boxes == random_corridor_boxes(2 * 0.5 + 15.0, seed=5)
    assert corridor_sequence(n_scans=1, azimuth_step_deg=4.0).boxes == corridor_boxes(0.5 + 15.0)  # the fixed layout
