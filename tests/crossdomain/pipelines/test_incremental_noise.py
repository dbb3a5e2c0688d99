"""Instance maps from noisy (predicted) classes on the synthetic street, and the street itself."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.pipelines.incremental import IncrementalConfig, InstanceMap, instance_scores
from crossdomain.synthetic.corridor import CLUTTER, GROUND
from crossdomain.synthetic.street import flip_labels, street_boxes, street_sequence

# seed 2, not seed 0 on which min_instance_points and the smoothing share were set
SEED = 2


@pytest.fixture(scope="module")
def street():
    return street_sequence(seed=SEED, azimuth_step_deg=0.4)


def run(seq, share, config=IncrementalConfig()):
    m = InstanceMap(config)
    truth, reports = [], []
    for k in range(len(seq)):
        labels = flip_labels(seq.labels[k], share, seed=100 + k) if share else seq.labels[k]
        r = m.add_scan(seq.points_in_scan[k], labels, seq.world_from_scan[k])
        truth.append(seq.instance[k][r.new_rows])
        reports.append(r)
    return m, instance_scores(m.instance_ids, np.concatenate(truth), m.classes), reports


@pytest.fixture(scope="module")
def clean(street):
    return run(street, 0.0)


def test_street_layout_per_seed():
    a, b = street_boxes(seed=1), street_boxes(seed=1)
    assert a == b and street_boxes(seed=3) != a
    parked = [x for x in a if x.label == CLUTTER]
    assert len(parked) == 30 and len({x.instance for x in a}) == len(a)
    # three pairs nose to tail: a box starting where another of its row ends, of another height
    touching = [(p, q) for p in parked for q in parked if p is not q and abs(q.lo[0] - p.hi[0]) < 1e-9
                and np.sign(p.lo[1]) == np.sign(q.lo[1])]
    assert len(touching) == 3
    assert all(abs(p.hi[2] - q.hi[2]) >= 0.3 - 1e-9 for p, q in touching)
    assert all(0.0 <= x.lo[0] and x.hi[0] <= 80.0 for x in a)
    with pytest.raises(ValueError, match="touching_pairs"):
        street_boxes(n_boxes=4, touching_pairs=3)


def test_scans_keep_a_share_of_the_near_returns():
    full = street_sequence(n_scans=1, keep_share=1.0, azimuth_step_deg=1.0, seed=4)
    part = street_sequence(n_scans=1, keep_share=0.25, azimuth_step_deg=1.0, seed=4)
    near = lambda p: (np.linalg.norm(p, axis=1) <= 15).sum()  # noqa: E731
    assert 0.2 < near(part.points_in_scan[0]) / near(full.points_in_scan[0]) < 0.3
    far = lambda p: (np.linalg.norm(p, axis=1) > 15).sum()  # noqa: E731
    assert far(part.points_in_scan[0]) == far(full.points_in_scan[0]) > 0


def test_flip_labels_flips_the_share_to_other_classes():
    labels = np.repeat([0, 1, 2], 1000)
    noisy = flip_labels(labels, 0.2, seed=3)
    assert (noisy != labels).sum() == 600
    assert set(np.unique(noisy[labels == GROUND]).tolist()) == {0, 1, 2}
    with pytest.raises(ValueError, match="share"):
        flip_labels(labels, 1.5)


def test_clean_classes_one_instance_per_object_even_touching(clean):
    _, s, _ = clean
    assert s["objects"] == 33
    # measured: NMI 0.967, 41 instances (1.24 per object), 0.5 % of the points unassigned
    assert s["instances_per_object"] <= 1.5 and s["nmi"] >= 0.95
    assert s["small_instances"] == 0 and s["unassigned_share"] < 0.02
    assert s["per_class"][str(CLUTTER)]["objects"] == 30


def test_five_percent_flips_keep_the_map(street, clean):
    _, s, _ = run(street, 0.05)
    # measured: NMI 0.942, 44 instances; the paper's rule: see below
    assert s["nmi"] >= 0.9 and s["instances"] <= 1.5 * clean[1]["instances"]
    assert s["small_share"] == 0.0


def test_twenty_percent_flips(street):
    _, s, _ = run(street, 0.2)
    assert s["nmi"] >= 0.8  # measured 0.843


def test_the_papers_rule_shatters_on_noise_and_never_merges(street, clean):
    m, s, reports = run(street, 0.05, IncrementalConfig(join_rule="paper"))
    assert all(r.merges == () for r in reports)
    assert (m.classes == m.labels).all()  # no smoothing
    assert s["instances"] > 20 * clean[1]["instances"] and s["small_share"] > 0.02


def test_small_groups_stay_pending_until_they_grow():
    """A group under min_instance_points reads -1 and keeps its id; when later points link to
    it, it shows up with all its points."""
    rng = np.random.default_rng(0)
    patch = np.column_stack([rng.uniform(0, 0.4, 400), rng.uniform(0, 0.4, 400), np.zeros(400)])
    m = InstanceMap(IncrementalConfig(min_instance_points=20, voxel_size_m=0.1))
    r = m.add_scan(patch[:6], np.full(6, 1), np.eye(4))
    assert len(r.opened) == 1 and r.pending == len(m) < 20 and (m.instance_ids == -1).all()
    assert len(m.instances()["id"]) == 0
    wide = np.column_stack([rng.uniform(0, 2, 2000), rng.uniform(0, 2, 2000), np.zeros(2000)])
    r2 = m.add_scan(wide, np.full(2000, 1), np.eye(4))
    assert r2.pending == 0 and r2.instances == 1 and (m.instance_ids == r.opened[0]).all()
