import json

import numpy as np
import pytest

from crossdomain.core import ClassMap
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.refine import (BRIDGE_RULES, FilterRule, apply_filter_rules, compute_features, load_rules,
                                rule_thresholds, rules_from_dicts, save_rules)

CLASSES = ClassMap(("background", "deck", "abutment", "railing"))


@pytest.fixture
def bridge(shapes):
    """Ground, deck, abutment wall, railing panel and a clutter clump, with image-like label errors:
    ground in front of the abutment labelled abutment, the clutter labelled deck."""
    rng = np.random.default_rng(0)
    ground = shapes.grid_plane(60, 40, jitter=0.02, seed=1)
    deck = shapes.grid_plane(40, 15, origin=(1.0, 1.0, 2.0), jitter=0.02, seed=2)
    abutment = shapes.grid_plane(15, 18, origin=(0.5, 1.0, 0.1), u=(0, 1, 0), v=(0, 0, 1), jitter=0.02, seed=3)
    railing = shapes.grid_plane(40, 8, origin=(1.0, 0.7, 2.2), u=(1, 0, 0), v=(0, 0, 1), jitter=0.02, seed=4)
    clutter = shapes.noise_blob(300, center=(4.5, 3.2, 0.6), radius=0.5, seed=5)
    xyz = np.concatenate([ground, deck, abutment, railing, clutter])
    xyz[:-300] += rng.normal(0, 0.003, (len(xyz) - 300, 3))  # scanner noise on the surfaces
    truth = np.repeat([0, 1, 2, 3, 0], [len(ground), len(deck), len(abutment), len(railing), len(clutter)])
    labels = truth.copy()
    on_ground = np.zeros(len(xyz), bool)
    on_ground[:len(ground)] = (ground[:, 0] < 1.2) & (ground[:, 1] > 1.0) & (ground[:, 1] < 2.8)
    labels[on_ground] = 2
    in_clutter = np.zeros(len(xyz), bool)
    in_clutter[-300:] = True
    labels[in_clutter] = 1
    return xyz, truth, labels, on_ground, in_clutter


def test_paper_rules_remove_misprojected_labels(bridge):
    xyz, truth, labels, on_ground, in_clutter = bridge
    f = compute_features(xyz, k=20)
    out = apply_filter_rules(labels, f, class_map=CLASSES)
    assert on_ground.sum() > 200 and (out[on_ground] == 0).all()  # verticality rule
    assert (out[in_clutter] == 0).all()  # surface variation rule
    for cls in (1, 2, 3):
        assert (out[truth == cls] == cls).mean() > 0.8  # what is lost are surface edges
    changed = out != labels
    assert (out[changed] == 0).all() and (labels[changed] >= 1).all()
    # each rule alone
    only_vert = apply_filter_rules(labels, f, BRIDGE_RULES[:1], class_map=CLASSES)
    # (the ground points at the wall's foot are an edge: high surface variation, not low verticality)
    assert (only_vert[on_ground] == 0).mean() > 0.7 and (only_vert[in_clutter] == 1).mean() > 0.5
    only_curv = apply_filter_rules(labels, f, BRIDGE_RULES[1:], class_map=CLASSES)
    assert (only_curv[in_clutter] == 0).all() and (only_curv[on_ground] == 2).mean() > 0.5


def test_equation_3_curvature_does_not_remove_clutter(bridge):
    """Why the default rule uses surface variation: l1 / S (the paper's printed formula) is low
    in isotropic clutter (about 1/3) and high on lines, so its 0.75 quantile rule keeps most
    clutter labels and removes true ones."""
    xyz, truth, labels, _, in_clutter = bridge
    f = compute_features(xyz, k=20)
    rules = [BRIDGE_RULES[0], FilterRule((), "curvature", keep_if="below", quantile=0.75)]
    out = apply_filter_rules(labels, f, rules, class_map=CLASSES)
    assert (out[in_clutter] == 0).mean() < 0.5
    assert (out[truth == 3] == 3).mean() < 0.7


def test_thresholds_are_global_quantiles_and_nan_keeps_label():
    f = {"verticality": np.array([0.0, 10.0, 20.0, 30.0, np.nan])}
    rule = FilterRule((1,), "verticality", keep_if="above", quantile=0.5)
    assert rule_thresholds(f, [rule]) == [15.0]
    out = apply_filter_rules([1, 1, 2, 1, 1], f, [rule])
    assert out.tolist() == [0, 0, 2, 1, 1]
    below = apply_filter_rules([1, 1, 2, 1, -1], f, [FilterRule((), "verticality", keep_if="below", quantile=0.5)])
    assert below.tolist() == [1, 1, 0, 0, -1]  # unlabelled and background never change
    given = apply_filter_rules([1, 1, 2, 1, 1], f, [rule], thresholds=[25.0])
    assert given.tolist() == [0, 0, 2, 1, 1]


