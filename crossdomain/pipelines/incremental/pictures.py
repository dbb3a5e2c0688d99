"""A top view of an instance map: each instance its colour, points without one grey."""

from __future__ import annotations

import numpy as np

#: 20 distinct colours (matplotlib's tab20), instance id modulo 20.
PALETTE = np.array([[31, 119, 180], [174, 199, 232], [255, 127, 14], [255, 187, 120], [44, 160, 44],
                    [152, 223, 138], [214, 39, 40], [255, 152, 150], [148, 103, 189], [197, 176, 213],
                    [140, 86, 75], [196, 156, 148], [227, 119, 194], [247, 182, 210], [127, 127, 127],
                    [199, 199, 199], [188, 189, 34], [219, 219, 141], [23, 190, 207], [158, 218, 229]], np.uint8)
NO_INSTANCE = np.array([70, 70, 70], np.uint8)


def render_instances_top(points_in_world: np.ndarray, instance_ids: np.ndarray, *, max_side_px: int = 1600,
                         min_m_per_px: float = 0.1) -> np.ndarray:
    """(H, W, 3) uint8 top view (x right, y up): per pixel the highest point's instance colour.

    Parameters
    ----------
    points_in_world : (N, 3) float64 map points, metres.
    instance_ids : (N,) int, -1 for none (grey).
    max_side_px : the longer side of the image at most; min_m_per_px : the finest scale.

    Examples
    --------
    >>> img = render_instances_top(np.array([[0.0, 0, 0], [1, 1, 0]]), np.array([3, -1]))
    >>> img.shape, img[-1, 0].tolist(), img[0, -1].tolist()
    ((11, 11, 3), [255, 187, 120], [70, 70, 70])
    """
    xyz = np.asarray(points_in_world, np.float64)
    if not len(xyz):
        return np.zeros((1, 1, 3), np.uint8)
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    scale = max(min_m_per_px, float((hi - lo).max()) / (max_side_px - 1))
    w, h = (np.floor((hi - lo) / scale).astype(int) + 1).tolist()
    col = np.floor((xyz[:, 0] - lo[0]) / scale).astype(np.int64)
    row = h - 1 - np.floor((xyz[:, 1] - lo[1]) / scale).astype(np.int64)
    pix = row * w + col
    order = np.argsort(-xyz[:, 2], kind="stable")  # highest first: its pixel keeps it
    _, first = np.unique(pix[order], return_index=True)
    top = order[first]
    ids = np.asarray(instance_ids)[top]
    colours = np.where((ids >= 0)[:, None], PALETTE[np.maximum(ids, 0) % len(PALETTE)], NO_INSTANCE)
    img = np.zeros((h * w, 3), np.uint8)
    img[pix[top]] = colours
    return img.reshape(h, w, 3)
