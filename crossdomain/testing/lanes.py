"""Scoring lane results against a synthetic road's true markings (test helper)."""

from __future__ import annotations

import numpy as np


def densify(line: np.ndarray, step_m: float = 0.01) -> np.ndarray:
    """(M, 2) the (K, >=2) polyline's xy with points every ``step_m`` at most."""
    line = np.asarray(line, np.float64)[:, :2]
    seg = np.linspace(0, 1, int(np.ceil(np.linalg.norm(np.diff(line, axis=0), axis=1).max() / step_m)), endpoint=False)
    dense = (line[:-1, None, :] * (1 - seg[None, :, None]) + line[1:, None, :] * seg[None, :, None]).reshape(-1, 2)
    return np.vstack([dense, line[-1:]])


def lane_errors(scene, result) -> list[float]:
    """Max lateral distance (m) of each lane's curve (in the scene's frame) to its true marking;
    lanes and markings must match one to one (AssertionError otherwise)."""
    from scipy.spatial import cKDTree

    shift = result.frame.origin[:2]
    trees = [cKDTree(densify(line)) for line in scene.markings]
    errors, matched = [], []
    for lane in result.lanes:
        xy = lane.polyline_local[1:-1, :2] + shift
        d = [tree.query(xy)[0] for tree in trees]
        k = int(np.argmin([x.mean() for x in d]))
        matched.append(k)
        errors.append(float(d[k].max()))
    assert len(set(matched)) == len(matched), f"two lanes on one marking: {matched}"
    return errors
