"""CRF smoothing of labels over the neighbourhood graph (depth-camera paper, section 3.8).

Energy of a labelling y (classes 0..C-1, column c of the votes is label c):

    E(y) = sum_i psi_u(y_i) + sum_(i, j) w_ij [y_i != y_j]

- unary ``psi_u(c) = -log p_ic`` with ``p_ic = (v_ic + alpha) / (sum_c v_ic + C alpha)`` from
  the accumulated votes (counts or confidences), ``alpha = unary_smoothing``; a point without
  votes has a flat unary and takes its class from its neighbours;
- Potts pairwise term over the graph pairs (self pairs dropped), ``w_ij = pairwise_weight /
  (row size - 1)``, optionally times ``exp(-d_ij^2 / (2 sigma^2))``; a pair listed in both
  rows counts twice.

``method="mean_field"`` runs parallel mean-field updates
``Q_i(c) ∝ exp(-psi_u(c) + sum_j W_ij Q_j(c))`` with the symmetrised weights
``W = w + w^T``; ``method="icm"`` runs sequential iterated conditional modes (each sweep
never raises E) in spatial order from the unary argmin.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numba import njit

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive, positive_int
from crossdomain.refine.neighbors import NeighborGraph


def _weights(graph: NeighborGraph, pairwise_weight: float, sigma_m: float | None):
    from scipy.sparse import csr_matrix
    rows = graph.rows()
    keep = rows != graph.indices
    deg = np.maximum(graph.degrees() - 1, 1)
    w = pairwise_weight / deg[rows[keep]]
    if sigma_m is not None:
        d = graph.distances[keep].astype(np.float64)
        w = w * np.exp(-(d * d) / (2.0 * sigma_m * sigma_m))
    m = csr_matrix((w, (rows[keep], graph.indices[keep].astype(np.int64))), shape=(len(graph), len(graph)))
    return (m + m.T).tocsr()


def unary_costs(votes: Any, *, unary_smoothing: float = 0.5) -> np.ndarray:
    """(N, C) float64 ``-log p`` of the smoothed vote shares (module docstring).

    Examples
    --------
    >>> unary_costs(np.array([[3, 0], [0, 0]]), unary_smoothing=1.0).round(3).tolist()
    [[0.223, 1.609], [0.693, 0.693]]
    """
    v = np.asarray(votes, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] < 1:
        raise ValidationError(f"votes: expected shape (N, C), got {v.shape}")
    if not np.isfinite(v).all() or (v < 0).any():
        raise ValidationError("votes: expected finite, non-negative evidence")
    alpha = positive(unary_smoothing, name="unary_smoothing")
    p = (v + alpha) / (v.sum(axis=1, keepdims=True) + v.shape[1] * alpha)
    return -np.log(p)


def crf_smooth(votes: Any, graph: NeighborGraph, *, pairwise_weight: float = 1.0, iterations: int = 5,
               method: Literal["mean_field", "icm"] = "mean_field", unary_smoothing: float = 0.5,
               distance_sigma_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smooth per-point labels with a Potts CRF over the graph.

    Parameters
    ----------
    votes : (N, C) non-negative evidence per class (e.g. a VoteTable's votes); column c is
        label c.
    graph : NeighborGraph of the same N points.
    pairwise_weight : total Potts weight around a point (per pair: divided by its row's
        neighbour count); 0 leaves the unary argmax.
    iterations : mean-field updates or ICM sweeps.
    method : ``"mean_field"`` or ``"icm"``.
    unary_smoothing : alpha of the vote shares (> 0).
    distance_sigma_m : when given, pair weights fall off as a Gaussian of the distance.

    Returns
    -------
    labels : (N,) int32, -1 where a point and everything it is connected to has no votes
        (its marginal stays flat).
    marginals : (N, C) float32; the mean-field Q, or the one-hot ICM labelling.

    Examples
    --------
    >>> xyz = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    >>> from crossdomain.refine.neighbors import knn_graph
    >>> votes = np.array([[0, 4], [0, 4], [1, 0], [0, 4]])
    >>> crf_smooth(votes, knn_graph(xyz, k=3), pairwise_weight=3.0)[0].tolist()
    [1, 1, 1, 1]
    """
    if not isinstance(graph, NeighborGraph):
        raise ValidationError(f"graph: expected a NeighborGraph, got {type(graph).__name__}")
    unary = unary_costs(votes, unary_smoothing=unary_smoothing)
    if unary.shape[0] != len(graph):
        raise ValidationError(f"votes: expected {len(graph):,} rows (one per graph point), got {unary.shape[0]:,}")
    weight = positive(pairwise_weight, name="pairwise_weight", allow_zero=True)
    iters = positive_int(iterations, name="iterations", allow_zero=True)
    sigma = None if distance_sigma_m is None else positive(distance_sigma_m, name="distance_sigma_m")
    if method not in ("mean_field", "icm"):
        raise ValidationError(f"method: expected 'mean_field' or 'icm', got {method!r}")
    n, c = unary.shape
    flat = np.ptp(unary, axis=1) == 0
    if n == 0:
        return np.zeros(0, np.int32), np.zeros((0, c), np.float32)
    w = _weights(graph, weight, sigma)
    if method == "mean_field":
        q = _softmax(-unary)
        for _ in range(iters):
            q = _softmax(-unary + w @ q)
        labels = np.argmax(q, axis=1).astype(np.int32)
        undecided = np.ptp(q, axis=1) <= 1e-9
    else:
        labels = np.argmin(unary, axis=1).astype(np.int64)
        labels[flat] = -1
        labels = _icm(w.indptr, w.indices, w.data, unary, labels, graph.order, iters, flat)
        q = np.zeros((n, c), dtype=np.float64)
        has = labels >= 0
        q[np.flatnonzero(has), labels[has]] = 1.0
        labels = labels.astype(np.int32)
        undecided = ~has
    labels[undecided] = -1
    return labels, q.astype(np.float32)


def _softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


@njit(cache=True)
def _icm(indptr, indices, data, unary, labels, order, sweeps, flat):  # pragma: no cover - compiled
    n, c = unary.shape
    cost = np.empty(c)
    for _ in range(sweeps):
        changed = 0
        for t in range(n):
            i = order[t]
            total = 0.0
            for q in range(c):
                cost[q] = unary[i, q]
            for e in range(indptr[i], indptr[i + 1]):
                lj = labels[indices[e]]
                if lj >= 0:
                    total += data[e]
                    cost[lj] -= data[e]
            if flat[i] and total == 0.0:
                continue
            best = labels[i]
            best_cost = np.inf if best < 0 else cost[best]
            for q in range(c):
                if cost[q] < best_cost:
                    best_cost = cost[q]
                    best = q
            if best != labels[i]:
                labels[i] = best
                changed += 1
        if changed == 0:
            break
    return labels
