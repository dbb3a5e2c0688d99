"""The NumPy formulation of the voxel max-intensity grid that the compiled one is held to.

Pack each point's cell ``floor((p - min) / size)`` into one uint64 key (as many bits per axis
as the extent needs), ``np.unique`` the keys, ``np.maximum.at`` the intensities and
``np.bincount`` the coordinates relative to the minimum. ``crossdomain.pipelines.lanes.stages.
voxel_max_intensity`` must give the same arrays bit for bit (tests, ``benchmarks/lanes.py``).
"""

from __future__ import annotations

import numpy as np


def voxel_max_reference(xyz: np.ndarray, intensity: np.ndarray, voxel_size_m: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(V, 3) centroids, (V,) float32 max intensity, (V,) counts, (N,) voxel of each point.

    Voxels in increasing key order, i.e. cells sorted by x index, then y, then z.

    Examples
    --------
    >>> c, m, k, v = voxel_max_reference(np.array([[0.0, 0, 0], [0.05, 0, 0], [0.3, 0, 0]]),
    ...                                  np.array([0.5, 0.9, 0.1]), 0.1)
    >>> c[:, 0].tolist(), m.tolist(), k.tolist(), v.tolist()
    ([0.025, 0.3], [0.8999999761581421, 0.10000000149011612], [2, 1], [0, 0, 1])
    """
    xyz = np.asarray(xyz, np.float64)
    origin = xyz.min(axis=0)
    local = xyz - origin
    cells = np.floor(local / voxel_size_m).astype(np.uint64)
    bits = [int(t).bit_length() for t in cells.max(axis=0)]
    key = (cells[:, 0] << np.uint64(bits[1] + bits[2])) | (cells[:, 1] << np.uint64(bits[2])) | cells[:, 2]
    keys, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    top = np.full(len(keys), -np.inf, np.float32)
    np.maximum.at(top, inverse, np.asarray(intensity, np.float32))
    sums = np.stack([np.bincount(inverse, local[:, c], minlength=len(keys)) for c in range(3)], axis=1)
    return sums / counts[:, None] + origin, top, counts, inverse
