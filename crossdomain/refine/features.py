"""Per-point geometric features from the eigenvalues of each neighbourhood's covariance.

With the neighbourhood covariance ``C = 1/m sum (p_j - mean)(p_j - mean)^T`` (divided by the
neighbourhood size m, the point included, as pgeof and Open3D; jakteristics divides by m - 1)
and its eigenvalues ``l1 >= l2 >= l3 >= 0`` (m², the *variances*, not their square roots),
``S = l1 + l2 + l3`` and ``e_i = l_i / S``:

=================== ============================== ==========================================
name                formula                        peers (same data, same neighbourhood)
=================== ============================== ==========================================
normals             unit eigenvector of l3,        pgeof ``Normal_*`` / jakteristics ``nx..``
                    oriented (see ``orient``)      (pgeof orients to +z)
verticality         arccos(abs(n . up)), degrees   pgeof ``Verticality`` and jakteristics
                    in [0, 90]: 0 horizontal       ``verticality`` are 1 - abs(n_z):
                    surface, 90 vertical wall      V = degrees(arccos(1 - theirs));
                                                   pgeof ``VerticalityPGEOF`` is another one
linearity           (l1 - l2) / l1                 jakteristics ``linearity``; pgeof's uses
                                                   sqrt(l): (s1 - s2) / s1
planarity           (l2 - l3) / l1  (paper eq. 2)  jakteristics ``planarity``; pgeof's is
                                                   (s2 - s3) / s1 with s = sqrt(l)
sphericity          l3 / l1                        jakteristics ``sphericity``; pgeof
                                                   ``Scattering`` is s3 / s1
anisotropy          (l1 - l3) / l1                 jakteristics ``anisotropy``
curvature           l1 / S  (paper eq. 3, as       jakteristics ``PCA1``; *not* pgeof's
                    printed)                       ``Curvature``
surface_variation   l3 / S  ("change of            jakteristics ``surface_variation``, PCL's
                    curvature")                    ``curvature``; pgeof ``Curvature`` is
                                                   s3 / (s1 + s2 + s3)
omnivariance        (e1 e2 e3)^(1/3)               jakteristics: (l1 l2 l3)^(1/3) (m², not
                                                   normalised); pgeof ``Volume`` uses s
eigenentropy        -sum e_i ln e_i                pgeof ``Eigentropy`` (with 1e-3 guards);
                                                   jakteristics: -sum l_i ln l_i (l not
                                                   normalised)
eigenvalues         (l1, l2, l3), m²               jakteristics ``eigenvalue1..3`` (x m/(m-1))
=================== ============================== ==========================================

The bridge paper's equation (3) defines curvature as l1 / S, but its text ("generally low in
flat regions ... identify edges") describes l3 / S: on a plane l1 / S is about 0.5, on a line
1, in isotropic clutter 1/3. Both are returned; the refinement defaults (region growing and
the filter rules) use ``surface_variation``, see docs/refine.md.

Where a neighbourhood has fewer than 3 points or all its points coincide, ``valid`` is False
and the features are NaN (rows are never dropped).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_array
from crossdomain.refine import _grid, _pca
from crossdomain.refine.neighbors import NeighborGraph, _knn, _xyz

#: Names of the scalar (N,) features that :func:`compute_features` returns.
SCALAR_FEATURES = _pca.FEATURE_ROWS


def eigenvalue_features(eigenvalues: Any) -> dict[str, np.ndarray]:
    """The eigenvalue ratios of the module table from (N, 3) eigenvalues l1 >= l2 >= l3.

    Returns float32 (N,) arrays (the :data:`SCALAR_FEATURES` but verticality); NaN where l1 is
    0 or NaN. Same code as :func:`compute_features` uses.

    Examples
    --------
    >>> f = eigenvalue_features(np.array([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))
    >>> [round(float(v), 3) for v in f["planarity"]], [round(float(v), 3) for v in f["curvature"]]
    ([1.0, 0.0], [0.5, 1.0])
    """
    lam = np.ascontiguousarray(as_array(eigenvalues, name="eigenvalues", shape=(None, 3), finite=False))
    block = np.empty((len(SCALAR_FEATURES), lam.shape[0]), dtype=np.float32)
    _pca.ratios_kernel(lam, block)
    return {name: block[r] for r, name in enumerate(SCALAR_FEATURES) if name != "verticality"}


def _unit(v: Any, name: str) -> np.ndarray:
    u = as_array(v, name=name, shape=(3,))
    norm = float(np.linalg.norm(u))
    if norm == 0:
        raise ValidationError(f"{name}: expected a non-zero direction, got {u.tolist()}")
    return u / norm


def compute_features(xyz: Any, *, k: int = 20, graph: NeighborGraph | None = None,
                     up: Any = (0.0, 0.0, 1.0), viewpoint: Any = None) -> dict[str, np.ndarray]:
    """Normals, verticality and the eigenvalue features of every point's neighbourhood.

    Parameters
    ----------
    xyz : (N, 3) float64 array or PointCloud, metres.
    k : neighbourhood size (the point included) when ``graph`` is not given.
    graph : a precomputed :class:`NeighborGraph` of these points (kNN or radius); shared with
        outlier removal and region growing, so the search runs once.
    up : (3,) the vertical direction of verticality (the paper's (0, 0, 1)); also the
        orientation of the normals when no viewpoint is given (n . up >= 0).
    viewpoint : (3,) or (N, 3) sensor position(s) in the cloud's frame; normals are flipped
        towards it (n . (viewpoint - p) >= 0).

    Returns
    -------
    dict with ``normals`` (N, 3) float32, ``eigenvalues`` (N, 3) float64 (m², l1 >= l2 >= l3),
    the float32 (N,) arrays of :data:`SCALAR_FEATURES` (formulas in the module docstring;
    verticality in degrees), ``count`` (N,) int32 neighbourhood sizes and ``valid`` (N,) bool.

    Raises
    ------
    ValidationError
        Bad coordinates, ``k`` above the number of points, a graph of another size, a zero
        ``up`` or a viewpoint of the wrong shape.

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), [0.0]), -1).reshape(-1, 3)
    >>> f = compute_features(g, k=9)
    >>> round(float(f["planarity"][12]), 6), float(f["verticality"][12]), f["normals"][12].tolist()
    (1.0, 0.0, [0.0, 0.0, 1.0])
    """
    points = _xyz(xyz)
    up_unit = _unit(up, "up")
    graph, points_sorted = _graph_and_sorted_points(points, k, graph)
    viewpoints = _viewpoints(viewpoint, len(points))
    return _features(points_sorted, graph, up_unit, viewpoints)


def _graph_and_sorted_points(points: np.ndarray, k: int, graph: Any) -> tuple[Any, np.ndarray]:
    """The graph (a distance-free one when None is given) and the points in its spatial order,
    in the caller's frame (the kernels take offsets from each point, so a tile of the cloud
    gets the same features bit for bit)."""
    n = points.shape[0]
    if graph is None:
        return _knn(points, k, distances=False)
    if not isinstance(graph, NeighborGraph):
        raise ValidationError(f"graph: expected a NeighborGraph, got {type(graph).__name__}")
    if len(graph) != n:
        raise ValidationError(f"graph: built for {len(graph):,} points, the cloud has {n:,}")
    return graph, _grid.take_local(points, graph.order, np.zeros(3))


def _viewpoints(viewpoint: Any, n: int) -> np.ndarray:
    if viewpoint is None:
        return np.zeros((0, 3))
    vp = np.asarray(viewpoint, dtype=np.float64)
    if vp.shape == (3,):
        return as_array(vp, name="viewpoint", shape=(3,))[None]
    return np.ascontiguousarray(as_array(vp, name="viewpoint", shape=(n, 3)))


def _features(points_sorted: np.ndarray, graph: Any, up_unit: np.ndarray,
              viewpoints: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`compute_features` on a graph: computed in ``graph.order``, returned in the
    caller's rows (one parallel scatter per array)."""
    n = len(graph)
    eigenvalues = np.empty((n, 3), dtype=np.float64)
    normals = np.empty((n, 3), dtype=np.float32)
    block = np.empty((len(SCALAR_FEATURES), n), dtype=np.float32)
    counts = np.empty(n, dtype=np.int32)
    valid = np.empty(n, dtype=np.bool_)
    _pca.pca_kernel(points_sorted, graph.sorted_indptr, graph.sorted_ranks, graph.order, up_unit, viewpoints,
                    eigenvalues, normals, block, counts, valid)
    out: dict[str, np.ndarray] = {"normals": normals, "eigenvalues": eigenvalues}
    out.update({name: block[r] for r, name in enumerate(SCALAR_FEATURES)})
    out["count"] = counts
    out["valid"] = valid
    for name, values in out.items():
        out[name] = np.empty_like(values)
        (_grid.scatter_rows if values.ndim == 2 else _grid.scatter)(values, graph.order, out[name])
    return out
