import numpy as np
import pytest
from sklearn import metrics as skm

from crossdomain.core.errors import ValidationError
from crossdomain.metrics import (clustering_scores, confusion_matrix, majority_class_per_cluster,
                                 segmentation_scores)


def test_scores_match_hand_counts_and_sklearn():
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 4, 500)
    pred = np.where(rng.random(500) < 0.7, truth, rng.integers(0, 4, 500))
    s = segmentation_scores(pred, truth, num_classes=4)
    p, r, _, _ = skm.precision_recall_fscore_support(truth, pred, labels=range(4), zero_division=0)
    assert [s["per_class"][str(c)]["precision"] for c in range(4)] == pytest.approx(p)
    assert [s["per_class"][str(c)]["recall"] for c in range(4)] == pytest.approx(r)
    assert s["oa"] == pytest.approx(skm.accuracy_score(truth, pred))
    assert s["miou"] == pytest.approx(skm.jaccard_score(truth, pred, average="macro"))
    assert s["mca"] == pytest.approx(skm.balanced_accuracy_score(truth, pred))
    # one-vs-rest accuracy of class 0 by hand
    tp = np.sum((pred == 0) & (truth == 0)); tn = np.sum((pred != 0) & (truth != 0))
    assert s["per_class"]["0"]["accuracy"] == pytest.approx((tp + tn) / 500)


def test_unlabelled_predictions_are_wrong_and_unlabelled_truth_is_skipped():
    s = segmentation_scores([-1, 1, 1, 0], [1, 1, -1, 0], num_classes=2, seen=[False, True, True, True])
    assert s["evaluated"] == 3
    assert s["per_class"]["1"]["recall"] == 0.5 and s["per_class"]["1"]["precision"] == 1.0
    assert s["oa"] == pytest.approx(2 / 3) and s["coverage"] == 0.75
    assert confusion_matrix([-1, 1, 1, 0], [1, 1, -1, 0], num_classes=2).tolist() == [[1, 0, 0], [0, 1, 1]]


def test_mean_over_subset_and_undefined_classes():
    s = segmentation_scores([1, 1, 2], [1, 1, 2], num_classes=4, mean_over=[1, 2, 3])
    assert np.isnan(s["per_class"]["3"]["iou"])
    assert s["miou"] == 1.0


def test_bad_inputs():
    with pytest.raises(ValidationError, match="equal length"):
        segmentation_scores([0, 1], [0], num_classes=2)
    with pytest.raises(ValidationError, match="truth: label 5"):
        segmentation_scores([0], [5], num_classes=2)
    with pytest.raises(ValidationError, match="integer"):
        segmentation_scores([0.5], [0], num_classes=2)


def test_clustering_scores_and_majority_vote():
    truth = np.array([0, 0, 1, 1, 2, 2])
    clusters = np.array([5, 5, 3, 3, 3, -1])
    c = clustering_scores(clusters, truth)
    assert c["ari"] == pytest.approx(skm.adjusted_rand_score(truth, clusters))
    assert majority_class_per_cluster(clusters, truth).tolist() == [0, 0, 1, 1, 1, -1]


def test_metrics_document_follows_its_schema_and_states_its_means():
    import json

    from crossdomain.metrics import DEFINITIONS, METRICS_SCHEMA_PATH, metrics_document, validate_metrics
    from crossdomain.core.errors import ValidationError

    truth = np.array([0, 0, 1, 1, 2, 2, -1])
    doc = metrics_document({"projected": np.array([0, 1, 1, -1, 2, 2, 0]), "filtered": np.array([0, 0, 1, 1, 2, 1, 1])},
                           truth, class_names=["background", "a", "b", "c"], seen=np.ones(7, bool), views=3,
                           config={"k": 1})
    validate_metrics(json.loads(json.dumps(doc)))  # strict JSON: undefined scores are null, not NaN
    assert doc["mean_over"] == ["a", "b", "c"] and doc["definitions"] == DEFINITIONS
    p = doc["stages"]["projected"]
    assert p["per_class"]["c"]["iou"] is None and p["per_class"]["a"]["iou"] == pytest.approx(1 / 3)
    assert p["miou"] == pytest.approx((1 / 3 + 1.0) / 2)  # c is undefined, background is not averaged
    assert p["oa"] == pytest.approx(4 / 6) and p["mca"] == pytest.approx((0.5 + 1.0) / 2)
    doc["stages"]["filtered"]["removed_by_rule"] = {"deck surface_variation": 12}  # extra per-stage keys are fine
    validate_metrics(doc)
    assert json.loads(METRICS_SCHEMA_PATH.read_text())["properties"]["schema"]["const"] == doc["schema"]
    del doc["stages"]["filtered"]["miou"]
    with pytest.raises(ValidationError, match="at stages/filtered: 'miou' is a required property"):
        validate_metrics(doc)
    with pytest.raises(ValidationError, match="at schema"):
        validate_metrics({**doc, "schema": "other"})