@pytest.mark.parametrize("name", ["rules.yaml", "rules.yml", "rules.json"])
def test_rules_round_trip(tmp_path, name):
    rules = BRIDGE_RULES + (FilterRule((3, "deck"), "planarity", keep_if="above", quantile=0.1),)
    path = save_rules(rules, tmp_path / name)
    assert load_rules(path) == rules
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_hand_written_yaml(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("rules:\n  - classes: [railing]\n    feature: verticality\n    keep_if: above\n    quantile: 0.6\n")
    assert load_rules(p) == (FilterRule(("railing",), "verticality", keep_if="above", quantile=0.6),)
    assert rules_from_dicts(json.loads(json.dumps([r.to_dict() for r in BRIDGE_RULES]))) == BRIDGE_RULES


def test_bad_rule_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rules: [{feature: verticality, keep_if: sideways, quantile: 0.5}]\n")
    with pytest.raises(FileFormatError, match="keep_if: expected 'above' or 'below', got 'sideways'"):
        load_rules(bad)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        load_rules(broken)
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"rules": [{"feature": "verticality", "keep_if": "above", "quantile": 0.5,
                                              "colour": "red"}]}))
    with pytest.raises(FileFormatError, match="unknown keys \\['colour'\\]"):
        load_rules(unknown)
    with pytest.raises(UnsupportedFormatError, match="expected a .yaml, .yml or .json"):
        save_rules(BRIDGE_RULES, tmp_path / "rules.txt")


def test_rule_validation():
    with pytest.raises(ValidationError, match="quantile: expected a number in \\[0, 1\\], got 1.5"):
        FilterRule((), "verticality", keep_if="above", quantile=1.5)
    with pytest.raises(ValidationError, match="feature: expected a feature name"):
        FilterRule((), "", keep_if="above", quantile=0.5)
    f = {"verticality": np.zeros(3)}
    with pytest.raises(ValidationError, match="rule feature 'curvature': not in the features"):
        apply_filter_rules([1, 1, 1], f, [FilterRule((), "curvature", keep_if="below", quantile=0.5)])
    with pytest.raises(ValidationError, match="class names need a class_map"):
        apply_filter_rules([1, 1, 1], f, [FilterRule(("deck",), "verticality", keep_if="below", quantile=0.5)])
    with pytest.raises(ValidationError, match="class 'pier': expected one of"):
        apply_filter_rules([1, 1, 1], f, [FilterRule(("pier",), "verticality", keep_if="below", quantile=0.5)],
                           class_map=CLASSES)
    with pytest.raises(ValidationError, match="expected 3 values, got 2"):
        apply_filter_rules([1, 1, 1], {"verticality": np.zeros(2)},
                           [FilterRule((), "verticality", keep_if="below", quantile=0.5)])


def test_filter_labels_counts_removals_protects_classes_and_skips_missing_ones():
    from crossdomain.core.classmap import ClassMap
    from crossdomain.refine.filters import filter_labels

    cm = ClassMap(("background", "board", "wire"))
    sv = np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.3, 0.25, 0.25, 0.25, 0.0, 0.3])
    labels = np.array([1, 1, 1, 1, 1, 1, 2, 2, 2, -1, 0])
    truth = np.array([1, 1, 1, 1, 0, 1, 2, 2, 2, 0, 0])
    rules = (FilterRule(("abutment", "wire"), "verticality", keep_if="above", quantile=0.5),
             FilterRule((), "surface_variation", keep_if="below", quantile=0.4))
    feats = {"surface_variation": sv, "verticality": np.full(11, 45.0)}
    out = filter_labels(labels, feats, rules, class_map=cm, max_class_share=0.5, truth=truth)
    # quantile 0.4 of sv is 0.0: board points 4, 5 break it (2 of 6: removed, one of them truly
    # background); every wire point breaks it (3 of 3 > 50 %: kept); -1 and 0 never change
    assert out.labels.tolist() == [1, 1, 1, 1, 0, 0, 2, 2, 2, -1, 0]
    rows = {(r["rule"], r["class"]): r for r in out.removals}
    assert rows[(2, "board")] == {"rule": 2, "feature": "surface_variation", "class": "board", "labelled": 6,
                                        "breaking": 2, "removed": 2, "right": 1, "exempt": None}
    assert rows[(2, "wire")]["removed"] == 0 and rows[(2, "wire")]["exempt"]
    assert rows[(1, "wire")]["breaking"] == 0          # the verticality rule applies to wire only
    assert out.removed_per_class == {"board": 2, "wire": 0}
    assert any("abutment" in w and "applied to wire only" in w for w in out.warnings)
    assert any("wire kept" in w for w in out.warnings)
    # the paper's behaviour (no limit) removes the wire too
    full = filter_labels(labels, feats, rules, class_map=cm, max_class_share=1.0)
    assert (full.labels[6:9] == 0).all()
