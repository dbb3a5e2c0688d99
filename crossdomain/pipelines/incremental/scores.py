"""Scores of an instance map against ground-truth objects, over-segmentation included.

NMI and ARI over all points hide fragments: ground and walls hold most points, so a map can
score NMI 0.9 with thousands of few-point instances. :func:`instance_scores` reports beside
them what a user sees: instances per true object, the share of points in small instances and
without one, homogeneity (no instance mixes objects) and completeness (no object is split),
over all points and per class.

Which points: every map point whose truth is not -1. A point without an instance (unlabelled,
an ignored class, or a group still under ``min_instance_points``) is scored as a singleton, so
leaving points out never raises a score (``crossdomain.metrics.clustering_scores`` with
``noise="singletons"``); ``unassigned_share`` says how many they are. The command's
``metrics.json`` holds this dictionary.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.metrics import clustering_scores
from crossdomain.pipelines.incremental.config import SMALL_POINTS


def _counts(instance_ids: np.ndarray, truth: np.ndarray, small_points: int) -> dict:
    has = instance_ids >= 0
    ids, sizes = np.unique(instance_ids[has], return_counts=True)
    objects = np.unique(truth)
    small = ids[sizes < small_points]
    n = len(truth)
    return {"points": int(n), "objects": int(len(objects)), "instances": int(len(ids)),
            "instances_per_object": float(len(ids) / len(objects)) if len(objects) else 0.0,
            "small_instances": int(len(small)),
            "small_share": float(np.isin(instance_ids, small).sum() / n) if n else 0.0,
            "unassigned_share": float((~has).sum() / n) if n else 0.0}


def instance_scores(instance_ids: Any, truth: Any, classes: Any, *, small_points: int = SMALL_POINTS) -> dict:
    """Agreement of map instances with true objects, over all points and per class.

    Parameters
    ----------
    instance_ids : (N,) int map instances (-1: none), e.g. ``InstanceMap.instance_ids``.
    truth : (N,) int ground-truth object ids (-1: unknown, not scored).
    classes : (N,) int class of each point (``InstanceMap.classes``). A true object's class is
        the most frequent class of its points, an instance's likewise; per class, instances
        of that class are counted against objects of that class and NMI / homogeneity /
        completeness are scored over the points of the objects of that class.
    small_points : instances of fewer points are counted as small (fragments).

    Returns
    -------
    dict: ``nmi``, ``ami``, ``ari``, ``homogeneity``, ``completeness``, ``v_measure``;
    ``points``, ``objects``, ``instances``, ``instances_per_object``, ``small_instances``,
    ``small_share`` (share of scored points in instances under ``small_points``),
    ``unassigned_share`` (share without an instance), ``small_points``; and ``per_class``:
    the same for each class (its key, a string).

    Examples
    --------
    >>> s = instance_scores([0, 0, 0, 1, 2, -1], [5, 5, 5, 5, 6, 6], [1, 1, 1, 1, 2, 2], small_points=2)
    >>> s["instances"], s["objects"], s["small_instances"], round(s["small_share"], 3), round(s["unassigned_share"], 3)
    (3, 2, 2, 0.333, 0.167)
    >>> s["per_class"]["2"]["instances_per_object"]
    1.0
    """
    ids = np.asarray(instance_ids)
    t = np.asarray(truth)
    c = np.asarray(classes)
    if ids.ndim != 1 or t.shape != ids.shape or c.shape != ids.shape:
        raise ValidationError(f"instance_ids, truth, classes: expected three (N,) arrays, got shapes {ids.shape}, "
                              f"{t.shape}, {c.shape}")
    keep = t >= 0
    ids, t, c = ids[keep].astype(np.int64), t[keep].astype(np.int64), c[keep].astype(np.int64)
    out: dict = {}
    if len(t):
        out.update(clustering_scores(ids, t))
    else:
        out.update({k: float("nan") for k in ("nmi", "ami", "ari", "homogeneity", "completeness", "v_measure")})
    out.update(_counts(ids, t, small_points))
    out["small_points"] = int(small_points)
    object_class = _majority(t, c)
    instance_class = _majority(ids[ids >= 0], c[ids >= 0])
    per_class = {}
    for k in sorted(set(object_class.values())):
        of_class = np.isin(t, [o for o, v in object_class.items() if v == k])
        sub_ids, sub_t = ids[of_class], t[of_class]
        row = clustering_scores(sub_ids, sub_t)
        if len(np.unique(sub_t)) < 2:  # one object: NMI says nothing, completeness does
            row.pop("nmi")
        counts = _counts(sub_ids, sub_t, small_points)
        n_inst = sum(1 for v in instance_class.values() if v == k)  # instances of this class anywhere
        counts["instances"] = n_inst
        counts["instances_per_object"] = float(n_inst / counts["objects"]) if counts["objects"] else 0.0
        per_class[str(k)] = {**{m: row[m] for m in ("nmi", "homogeneity", "completeness") if m in row}, **counts}
    out["per_class"] = per_class
    return out


def _majority(keys: np.ndarray, classes: np.ndarray) -> dict[int, int]:
    """The most frequent class per key (ties: the smallest class)."""
    if not len(keys):
        return {}
    pairs, counts = np.unique(np.stack([keys, classes], 1), axis=0, return_counts=True)
    order = np.lexsort((pairs[:, 1], -counts, pairs[:, 0]))
    pairs = pairs[order]
    lead = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
    return {int(k): int(v) for k, v in pairs[lead]}
