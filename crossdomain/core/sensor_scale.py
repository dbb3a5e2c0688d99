"""Nominal full scales of sensor values (lidar intensity, colour channels): numpy only.

A field recorded by one sensor on 0-1 and by another on 0-255 or 0-65535 means the same thing
once divided by its nominal full scale; the lane pipeline reads intensity this way and the 3D
network's input features (:mod:`crossdomain.learn3d.features`) read every field this way.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Nominal full scales: 0-1 (KITTI, unit normals), 0-100 (the lane paper, percent reflectivity),
#: 8 and 16 bits (LAS intensity and colour).
FULL_SCALES = (1.0, 100.0, 255.0, 65535.0)


def intensity_full_scale(intensity: Any) -> float:
    """The smallest nominal full scale (:data:`FULL_SCALES`) that holds the 99.9th percentile of
    the readings that are not exactly a nominal full scale above 1.

    Readings of exactly 255 or 65535 (or 100) are a sensor's saturation or flag values
    (retro-reflectors, a vehicle's own trajectory rows): a few hundred of them on a 0-100 scan
    must not make it 0-255; a sensor that really reads 0-255 has its returns spread between 100
    and 255 as well, which the percentile sees.

    Examples
    --------
    >>> intensity_full_scale([0.1, 0.8]), intensity_full_scale([3.0, 87.0]), intensity_full_scale([300.0])
    (1.0, 100.0, 65535.0)
    >>> intensity_full_scale([3.0, 87.0] * 500 + [255.0] * 10)  # 1 % saturated flags
    100.0
    """
    values = np.asarray(intensity, np.float64).ravel()
    flags = np.isin(values, FULL_SCALES[1:])
    rest = values[~flags] if (~flags).any() else values
    if rest.size == 0:
        return 1.0
    top = float(np.percentile(rest, 99.9))
    return next((s for s in FULL_SCALES if top <= s), FULL_SCALES[-1])
