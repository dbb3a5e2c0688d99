"""Self-supervised pre-training of the depth-camera growth: a model of boundary edges learnt
from unlabelled clouds (the paper's "self-supervised pre-training" stage, made concrete).

The paper trains "the model" on the completed cloud without labels, so that it learns which
spatial relations matter, and grows the segments with the learnt representation; it names no
network, loss or data. Our reading: what the growth needs to know is, for two neighbouring
voxels, whether they lie on one surface or on two. Each voxel-graph edge gets a difference
vector (colour distance, normal disagreement ``1 - |n_p . n_q|``, log-density difference, on a
log scale); on any scene most edges join voxels of one surface and a minority cross a boundary,
so a two-component Gaussian mixture fitted to the edges of unlabelled clouds (no ground truth,
no hand-set weights) separates the two, and its posterior probability that an edge is a
boundary replaces the hand-weighted sum in the growth cost:
``D(p, q) (1 + boundary_weight P(boundary | p, q))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError

FEATURES = ("colour", "normal", "density")
_EPS = 1e-3


def edge_differences(graph: Any, colors: np.ndarray, normals: np.ndarray, log_density: np.ndarray, *,
                     max_step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(nnz, 3) float64 log differences (:data:`FEATURES`) of every graph pair and (nnz,) bool
    usable (not a self pair, not longer than ``max_step_m``).

    Examples
    --------
    Four voxels on a line, red, red, blue, blue; the kNN graph (k=2) holds each voxel and its nearest:

    >>> from crossdomain.refine.neighbors import knn_graph
    >>> graph = knn_graph(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [1.0, 0, 0]]), k=2)
    >>> colors = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    >>> x, usable = edge_differences(graph, colors, np.tile([0, 0, 1.0], (4, 1)), np.zeros(4), max_step_m=0.5)
    >>> list(zip(graph.rows().tolist(), graph.indices.tolist()))
    [(0, 0), (0, 1), (1, 1), (1, 0), (2, 2), (2, 1), (3, 3), (3, 2)]
    >>> x[:, 0].round(2).tolist()          # log(1e-3 + colour distance)
    [-6.91, -6.91, -6.91, -6.91, -6.91, 0.35, -6.91, -6.91]
    >>> usable.tolist()                    # no self pairs, nothing longer than 0.5 m
    [False, True, False, True, False, True, False, False]
    """
    rows, cols = graph.rows(), graph.indices.astype(np.int64)
    dc = np.linalg.norm(colors[rows] - colors[cols], axis=1)
    dn = 1.0 - np.abs((normals[rows] * normals[cols]).sum(axis=1))
    dr = np.abs(log_density[rows] - log_density[cols])
    x = np.log(_EPS + np.stack([dc, np.clip(dn, 0.0, 1.0), dr], axis=1))
    usable = (rows != cols) & (graph.distances <= max_step_m)
    return x, usable


@dataclass(frozen=True)
class EdgeModel:
    """A two-component Gaussian mixture over edge differences; component ``boundary`` is the
    one of larger mean difference. Plain arrays, so it saves to JSON (``to_dict``).

    Examples
    --------
    :func:`fit_edge_model` fits one; by hand, a boundary component of large colour difference:

    >>> eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    >>> model = EdgeModel(weights=(0.9, 0.1), means=((-6.0, -6.0, -6.0), (0.0, -6.0, -6.0)),
    ...                   covariances=(eye, eye), boundary=1)
    >>> model.boundary_probability(np.array([[-6.9, -6.9, -6.9], [0.35, -6.9, -6.9]])).round(3).tolist()
    [0.0, 1.0]
    >>> EdgeModel.from_dict(model.to_dict()) == model
    True
    """

    weights: tuple[float, float]
    means: tuple[tuple[float, ...], tuple[float, ...]]
    covariances: tuple[tuple[tuple[float, ...], ...], tuple[tuple[float, ...], ...]]
    boundary: int

    def boundary_probability(self, x: np.ndarray) -> np.ndarray:
        """(M,) float64 posterior probability that each edge (rows of ``x``) is a boundary."""
        from scipy.stats import multivariate_normal

        like = np.stack([w * multivariate_normal(m, c, allow_singular=True).pdf(x)
                         for w, m, c in zip(self.weights, self.means, self.covariances)], axis=-1)
        like = np.atleast_2d(like)
        total = like.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = like[:, self.boundary] / total
        # far in the tails both densities underflow: side with the nearer mean
        nearer = np.argmin([np.linalg.norm(x - np.asarray(m), axis=1) for m in self.means], axis=0)
        return np.where(total > 0, p, (nearer == self.boundary).astype(np.float64))

    def to_dict(self) -> dict:
        return {"weights": list(self.weights), "means": [list(m) for m in self.means],
                "covariances": [[list(r) for r in c] for c in self.covariances], "boundary": self.boundary}

    @classmethod
    def from_dict(cls, d: dict) -> "EdgeModel":
        return cls(tuple(d["weights"]), tuple(tuple(m) for m in d["means"]),
                   tuple(tuple(tuple(r) for r in c) for c in d["covariances"]), int(d["boundary"]))


def fit_edge_model(differences: Sequence[np.ndarray], *, max_edges: int = 50_000, seed: int = 0) -> EdgeModel:
    """Fit the mixture to the usable edge differences of one or more clouds (no labels).

    Parameters
    ----------
    differences : (M_i, 3) arrays from :func:`edge_differences` (usable rows only).
    max_edges : edges sampled for the fit (evenly over the clouds).
    seed : sampling and initialisation seed.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> same = np.log(1e-3 + np.abs(rng.normal(0, 0.02, (900, 3))))
    >>> cross = np.log(1e-3 + np.abs(rng.normal(0.5, 0.1, (100, 3))))
    >>> model = fit_edge_model([np.concatenate([same, cross])])
    >>> p = model.boundary_probability(np.concatenate([same[:5], cross[:5]]))
    >>> bool((p[:5] < 0.5).all()), bool((p[5:] > 0.5).all())
    (True, True)
    """
    from sklearn.mixture import GaussianMixture

    arrays = [np.asarray(d, dtype=np.float64) for d in differences]
    if not arrays or any(a.ndim != 2 or a.shape[1] != len(FEATURES) for a in arrays):
        raise ValidationError(f"differences: expected (M, {len(FEATURES)}) arrays, got {[a.shape for a in arrays]}")
    rng = np.random.default_rng(seed)
    per = max(1, max_edges // len(arrays))
    sample = np.concatenate([a[rng.choice(len(a), min(per, len(a)), replace=False)] for a in arrays if len(a)])
    sample = sample[np.isfinite(sample).all(axis=1)]
    if len(sample) < 20:
        raise ValidationError(f"differences: expected at least 20 usable edges, got {len(sample)}")
    gmm = GaussianMixture(2, covariance_type="full", random_state=seed, reg_covar=1e-4).fit(sample)
    boundary = int(np.argmax(gmm.means_.sum(axis=1)))
    return EdgeModel(tuple(float(w) for w in gmm.weights_), tuple(tuple(map(float, m)) for m in gmm.means_),
                     tuple(tuple(tuple(map(float, r)) for r in c) for c in gmm.covariances_), boundary)
