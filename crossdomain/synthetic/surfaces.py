"""Random sampling of simple surfaces with normals, the building blocks of synthetic scenes.

Every sampler takes a density in points per square metre and a NumPy ``Generator`` and returns
``(points (M, 3) float64, normals (M, 3) float32)``; normals point out of solids.
"""

from __future__ import annotations

import numpy as np


def _count(area_m2: float, density_per_m2: float, rng: np.random.Generator) -> int:
    return int(rng.poisson(max(area_m2, 0.0) * density_per_m2))


def rectangle(origin, edge_u, edge_v, *, density_per_m2: float, rng: np.random.Generator):
    """Points on the parallelogram ``origin + s * edge_u + t * edge_v``, s, t in [0, 1].

    The normal is ``edge_u x edge_v`` normalised (right-handed).

    Examples
    --------
    A 2 x 1 m rectangle in the z = 0 plane at 50 points per m² (a Poisson count, about 100):

    >>> pts, normals = rectangle((0, 0, 0), (2, 0, 0), (0, 1, 0), density_per_m2=50, rng=np.random.default_rng(0))
    >>> 80 < len(pts) < 120, bool((pts[:, 2] == 0).all()), normals.dtype, normals[0].tolist()
    (True, True, dtype('float32'), [0.0, 0.0, 1.0])
    """
    origin, edge_u, edge_v = (np.asarray(a, dtype=np.float64) for a in (origin, edge_u, edge_v))
    n = np.cross(edge_u, edge_v)
    area = float(np.linalg.norm(n))
    m = _count(area, density_per_m2, rng)
    st = rng.random((m, 2))
    pts = origin + st[:, :1] * edge_u + st[:, 1:] * edge_v
    normals = np.broadcast_to((n / area).astype(np.float32), (m, 3)).copy()
    return pts, normals


def box_faces(center, size, *, faces: str = "xXyYzZ") -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(origin, edge_u, edge_v)`` of the faces of an axis-aligned box (``faces``: x = -x face,
    X = +x face, ...), each right-handed so that its normal points out of the box.

    Examples
    --------
    >>> [(o.tolist(), np.cross(u, v).tolist()) for o, u, v in box_faces((0, 0, 0), (2, 2, 2), faces="zZ")]
    [([-1.0, -1.0, -1.0], [0.0, 0.0, -4.0]), ([-1.0, -1.0, 1.0], [0.0, 0.0, 4.0])]
    """
    c = np.asarray(center, dtype=np.float64)
    sx, sy, sz = (float(v) for v in size)
    lo = c - np.array([sx, sy, sz]) / 2
    ex, ey, ez = np.array([sx, 0, 0]), np.array([0, sy, 0]), np.array([0, 0, sz])
    spec = {
        "x": (lo, ez, ey), "X": (lo + ex, ey, ez),
        "y": (lo, ex, ez), "Y": (lo + ey, ez, ex),
        "z": (lo, ey, ex), "Z": (lo + ez, ex, ey),
    }
    return [spec[f] for f in faces]


def box(center, size, *, density_per_m2: float, rng: np.random.Generator, faces: str = "xXyYzZ"):
    """Points on the faces of an axis-aligned box (``faces``: x = -x face, X = +x face, ...).

    Examples
    --------
    >>> pts, normals = box((0, 0, 0), (1, 1, 1), density_per_m2=100, rng=np.random.default_rng(0))
    >>> bool(np.allclose(np.abs(pts).max(axis=1), 0.5)), bool(((pts * normals).sum(axis=1) > 0).all())
    (True, True)
    """
    parts = [rectangle(*face, density_per_m2=density_per_m2, rng=rng) for face in box_faces(center, size, faces=faces)]
    return np.concatenate([p for p, _ in parts]), np.concatenate([n for _, n in parts])


def cylinder(base, axis, radius: float, *, density_per_m2: float, rng: np.random.Generator):
    """Points on the side of a cylinder from ``base`` along ``axis`` (its length is the height).

    Examples
    --------
    >>> pts, normals = cylinder((0, 0, 0), (0, 0, 2), 0.5, density_per_m2=100, rng=np.random.default_rng(0))
    >>> bool(np.allclose(np.linalg.norm(pts[:, :2], axis=1), 0.5)), bool(((0 <= pts[:, 2]) & (pts[:, 2] <= 2)).all())
    (True, True)
    >>> bool(np.allclose(normals[:, :2] * 0.5, pts[:, :2], atol=1e-6)), float(np.abs(normals[:, 2]).max())
    (True, 0.0)
    """
    base, axis = np.asarray(base, dtype=np.float64), np.asarray(axis, dtype=np.float64)
    h = float(np.linalg.norm(axis))
    a = axis / h
    tmp = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(a, tmp)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    m = _count(2 * np.pi * radius * h, density_per_m2, rng)
    theta = rng.random(m) * 2 * np.pi
    t = rng.random(m) * h
    radial = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v
    return base + t[:, None] * a + radius * radial, radial.astype(np.float32)


def blob(center, radius: float, *, count: int, rng: np.random.Generator):
    """A vegetation-like clump: ``count`` points scattered in a ball, random normals.

    Examples
    --------
    >>> pts, normals = blob((0, 0, 1), 0.5, count=100, rng=np.random.default_rng(0))
    >>> pts.shape, bool((np.linalg.norm(pts - [0, 0, 1], axis=1) <= 0.5).all())
    ((100, 3), True)
    """
    c = np.asarray(center, dtype=np.float64)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = radius * rng.random(count) ** (1 / 3)
    pts = c + d * r[:, None]
    return pts, d.astype(np.float32)
