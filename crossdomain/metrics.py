"""Segmentation metrics: per-class precision, recall, accuracy and IoU, OA, MCA, mIoU, clustering scores.

Definitions (Martens, Blut, Blankenbach, eqs. 4-9; one class against the rest):

- precision_c = TP / (TP + FP), recall_c = TP / (TP + FN),
  accuracy_c = (TP + TN) / (TP + TN + FP + FN), IoU_c = TP / (TP + FP + FN);
- the overall value of each is the mean over the evaluated classes;
- OA = correctly labelled points / evaluated points, MCA = mean of the per-class recalls,
  mIoU = mean of the per-class IoUs.

The metrics files of the demo and of ``crossdomain transfer`` come from :func:`metrics_document`:
one shape (the JSON Schema ``metrics.schema.json`` beside this module), means over every class
but background, and the definitions written into the file itself.

Points whose ground truth is -1 are not evaluated. A prediction of -1 (no evidence) is wrong for
every class: it counts as a false negative of its true class and a positive of none. A class with
no ground-truth point and no prediction has undefined scores (NaN) and is left out of the means.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError

PER_CLASS_KEYS = ("precision", "recall", "accuracy", "iou")


def _labels_pair(predicted: Any, truth: Any) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(predicted)
    t = np.asarray(truth)
    if p.shape != t.shape or p.ndim != 1:
        raise ValidationError(f"predicted and truth: expected two (N,) arrays of equal length, got {p.shape} and {t.shape}")
    if not (np.issubdtype(p.dtype, np.integer) and np.issubdtype(t.dtype, np.integer)):
        raise ValidationError(f"predicted and truth: expected integer labels, got {p.dtype} and {t.dtype}")
    return p.astype(np.int64), t.astype(np.int64)


def confusion_matrix(predicted: Any, truth: Any, *, num_classes: int) -> np.ndarray:
    """(C, C + 1) int64 counts: row = true class, column = predicted class, last column = unlabelled (-1).

    Examples
    --------
    >>> confusion_matrix([0, 1, 1, -1], [0, 1, 0, 1], num_classes=2).tolist()
    [[1, 1, 0], [0, 1, 1]]
    """
    p, t = _labels_pair(predicted, truth)
    keep = t >= 0
    p, t = p[keep], t[keep]
    if t.size and t.max() >= num_classes:
        raise ValidationError(f"truth: label {t.max()} outside 0..{num_classes - 1}")
    if p.size and p.max() >= num_classes:
        raise ValidationError(f"predicted: label {p.max()} outside 0..{num_classes - 1}")
    col = np.where(p < 0, num_classes, p)
    return np.bincount(t * (num_classes + 1) + col, minlength=num_classes * (num_classes + 1)).reshape(
        num_classes, num_classes + 1)


def segmentation_scores(predicted: Any, truth: Any, *, num_classes: int,
                        class_names: Sequence[str] | None = None,
                        mean_over: Sequence[int] | None = None,
                        seen: Any = None) -> dict:
    """Per-class and overall scores of point labels against ground truth.

    Parameters
    ----------
    predicted, truth : (N,) int labels, -1 = unlabelled.
    num_classes : C; labels are 0..C-1.
    class_names : names for the per-class entries (default "0", "1", ...).
    mean_over : classes averaged into the overall scores (default every class with a defined score).
    seen : optional (N,) bool, points seen by at least one view; gives ``coverage``.

    Returns
    -------
    dict with ``per_class`` {name: {precision, recall, accuracy, iou, support}}, ``mean``
    {precision, recall, accuracy, iou}, ``oa``, ``mca``, ``miou``, ``coverage`` (or None),
    ``confusion`` (C, C + 1) list, ``evaluated`` point count.

    Examples
    --------
    >>> s = segmentation_scores([0, 1, 1, 1], [0, 1, 1, 0], num_classes=2)
    >>> s["oa"], s["per_class"]["1"]["precision"], s["per_class"]["0"]["recall"]
    (0.75, 0.6666666666666666, 0.5)
    """
    cm = confusion_matrix(predicted, truth, num_classes=num_classes)
    names = [str(i) for i in range(num_classes)] if class_names is None else [str(n) for n in class_names]
    if len(names) != num_classes:
        raise ValidationError(f"class_names: expected {num_classes} names, got {len(names)}")
    total = int(cm.sum())
    tp = np.diag(cm[:, :num_classes]).astype(np.float64)
    fn = cm.sum(axis=1) - tp
    fp = cm[:, :num_classes].sum(axis=0) - tp
    tn = total - tp - fn - fp
    with np.errstate(invalid="ignore", divide="ignore"):
        per = {
            "precision": tp / (tp + fp),
            "recall": tp / (tp + fn),
            "accuracy": (tp + tn) / total if total else np.full(num_classes, np.nan),
            "iou": tp / (tp + fp + fn),
        }
    defined = (tp + fn + fp) > 0
    per["accuracy"] = np.where(defined, per["accuracy"], np.nan)
    classes = np.flatnonzero(defined) if mean_over is None else np.asarray(list(mean_over), dtype=np.int64)
    if classes.size and (classes.min() < 0 or classes.max() >= num_classes):
        raise ValidationError(f"mean_over: expected classes in 0..{num_classes - 1}, got {classes.tolist()}")

    def mean(values: np.ndarray) -> float:
        v = values[classes]
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else float("nan")

    out: dict = {
        "per_class": {names[c]: {k: float(per[k][c]) for k in PER_CLASS_KEYS} | {"support": int(tp[c] + fn[c])}
                      for c in range(num_classes)},
        "mean": {k: mean(per[k]) for k in PER_CLASS_KEYS},
        "oa": float(tp.sum() / total) if total else float("nan"),
        "mca": mean(per["recall"]),
        "miou": mean(per["iou"]),
        "coverage": None,
        "confusion": cm.tolist(),
        "evaluated": total,
    }
    if seen is not None:
        s = np.asarray(seen, dtype=bool)
        if s.shape != np.shape(truth):
            raise ValidationError(f"seen: expected shape {np.shape(truth)}, got {s.shape}")
        out["coverage"] = float(s.mean()) if s.size else float("nan")
    return out


#: ``schema`` of the metrics documents; their JSON Schema is :data:`METRICS_SCHEMA_PATH`.
METRICS_SCHEMA = "crossdomain-metrics/1"
METRICS_SCHEMA_PATH = Path(__file__).with_name("metrics.schema.json")

#: The definitions a metrics document states about itself (one definition of each score).
DEFINITIONS = {
    "per_class": "one class against the rest: precision = TP / (TP + FP), recall = TP / (TP + FN), "
                 "accuracy = (TP + TN) / evaluated, iou = TP / (TP + FP + FN); support = evaluated points of the "
                 "class; null where undefined (no point of the class in truth or prediction)",
    "mean": "each of mean.precision, mean.recall, mean.accuracy, mean.iou is the unweighted mean of that "
            "per-class score over the mean_over classes (every class but background, class 0), leaving out "
            "undefined (null) ones",
    "miou": "mean.iou",
    "mca": "mean.recall (mean class accuracy)",
    "oa": "correctly labelled points / evaluated points, every class including background",
    "evaluated": "points whose ground truth is a class (truth >= 0); a prediction of -1 (unlabelled) "
                 "counts as wrong, a false negative of the true class",
    "coverage": "share of all points seen by at least one photo",
    "confusion": "counts, row = true class, column = predicted class, last column = unlabelled (-1)",
}


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nan_to_none(v) for v in value]
    return value


def metrics_document(stages: Mapping[str, Any], truth: Any, *, class_names: Sequence[str], seen: Any = None,
                     views: int | None = None, config: Mapping | None = None) -> dict:
    """The metrics of a run, one document shape for every writer (see :data:`METRICS_SCHEMA_PATH`).

    Parameters
    ----------
    stages : stage name -> (N,) int predicted labels, in pipeline order.
    truth : (N,) int ground truth, -1 = not evaluated.
    class_names : names by class id, background (0) first; the means are over the others.
    seen : optional (N,) bool, points seen by a photo (gives each stage's ``coverage``).
    views, config : recorded as they are (photo count, the run's settings).

    Returns
    -------
    dict with ``schema``, ``definitions`` (how each score and mean is computed), ``classes``,
    ``mean_over``, ``points``, ``views``, ``stages`` {name: :func:`segmentation_scores`} and
    ``config``; undefined scores are None (JSON null). Callers may add keys to a stage.

    Examples
    --------
    >>> doc = metrics_document({"projected": [0, 1, 2, -1]}, [0, 1, 1, 2], class_names=["background", "a", "b"])
    >>> doc["mean_over"], doc["stages"]["projected"]["miou"], doc["stages"]["projected"]["oa"]
    (['a', 'b'], 0.25, 0.5)
    """
    names = [str(n) for n in class_names]
    over = list(range(1, len(names))) if len(names) > 1 else [0]
    t = np.asarray(truth)
    doc: dict = {
        "schema": METRICS_SCHEMA,
        "definitions": dict(DEFINITIONS),
        "classes": names,
        "mean_over": [names[c] for c in over],
        "points": int(t.shape[0]),
    }
    if views is not None:
        doc["views"] = int(views)
    doc["stages"] = {name: segmentation_scores(labels, t, num_classes=len(names), class_names=names,
                                               mean_over=over, seen=seen)
                     for name, labels in stages.items()}
    if config is not None:
        doc["config"] = dict(config)
    return _nan_to_none(doc)


def validate_metrics(doc: Mapping) -> None:
    """Check a metrics document against the JSON Schema (needs the ``jsonschema`` package).

    Raises
    ------
    ValidationError
        The first violation, with its path in the document.

    Examples
    --------
    >>> doc = metrics_document({"projected": [0, 1, 2, -1]}, [0, 1, 1, 2], class_names=["background", "a", "b"])
    >>> validate_metrics(doc) is None
    True
    >>> validate_metrics({**doc, "points": -1})
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: metrics document: at points: -1 is less than the minimum of 0
    """
    import json

    import jsonschema

    schema = json.loads(METRICS_SCHEMA_PATH.read_text())
    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(doc))
    if error is not None:
        where = "/".join(map(str, error.absolute_path)) or "(top)"
        raise ValidationError(f"metrics document: at {where}: {error.message}")


def clustering_scores(predicted: Any, truth: Any, *, noise: str = "singletons") -> dict:
    """Label-permutation-free agreement of a clustering with ground truth (scikit-learn).

    Returns NMI, AMI, ARI, homogeneity, completeness and V-measure over the points whose truth is
    not -1.

    ``noise`` says what a predicted -1 (noise, as DBSCAN marks it) means: ``"singletons"``
    (default) scores every such point as a cluster of its own, so noise never agrees with
    anything; ``"cluster"`` scores all of them as one more cluster (what scikit-learn does when
    given the -1 labels as they are); ``"drop"`` leaves them out.

    Examples
    --------
    >>> round(clustering_scores([0, 0, -1, -1], [0, 0, 1, 1])["completeness"], 3)
    0.667
    >>> clustering_scores([0, 0, -1, -1], [0, 0, 1, 1], noise="cluster")["completeness"]
    1.0
    """
    from sklearn import metrics as skm

    if noise not in ("singletons", "cluster", "drop"):
        raise ValidationError(f"noise: expected 'singletons', 'cluster' or 'drop', got {noise!r}")
    p, t = _labels_pair(predicted, truth)
    keep = (t >= 0) & ((p >= 0) | (noise != "drop"))
    p, t = p[keep], t[keep]
    if noise == "singletons" and (p < 0).any():
        p = p.copy()
        start = int(p.max()) + 1 if p.size else 0
        p[p < 0] = start + np.arange(int((p < 0).sum()))
    h, c, v = skm.homogeneity_completeness_v_measure(t, p)
    return {
        "nmi": float(skm.normalized_mutual_info_score(t, p)),
        "ami": float(skm.adjusted_mutual_info_score(t, p)),
        "ari": float(skm.adjusted_rand_score(t, p)),
        "homogeneity": float(h), "completeness": float(c), "v_measure": float(v),
    }


def majority_class_per_cluster(clusters: Any, truth: Any) -> np.ndarray:
    """(N,) int: each point gets the most frequent true class of its cluster (evaluation only).

    Clusters of -1 stay -1. Used to score unsupervised segmentations with OA / MCA / mIoU.

    Examples
    --------
    >>> majority_class_per_cluster([0, 0, 0, 1, 1, -1], [2, 2, 1, 0, 0, 1]).tolist()
    [2, 2, 2, 0, 0, -1]
    """
    cl, t = _labels_pair(clusters, truth)
    out = np.full(cl.shape, -1, dtype=np.int64)
    ok = (cl >= 0) & (t >= 0)
    if not ok.any():
        return out
    ncl, ncls = int(cl.max()) + 1, int(t.max()) + 1
    counts = np.bincount(cl[ok] * ncls + t[ok], minlength=ncl * ncls).reshape(ncl, ncls)
    best = counts.argmax(axis=1)
    has = counts.sum(axis=1) > 0
    assigned = cl >= 0
    out[assigned] = np.where(has[cl[assigned]], best[cl[assigned]], -1)
    return out
