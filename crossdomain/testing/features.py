"""Per-point features the slow, direct way (test oracle for crossdomain.refine.features).

For each point: gather its neighbours, ``numpy.cov(..., bias=True)``, ``numpy.linalg.eigh``,
then the formulas written out once more, independently of the kernel's code.
"""

from __future__ import annotations

import numpy as np


def point_features(xyz: np.ndarray, neighbors: np.ndarray, *, up=(0.0, 0.0, 1.0)) -> dict[str, float]:
    """Features of one neighbourhood ``xyz[neighbors]`` (normal oriented to ``up``)."""
    pts = np.asarray(xyz, dtype=np.float64)[np.asarray(neighbors)]
    cov = np.cov(pts.T, bias=True)
    w, v = np.linalg.eigh(cov)
    l3, l2, l1 = np.maximum(w, 0.0)
    n = v[:, 0]
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    if n @ u < 0:
        n = -n
    s = l1 + l2 + l3
    e = np.array([l1, l2, l3]) / s
    return {
        "l1": l1, "l2": l2, "l3": l3, "nx": n[0], "ny": n[1], "nz": n[2],
        "verticality": float(np.degrees(np.arccos(min(1.0, abs(n @ u))))),
        "linearity": (l1 - l2) / l1,
        "planarity": (l2 - l3) / l1,
        "sphericity": l3 / l1,
        "anisotropy": (l1 - l3) / l1,
        "curvature": l1 / s,
        "surface_variation": l3 / s,
        "omnivariance": float(np.prod(e) ** (1 / 3)),
        "eigenentropy": float(-sum(x * np.log(x) for x in e if x > 0)),
    }
