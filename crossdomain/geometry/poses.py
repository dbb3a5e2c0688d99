"""Building camera poses: look-at."""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_array


def look_at(eye: Any, target: Any, *, up: Any = (0.0, 0.0, 1.0)) -> Rigid3:
    """``cam_from_world`` of an OpenCV camera at ``eye`` looking at ``target``.

    The camera's z axis points from ``eye`` to ``target``, its y axis (image down) is as close to
    ``-up`` as the viewing direction allows.

    Parameters
    ----------
    eye, target : (3,) world coordinates in metres.
    up : (3,) world direction that appears upwards in the image.

    Examples
    --------
    >>> cam_from_world = look_at([0, -5, 0], [0, 0, 0])
    >>> cam_from_world.apply(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])).round(9).tolist()
    [[0.0, 0.0, 5.0], [0.0, -1.0, 5.0]]
    """
    eye = as_array(eye, name="eye", shape=(3,))
    target = as_array(target, name="target", shape=(3,))
    up = as_array(up, name="up", shape=(3,))
    z = target - eye
    if np.linalg.norm(z) < 1e-12:
        raise ValidationError("eye and target: the same point, no viewing direction")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValidationError(f"up: parallel to the viewing direction {z.round(6).tolist()}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rotation = np.stack([x, y, z])
    return Rigid3(rotation, -rotation @ eye)
